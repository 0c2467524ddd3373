"""Driving policies: the interface every policy implements, and the learned end-to-end policy
(trajectory vocabulary, control from trajectories, ensemble) in this package's modules.

A policy gets the unwrapped env (for the privileged baselines) and the observation (what a
learned policy may use), and returns the normalised continuous action ``[acceleration, steering]``
in ``[-1, 1]²`` (highway-env's ContinuousAction: ±5 m/s², ±π/4 rad). Evaluation takes a
:class:`PolicySpec` (a name and a picklable factory), so that a Ray worker builds the same policy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Protocol

import numpy as np


class Policy(Protocol):
    name: str

    def reset(self, env, tracker=None) -> None: ...

    def act(self, env, obs: dict) -> np.ndarray: ...


@dataclass(frozen=True)
class PolicySpec:
    """A policy by name, with the picklable factory that builds it (in any process)."""

    name: str
    make: Callable[[], Policy]


def is_checkpoint(spec: str) -> bool:
    """Whether ``spec`` (``DIR`` or ``DIR?key=value&...``) names a checkpoint directory."""
    return (Path(spec.partition("?")[0]) / "config.json").is_file()


def load_learned(spec: str) -> Policy:
    """The learned policy of a checkpoint (``DIR?mode=trajectory&creeping=false``: driving config
    overrides); torch is imported only here."""
    from takead.policy.agent import LearnedPolicy  # lazy: agent imports this package (and torch)

    return LearnedPolicy.load(spec)


def checkpoint_policy(spec: str) -> PolicySpec:
    return PolicySpec(spec, partial(load_learned, spec))
