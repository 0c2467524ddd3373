"""DART-style perturbations of the executed action while recording demonstrations.

A :class:`Perturbation` adds bursts of a constant steer and acceleration offset to the expert's
action; the recorder keeps the expert's own (clean) action as the label, so a sample taken during
or after a burst shows the expert's correction at a state the pure expert never reaches.
"""

from __future__ import annotations

import zlib

import numpy as np

from takead.config import NoiseConfig
from takead.control import ACC_RANGE, STEER_RANGE, angle_gain


def route_rng(scenario: str, seed: int) -> np.random.Generator:
    """The route's own noise stream (the same on every rerun, whatever the worker)."""
    return np.random.default_rng([seed, zlib.crc32(scenario.encode())])


class Perturbation:
    """Bursts of action offsets on one route (``active`` is False for a clean route)."""

    def __init__(self, cfg: NoiseConfig, scenario: str, seed: int, dt: float):
        self.cfg, self.dt = cfg, dt
        self.rng = route_rng(scenario, seed)
        self.active = cfg.share > 0 and self.rng.random() < cfg.share
        self.left = 0
        self.offset = (0.0, 0.0)  # (acceleration [m/s²], steer units)

    def __call__(self, action: np.ndarray, speed: float) -> tuple[np.ndarray, bool]:
        """The action to execute and whether it is perturbed."""
        if not self.active:
            return action, False
        if self.left == 0 and self.rng.random() < self.cfg.rate * self.dt:
            self.left = max(1, int(round(self.cfg.duration / self.dt)))
            self.offset = (float(self.rng.uniform(-self.cfg.accel, self.cfg.accel)),
                           float(self.rng.uniform(-self.cfg.steer, self.cfg.steer)))
        if self.left == 0:
            return action, False
        self.left -= 1
        acc, steer = self.offset
        delta = np.array([acc / ACC_RANGE, steer * angle_gain(speed) / STEER_RANGE])
        return np.clip(np.asarray(action, dtype=np.float64) + delta, -1.0, 1.0), True
