"""Short videos of one route: ``takead render`` and the report's Fig. 5.

With ``takeovers`` a learned policy drives while the expert shadows it (:class:`ShadowedPolicy`);
the frames where the expert would have been driving get a red border, thicker where a takeover
starts.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import imageio.v2 as imageio
import numpy as np

from takead.actors.policies import make_policy
from takead.actors.shadow import ShadowedPolicy
from takead.errors import InputError
from takead.evaluate import ExternalSpec, run_route
from takead.metrics import RouteLog
from takead.policy import is_checkpoint
from takead.scenarios import RouteSpec


@dataclass(frozen=True)
class Rendered:
    path: str
    frames: int
    log: RouteLog
    takeovers: int | None  # shadow takeovers started (None without ``takeovers``)
    takeover_steps: int | None


def _mark(frame, trigger: str | None):
    f = np.array(frame, copy=True)
    w = 10 if trigger else 5
    f[:w], f[-w:], f[:, :w], f[:, -w:] = (220, 30, 30), (220, 30, 30), (220, 30, 30), (220, 30, 30)
    return f


def render_gif(policy: str, spec: RouteSpec | ExternalSpec, out: str, every: int = 1, takeovers: bool = False
               ) -> Rendered:
    """Drive ``spec`` with ``policy`` and write the frames (every ``every``-th) to the GIF ``out``."""

    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # "dummy" renders black frames
    if takeovers and (isinstance(spec, ExternalSpec) or not is_checkpoint(policy.partition("?")[0])):
        raise InputError("--takeovers needs a checkpoint --policy on a scenario route (the expert needs the route)")
    driver = ShadowedPolicy(make_policy(policy)) if takeovers else make_policy(policy)
    frames: list = []
    log = run_route(driver, spec, render=True, frames=frames)
    if log.ended == "error":
        raise InputError(f"the route failed to run: {log.error.splitlines()[0]}")
    if takeovers:  # frames[0] is the reset; frames[k + 1] follows step k
        frames = frames[:1] + [_mark(f, t) if a else f for f, a, t in zip(frames[1:], driver.active, driver.triggers)]
    frames = [f for f in frames if f is not None][:: max(1, every)]
    imageio.mimsave(out, frames, format="GIF", duration=1000 * log.dt * max(1, every), loop=0)
    return Rendered(out, len(frames), log, sum(t is not None for t in driver.triggers) if takeovers else None,
                    sum(driver.active) if takeovers else None)
