"""The rule-based baselines: highway-env's IDM + MOBIL (``idm``) and hold speed and lane
(``constant``), driving the ego through continuous control like every other policy.
"""

from __future__ import annotations

import numpy as np
from highway_env.vehicle.behavior import IDMVehicle

from takead.control import normalised_action


class IDMShadow:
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
        self.driver = IDMShadow(env, route)

    def act(self, env, obs) -> np.ndarray:
        action = self.driver.decide(env)
        return normalised_action(action["acceleration"], action["steering"])


class ConstantPolicy:
    """Hold the current speed and lane: zero acceleration, lane keeping only."""

    name = "constant"

    def reset(self, env, tracker=None) -> None:
        route = tracker.route.lane_indices() if tracker is not None else None
        self.driver = IDMShadow(env, route, lane_change=False)

    def act(self, env, obs) -> np.ndarray:
        self.driver.decide(env)
        shadow = self.driver.shadow
        return normalised_action(0.0, shadow.steering_control(shadow.target_lane_index))
