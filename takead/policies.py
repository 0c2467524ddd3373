"""Driving policies for closed-loop evaluation, behind one tiny interface.

A policy gets the unwrapped env (for the privileged baselines) and the observation (what a
learned policy may use), and returns the normalised continuous action ``[acceleration, steering]``
in ``[-1, 1]²`` (highway-env's ContinuousAction: ±5 m/s², ±π/4 rad).

Built-in: ``idm`` (highway-env's IDM + MOBIL driving the ego through continuous control) and
``constant`` (hold speed and lane). The expert plugs into :func:`make_policy` through the registry
:data:`POLICIES`; a checkpoint directory
is a policy too.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
from highway_env.vehicle.behavior import IDMVehicle

from takead.errors import InputError

ACC_RANGE = 5.0
STEER_RANGE = np.pi / 4


class Policy(Protocol):
    name: str

    def reset(self, env, tracker=None) -> None: ...

    def act(self, env, obs: dict) -> np.ndarray: ...


def normalise(acceleration: float, steering: float) -> np.ndarray:
    return np.clip(np.array([acceleration / ACC_RANGE, steering / STEER_RANGE]), -1.0, 1.0)


class ShadowDriver:
    """A highway-env IDMVehicle kept in sync with the ego, asked what it would do.

    It stands in for the ego in ``road.vehicles`` while it decides, so that it does not see the ego
    as its own leader and other vehicles see it where the ego is.
    """

    def __init__(self, env, route=None, lane_change: bool = True):
        ego = env.vehicle
        self.shadow = IDMVehicle(env.road, ego.position, ego.heading, ego.speed,
                                 target_lane_index=ego.lane_index, target_speed=40.0,
                                 route=list(route) if route else None, enable_lane_change=lane_change)
        self.dt = 1.0 / env.config["policy_frequency"]

    def decide(self, env) -> dict:
        ego, shadow, road = env.vehicle, self.shadow, env.road
        shadow.road = road
        shadow.position = np.array(ego.position, dtype=float)
        shadow.heading, shadow.speed = ego.heading, ego.speed
        shadow.lane_index, shadow.lane = ego.lane_index, ego.lane
        shadow.crashed = ego.crashed
        i = road.vehicles.index(ego)
        road.vehicles[i] = shadow
        try:
            shadow.act()
        finally:
            road.vehicles[i] = ego
        shadow.timer += self.dt
        return shadow.action


class IDMPolicy:
    """highway-env's IDM (longitudinal) + MOBIL (lane changes) following the route."""

    name = "idm"

    def reset(self, env, tracker=None) -> None:
        route = tracker.route.lane_indices() if tracker is not None else None
        self.driver = ShadowDriver(env, route)

    def act(self, env, obs) -> np.ndarray:
        action = self.driver.decide(env)
        return normalise(action["acceleration"], action["steering"])


class ConstantPolicy:
    """Hold the current speed and lane: zero acceleration, lane keeping only."""

    name = "constant"

    def reset(self, env, tracker=None) -> None:
        route = tracker.route.lane_indices() if tracker is not None else None
        self.driver = ShadowDriver(env, route, lane_change=False)

    def act(self, env, obs) -> np.ndarray:
        self.driver.decide(env)
        shadow = self.driver.shadow
        return normalise(0.0, shadow.steering_control(shadow.target_lane_index))


POLICIES: dict[str, Callable[[], Policy]] = {"idm": IDMPolicy, "constant": ConstantPolicy}


PLUGINS = ("actors.policies",)
"""Modules that register more policies (the expert lives with the actors) when first asked."""


def register_policy(name: str, factory: Callable[[], Policy]) -> None:
    POLICIES[name] = factory


def is_checkpoint(spec: str) -> bool:
    from pathlib import Path

    return (Path(spec.partition("?")[0]) / "config.json").is_file()


def make_policy(spec: str) -> Policy:
    """A policy from its name in :data:`POLICIES`, or a checkpoint directory (``DIR`` or
    ``DIR?mode=trajectory&creeping=false``: policy config overrides)."""
    if is_checkpoint(spec):
        from takead.policy.agent import LearnedPolicy  # torch is imported only for learned policies

        return LearnedPolicy.load(spec)
    if spec not in POLICIES:
        import importlib

        for module in PLUGINS:
            importlib.import_module(module)
    if spec in POLICIES:
        return POLICIES[spec]()
    raise InputError(f"unknown policy {spec!r}; known: {', '.join(POLICIES)}")
