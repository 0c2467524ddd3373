"""What the expert answers: its output for one step, and one traced decision to wait or go."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from takead.control import Control


@dataclass
class ExpertOutput:
    action: np.ndarray  # normalised env action [acc, steer]
    acceleration: float  # [m/s²]
    angle: float  # wheel angle [rad]
    control: Control
    bins: tuple[int, int, int]
    plan: np.ndarray  # (PLAN_POINTS, 2) in the ego frame
    reason: str  # what limited the speed


@dataclass(frozen=True)
class Decision:
    """One of the expert's decisions to wait or go on traffic, as its ``trace`` hook reports it.

    ``kind``: ``pass`` (through the oncoming lane, past an obstacle; reported within 30 m of it) or
    ``give-way`` (at a junction entry); ``go``: it passes / the crossing is clear; ``in_view``:
    the same decision follows from the vehicles inside the policy's view box alone (``view``:
    an :class:`~takead.config.ObservationConfig`'s front/back/side) — False where the expert waits
    on traffic the policy cannot see; ``time``: the simulation time [s]; ``nearest``: for ``pass``,
    the nearest oncoming vehicle ahead in metres, from 5 m behind the ego (inf: none)."""

    kind: str
    go: bool
    in_view: bool
    time: float
    nearest: float = float("nan")
