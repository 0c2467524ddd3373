"""What a scenario type is: a name, its abilities, and a builder that draws a route's road, ego,
route and scripted events from the split's parameter ranges."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from highway_env.envs.common.abstract import AbstractEnv

from takead.road.route import Route

SPLITS = ("train", "val", "test", "ext")  # val: held-out seeds with the train parameter ranges
TEST_RANGES = ("test", "ext")  # the splits drawn from the test parameter ranges


class Params:
    """Draws a scenario's parameters from the split's range; records what it drew."""

    def __init__(self, rng: np.random.Generator, split: str):
        self.rng, self.split, self.values = rng, split, {}

    def uniform(self, name: str, train: tuple[float, float], test: tuple[float, float] | None = None) -> float:
        lo, hi = test if (self.split in TEST_RANGES and test is not None) else train
        value = float(self.rng.uniform(lo, hi))
        self.values[name] = value
        return value

    def integer(self, name: str, train: tuple[int, int], test: tuple[int, int] | None = None) -> int:
        lo, hi = test if (self.split in TEST_RANGES and test is not None) else train
        value = int(self.rng.integers(lo, hi + 1))
        self.values[name] = value
        return value

    def choice(self, name: str, options):
        value = options[int(self.rng.integers(len(options)))]
        self.values[name] = value
        return value


@dataclass
class Event:
    """A scripted event, fired once at the first step where ``when(env)`` holds."""

    when: Callable[[AbstractEnv], bool]
    do: Callable[[AbstractEnv], None]
    fired: bool = False


@dataclass
class Setup:
    """What a scenario builder returns: the road (with vehicles on it), the ego, the route."""

    road: object
    ego: object
    route: Route
    duration: float  # time limit [s]
    events: list[Event] = field(default_factory=list)


@dataclass(frozen=True)
class ScenarioType:
    name: str
    abilities: tuple[str, ...]
    description: str
    build: Callable[[AbstractEnv, Params], Setup]
    test_routes: int = 8
    val_routes: int = 8
    ext_routes: int = 32
