"""The TakeAD scenario suite on highway-env: scenario types, routes, splits, gymnasium ids.

Every scenario type is registered as ``takead/<name>-v0`` (continuous control). A route is a
``(scenario, seed, split)`` triple: ``gym.make(f"takead/{name}-v0", config={"split": split})``
then ``reset(seed=seed)`` reproduces it exactly.

Splits are fixed and disjoint, by seed:

* ``train``: seeds in ``[0, VAL_SEED_BASE)`` (demonstrations, from 0 up) and
  ``[VAL_SEED_END, TEST_SEED_BASE)`` (takeover rollouts, ``rollout.seed_base`` up), train ranges;
* ``val``: seeds ``VAL_SEED_BASE + k`` (``k <`` the type's ``val_routes``), the *train*
  parameter ranges: where every choice (a fix, a hyperparameter, a checkpoint) is made;
* ``test``: seeds ``TEST_SEED_BASE + k`` (``k <`` the type's ``test_routes``) and the test
  parameter ranges: run once per reported row;
* ``ext``: the extended evaluation split, seeds ``EXT_SEED_BASE + k`` (``k <`` the type's
  ``ext_routes``: 448 routes) drawn like the test split. Fixed once, used only to report paired
  effects with more power than the test split's 112 routes, never to choose.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym

from takead.envs import env_id, register_envs
from takead.errors import InputError
from takead.scenarios.base import ScenarioEnv
from takead.scenarios.catalog import SCENARIOS
from takead.scenarios.types import SPLITS, ScenarioType

TEST_SEED_BASE = 1_000_000
VAL_SEED_BASE = 400_000
VAL_SEED_END = 401_000  # seeds reserved for the validation split (train seeds skip them)
EXT_SEED_BASE = 2_000_000  # the extended evaluation split: 2,000,000–2,000,999


def split_of_seed(seed: int) -> str:
    """The split a seed belongs to (``val`` for the whole reserved block)."""
    if seed >= EXT_SEED_BASE:
        return "ext"
    if seed >= TEST_SEED_BASE:
        return "test"
    return "val" if VAL_SEED_BASE <= seed < VAL_SEED_END else "train"



@dataclass(frozen=True)
class RouteSpec:
    """One route of the suite."""

    scenario: str
    seed: int
    split: str

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise InputError(f"route {self.scenario}/{self.seed}: unknown split {self.split!r}; known: {', '.join(SPLITS)}")
        if split_of_seed(self.seed) != self.split:
            raise InputError(f"route {self.scenario}/{self.seed}: seed {self.seed} belongs to the "
                             f"{split_of_seed(self.seed)} split, not {self.split} (the splits' seeds are disjoint)")

    @property
    def env_id(self) -> str:
        return env_id(self.scenario)


PROBE_SEED_BASE = 990_000  # train seeds above every round's collection routes (rollout.seed_base + r · round_stride)


def probe_routes(per_type: int = 2) -> list[RouteSpec]:
    """The fixed probe routes (train split, ``per_type`` of each type from ``PROBE_SEED_BASE``): every
    round's policy driven on the same routes in shadow, so its takeover rate is comparable across rounds."""
    return [RouteSpec(t, PROBE_SEED_BASE + k, "train") for k in range(per_type) for t in SCENARIOS]


def check_scenario(name: str) -> ScenarioType:
    if name not in SCENARIOS:
        raise InputError(f"unknown scenario {name!r}; known scenarios: {', '.join(SCENARIOS)}")
    return SCENARIOS[name]


def check_scenarios(names, what: str = "rollout.scenarios") -> None:
    """Refuse unknown scenario type names in a list setting, naming the setting and every unknown one."""
    unknown = [x for x in names if x not in SCENARIOS]
    if unknown:
        raise InputError(f"{what}: unknown scenario type(s) {unknown}; known: {', '.join(SCENARIOS)}")


def split_routes(split: str, scenario: str | None = None, n: int | None = None, train_per_type: int = 50) -> list[RouteSpec]:
    """The routes of a split, interleaved over scenario types (so the first N cover every type).

    The val and test splits are fixed (``val_routes`` / ``test_routes`` per type). The train split
    is unbounded; here it lists ``train_per_type`` routes per type (collection draws further seeds
    as it needs).
    """
    if split not in SPLITS:
        raise InputError(f"unknown split {split!r}; known splits: {', '.join(SPLITS)}")
    types = [check_scenario(scenario)] if scenario else list(SCENARIOS.values())
    count = {"train": lambda t: train_per_type, "val": lambda t: t.val_routes, "test": lambda t: t.test_routes,
             "ext": lambda t: t.ext_routes}[split]
    per_type = {t.name: count(t) for t in types}
    base = {"train": 0, "val": VAL_SEED_BASE, "test": TEST_SEED_BASE, "ext": EXT_SEED_BASE}[split]
    routes = []
    for k in range(max(per_type.values())):
        for t in types:
            if k < per_type[t.name]:
                routes.append(RouteSpec(t.name, base + k, split))
    if n is not None:
        if n < 1:
            raise InputError(f"--routes must be >= 1, got {n}")
        routes = routes[:n]
    return routes


def make_env(route_or_scenario, split: str = "train", render_mode: str | None = None, perception: dict | None = None):
    """A fresh env for a scenario type (not yet reset)."""
    name = route_or_scenario.scenario if isinstance(route_or_scenario, RouteSpec) else route_or_scenario
    if isinstance(route_or_scenario, RouteSpec):
        split = route_or_scenario.split
    check_scenario(name)
    config = {"scenario": name, "split": split, "perception": dict(perception or {})}
    return gym.make(env_id(name), config=config, render_mode=render_mode, disable_env_checker=True)


register_envs()  # already done by ``import takead``; kept for a caller that imports this module alone

__all__ = ["SCENARIOS", "RouteSpec", "ScenarioEnv", "TEST_SEED_BASE", "VAL_SEED_BASE", "VAL_SEED_END", "check_scenario",
           "env_id", "make_env", "split_of_seed", "split_routes"]
