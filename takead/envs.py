"""The scenario suite's gymnasium ids (``takead/<type>-v0``), registered on ``import takead`` as
highway-env registers its own on import: ``import takead; gym.make("takead/merge-v0")``. Only the
names live here (importing the catalog would pull in highway-env); the env is imported when made."""

from __future__ import annotations

import gymnasium as gym

SCENARIO_NAMES = ("merge", "exit", "cut_in", "obstacle_overtake", "two_way_overtake", "hard_brake", "sudden_cut_in",
                  "obstacle_appear", "intersection", "roundabout", "emergency_vehicle", "traffic_light", "stop_sign",
                  "speed_limit")
"""The catalog's types, in its order (tests pin this to :data:`takead.scenarios.SCENARIOS`)."""


def env_id(scenario: str) -> str:
    return f"takead/{scenario}-v0"


def register_envs() -> None:
    for name in SCENARIO_NAMES:
        if env_id(name) not in gym.registry:
            gym.register(env_id(name), entry_point="takead.scenarios.base:ScenarioEnv",
                         kwargs={"config": {"scenario": name}})
