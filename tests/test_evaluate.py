"""Determinism of closed-loop evaluation, in process and on Ray."""

import json

import pytest

from actors.policies import make_policy, policy_spec
from learner.roles import RayPool
from takead.errors import InputError
from takead.evaluate import ExternalSpec, evaluate, report, run_route
from takead.metrics import route_record
from takead.scenarios import RouteSpec, split_routes


def _doc(logs):
    return json.dumps(report("idm", logs), sort_keys=True)


def test_same_seed_twice_gives_the_same_json():
    specs = split_routes("test", n=7)
    assert _doc(evaluate(policy_spec("idm"), specs)) == _doc(evaluate(policy_spec("idm"), specs))


@pytest.mark.ray
def test_one_or_two_ray_workers_give_the_same_json(ray_local):
    specs = split_routes("test", n=8)
    assert _doc(evaluate(policy_spec("idm"), specs, 1)) == _doc(evaluate(policy_spec("idm"), specs, 2, RayPool))


@pytest.mark.ray
def test_a_policy_named_by_module_and_factory_runs_on_ray_workers(ray_local):
    specs = split_routes("test", n=2)
    assert _doc(evaluate(policy_spec("takead.baselines:IDMPolicy"), specs, 2, RayPool)) == \
        _doc(evaluate(policy_spec("idm"), specs))


def test_an_installed_packages_policy_is_found_by_its_entry_point(monkeypatch):
    import actors.policies as policies

    class EntryPoint:
        name = "my-idm"

        def load(self):
            from takead.baselines import IDMPolicy
            return IDMPolicy

    monkeypatch.setattr(policies, "_entry_points", lambda: {"my-idm": EntryPoint()})
    specs = split_routes("test", n=1)
    assert _doc(evaluate(policy_spec("my-idm"), specs)) == _doc(evaluate(policy_spec("idm"), specs))
    with pytest.raises(InputError, match="known: idm, .*my-idm, a checkpoint directory, or module.path:factory"):
        policy_spec("pilot")
    with pytest.raises(InputError, match="cannot import 'Nope' from 'takead.baselines'"):
        policy_spec("takead.baselines:Nope")


def test_constant_scores_below_idm_on_emergency_brake_routes():
    specs = split_routes("test", scenario="hard_brake", n=4)
    idm = report("idm", evaluate(policy_spec("idm"), specs))
    constant = report("constant", evaluate(policy_spec("constant"), specs))
    assert constant["ds"] < idm["ds"]


def test_a_route_that_fails_to_run_scores_zero_and_says_why():
    log = run_route(make_policy("idm"), ExternalSpec("highway-fast-v0", 0, json.dumps({"lanes_count": "many"})))
    assert log.ended == "error" and "TypeError" in log.error
    assert route_record(log)["score"] == 0.0


def test_zero_shot_on_a_highway_env_env():
    log = run_route(make_policy("idm"), ExternalSpec("highway-fast-v0", 0, json.dumps({"duration": 8})))
    assert log.ended in ("completed", "collision")
    assert log.completion > 0 and log.distance > 50
    assert RouteSpec("merge", 1_000_001, "test").env_id == "takead/merge-v0"
