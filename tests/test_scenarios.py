"""The suite: every type resets and steps under continuous control; the splits are fixed and disjoint."""

import gymnasium as gym
import numpy as np
import pytest

from takead.errors import InputError
from takead.metrics import ABILITIES
from takead.perception import AGENT_FEATURES, LANE_FEATURES
from takead.scenarios import SCENARIOS, TEST_SEED_BASE, VAL_SEED_BASE, VAL_SEED_END, RouteSpec, env_id, make_env, split_routes


def test_suite_covers_twelve_types_and_every_ability():
    assert len(SCENARIOS) >= 12
    test = split_routes("test")
    assert len(test) >= 100
    assert {r.scenario for r in test} == set(SCENARIOS)
    for ability in ABILITIES:
        assert any(ability in s.abilities for s in SCENARIOS.values()), ability


def test_splits_are_disjoint_and_first_n_spread_over_types():
    train, test = split_routes("train", train_per_type=200), split_routes("test")
    assert not {(r.scenario, r.seed) for r in train} & {(r.scenario, r.seed) for r in test}
    assert max(r.seed for r in train) < TEST_SEED_BASE <= min(r.seed for r in test)
    first = split_routes("test", n=len(SCENARIOS))
    assert {r.scenario for r in first} == set(SCENARIOS)
    with pytest.raises(ValueError):
        split_routes("test", n=0)
    with pytest.raises(InputError):
        split_routes("test", scenario="nope")


def test_the_validation_split_is_disjoint_from_every_other_seed_range():
    import itertools

    from takead.actors.demo import demo_routes
    from takead.actors.rollout import slot_routes
    from takead.config import ConfigError, RolloutConfig

    val = split_routes("val")
    assert {r.scenario for r in val} == set(SCENARIOS) and len(val) >= 8 * len(SCENARIOS)
    assert all(r.split == "val" and VAL_SEED_BASE <= r.seed < VAL_SEED_END for r in val)
    keys = {(r.scenario, r.seed) for r in val}
    assert not keys & {(r.scenario, r.seed) for r in split_routes("train", train_per_type=500)}
    assert not keys & {(r.scenario, r.seed) for r in split_routes("test")}
    assert max(r.seed for r in split_routes("test")) < 2 * TEST_SEED_BASE
    demos = demo_routes("train")  # demonstrations: train seeds from 0, and never the val block
    assert [r.seed for r in itertools.islice(demos, 3 * len(SCENARIOS))][-1] == 2
    with pytest.raises(InputError, match="val split stays unseen"):
        demo_routes("val")
    lowest = RolloutConfig(seed_base=VAL_SEED_END)  # takeover rollouts start above the val block
    assert min(r.seed for r in itertools.islice(slot_routes(0, 0, lowest), 50)) >= VAL_SEED_END
    with pytest.raises(ConfigError, match="seed_base"):
        RolloutConfig(seed_base=VAL_SEED_END - 1)
    with pytest.raises(InputError, match="belongs to the val split, not train"):
        RouteSpec("merge", VAL_SEED_BASE + 1, "train")
    with pytest.raises(InputError, match="belongs to the train split, not val"):
        RouteSpec("merge", 7, "val")


def test_val_routes_draw_from_the_train_ranges():
    a = make_env("hard_brake", "train").unwrapped
    b = make_env("hard_brake", "val").unwrapped
    a.reset(seed=VAL_SEED_BASE + 2)
    b.reset(seed=VAL_SEED_BASE + 2)
    assert a.params == b.params


def test_train_and_test_parameters_come_from_different_ranges():
    a = make_env("hard_brake", "train").unwrapped
    b = make_env("hard_brake", "test").unwrapped
    a.reset(seed=5)
    b.reset(seed=5)
    assert a.params.keys() == b.params.keys()
    assert a.params != b.params


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_type_resets_and_steps_under_continuous_control(name):
    env = gym.make(env_id(name), config={"scenario": name, "split": "test"}, disable_env_checker=True)
    assert isinstance(env.action_space, gym.spaces.Box) and env.action_space.shape == (2,)
    obs, _ = env.reset(seed=TEST_SEED_BASE)
    u = env.unwrapped
    assert u.route.length > 50 and u.route_log.commands[0] == "LaneFollow"
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(np.array([0.1, 0.0]))
        for key, value in obs.items():
            assert np.all(np.isfinite(value)), key
        if terminated or truncated:
            break
    assert obs["agents"].shape[1] == len(AGENT_FEATURES)
    assert obs["lane_attrs"].shape[1] == len(LANE_FEATURES)
    assert obs["lane_attrs"][:, 0].sum() >= 1  # the ego's own lane at least
    assert obs["command"].sum() == 1.0
    assert u.route_log.completion > 0


def test_same_seed_same_route():
    a, b = make_env("intersection", "test").unwrapped, make_env("intersection", "test").unwrapped
    a.reset(seed=TEST_SEED_BASE + 3)
    b.reset(seed=TEST_SEED_BASE + 3)
    pa = [v.position.tolist() for v in a.road.vehicles]
    assert pa == [v.position.tolist() for v in b.road.vehicles]


def test_bad_actions_are_refused():
    env = make_env("cut_in").unwrapped
    env.reset(seed=1)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0]))


@pytest.mark.e2e
def test_a_fresh_interpreter_makes_a_scenario_env_by_its_id():
    import subprocess
    import sys

    for code in ("import gymnasium as gym; env = gym.make('takead.scenarios:takead/merge-v0')",
                 "import takead, gymnasium as gym; env = gym.make('takead/merge-v0')"):
        code += "; env.reset(seed=0); print(type(env.unwrapped).__name__)"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
        assert out.returncode == 0 and out.stdout.strip() == "ScenarioEnv", out.stderr[-2000:]


def test_the_ids_registered_on_import_are_the_catalogs():
    from takead.envs import SCENARIO_NAMES

    assert SCENARIO_NAMES == tuple(SCENARIOS)
