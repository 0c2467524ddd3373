"""Determinism of closed-loop evaluation, in process and on Ray."""

import json

import pytest

from takead.actors.policies import make_policy, policy_spec
from takead.errors import InputError
from takead.evaluate import ExternalSpec, evaluate, report, run_route
from takead.metrics import route_record
from takead.run.roles.ray_pool import RayPool
from takead.scenarios import RouteSpec, split_routes


def _doc(logs):
    return json.dumps(report("idm", logs), sort_keys=True)


@pytest.mark.e2e
def test_same_seed_twice_gives_the_same_json():
    specs = split_routes("test", n=3)
    assert _doc(evaluate(policy_spec("idm"), specs)) == _doc(evaluate(policy_spec("idm"), specs))


@pytest.mark.e2e
@pytest.mark.ray
def test_two_ray_workers_give_one_processs_json_with_a_policy_named_by_module_and_factory(ray_local):
    """Where the routes run does not change a byte, and Ray workers build a policy named by
    ``module:factory`` (one pool of two workers for both: each worker's start costs seconds)."""
    specs = split_routes("test", n=4)
    assert _doc(evaluate(policy_spec("takead.baselines:IDMPolicy"), specs, 2, RayPool)) == \
        _doc(evaluate(policy_spec("idm"), specs, 1))


@pytest.mark.e2e
@pytest.mark.ray
@pytest.mark.timeout(120)
def test_a_pool_larger_than_the_local_instance_shares_its_cpus_instead_of_waiting_for_ever(ray_local):
    """The session's instance has 2 CPUs (an earlier stage's size stays): a pool of 3 workers still
    runs all three (before: the third was never placed and the pool waited on it for ever)."""
    from takead.workers import run_all

    class Square:  # defined here: Ray ships it by value (the tests are no package a worker imports)
        def run(self, x):
            return x * x

    assert ray_local.cluster_resources()["CPU"] == 2
    pool, got = RayPool(Square, [()] * 3), []
    run_all(pool, range(9), 3, lambda r: got.append(r) or True)
    assert sorted(got) == [x * x for x in range(9)]


@pytest.mark.e2e
def test_an_installed_packages_policy_is_found_by_its_entry_point(monkeypatch):
    import takead.actors.policies as policies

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


@pytest.mark.e2e
def test_constant_scores_below_idm_on_emergency_brake_routes():
    specs = split_routes("test", scenario="hard_brake", n=4)
    idm = report("idm", evaluate(policy_spec("idm"), specs))
    constant = report("constant", evaluate(policy_spec("constant"), specs))
    assert constant["ds"] < idm["ds"]


def test_a_route_that_fails_to_run_scores_zero_and_says_why():
    log = run_route(make_policy("idm"), ExternalSpec("highway-fast-v0", 0, json.dumps({"lanes_count": 0})))
    assert log.ended == "error" and log.error.startswith("ValueError: ")  # highway-env cannot build a road of 0 lanes
    assert route_record(log)["score"] == 0.0
    log = run_route(make_policy("idm"), ExternalSpec("highway-fast-v0", 0, json.dumps({"lanes_count": "many"})))
    assert log.ended == "error" and "lanes_count = 'many': must be a number" in log.error  # refused by its kind


def test_a_zero_shot_episode_sees_the_same_noise_whatever_ran_before_its_seeded_reset():
    """highway-env's constructor resets unseeded and observes a random scene; the seeded reset that
    starts the episode must not inherit where that left the observer's noise (it did: intersection-v0's
    zero-shot scores changed from run to run)."""
    import numpy as np

    from takead.evaluate import make_external_env
    from takead.perception import ObservationConfig

    spec = ExternalSpec("intersection-v0", 1)
    first = make_external_env(spec, ObservationConfig())
    for _ in range(3):  # an unseeded reset, and the noise drawn by observing it
        first.reset()
        first.observation_type.observe()
    second = make_external_env(spec, ObservationConfig())
    a, _ = first.reset(seed=1)
    b, _ = second.reset(seed=1)
    assert a["agents"][:, -1].sum() > 0  # agents seen: the noise is drawn
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_zero_shot_on_a_highway_env_env():
    log = run_route(make_policy("idm"), ExternalSpec("highway-fast-v0", 0, json.dumps({"duration": 8})))
    assert log.ended in ("completed", "collision")
    assert log.completion > 0 and log.distance > 50
    assert RouteSpec("merge", 1_000_001, "test").env_id == "takead/merge-v0"


IL = "results/checkpoints/il"


@pytest.mark.e2e
def test_a_learned_policy_driving_routes_side_by_side_gives_each_the_log_it_gets_alone():
    """Batched evaluation (one forward per step for every route in flight, the next route starting
    as one ends) changes no route's result: the report is byte-identical to batch 1 — to the last bit,
    because every forward pass runs in blocks of ``policy.block`` rows whatever the routes in flight."""
    specs = split_routes("val", n=4)  # more routes than slots: a slot refills as a route ends
    alone = json.dumps(report(IL, evaluate(policy_spec(IL), specs, batch=1)), sort_keys=True)
    for batch in (3,):  # refills as routes end: passes of 1 to 3 rows, whatever routes are in flight
        assert json.dumps(report(IL, evaluate(policy_spec(IL), specs, batch=batch)), sort_keys=True) == alone, batch
    with pytest.raises(ValueError, match="batch must be a whole number >= 1, got 0"):
        evaluate(policy_spec(IL), specs, batch=0)


class _Shared:
    """A policy whose twins share one "network" (:func:`run_routes` batches them); one twin's
    observation turns bad after a few steps, as a NaN observation would."""

    name = "shared"

    def __init__(self, net=None, bad=False):
        from takead.baselines import ConstantPolicy

        self.inner, self.net, self.bad, self.steps = ConstantPolicy(), net if net is not None else [], bad, 0

    def fork(self, bad=False):
        return _Shared(self.net, bad)

    def reset(self, env, tracker=None):
        self.inner.reset(env, tracker)

    def act(self, env, obs):
        self.steps += 1
        if self.bad and self.steps > 3:
            raise ValueError("observation 0: field 'ego' has NaN/inf (refused)")
        return self.inner.act(env, obs)

    @staticmethod
    def act_batch(policies, observations):
        policies[0].net.append(len(policies))  # one call per step, for every route in flight
        if any(p.bad and p.steps >= 3 for p in policies):
            raise ValueError("a batch with a NaN observation")
        return [p.act(p.env, o) for p, o in zip(policies, observations)]


def test_routes_side_by_side_fail_alone_and_refill_their_slots(monkeypatch):
    from takead.evaluate import _Loop, run_routes

    init = _Loop.__init__

    def remember_env(self, env, policy, *a, **k):  # the fake's act_batch needs its env
        policy.env = env
        init(self, env, policy, *a, **k)

    monkeypatch.setattr(_Loop, "__init__", remember_env)
    specs = split_routes("val", n=3)
    first = _Shared()
    policies = [first, first.fork(bad=True), first.fork()]
    logs = run_routes(policies, specs, slots=2)
    assert [log.ended for log in logs][1] == "error" and "NaN" in logs[1].error
    alone = [run_route(make_policy("constant"), s) for s in specs]
    for k in (0, 2):
        assert route_record(logs[k]) == route_record(alone[k])
    assert max(first.net) == 2 and first.net.count(2) >= 3  # two in flight; the third started when one ended
    assert len(first.net) < sum(len(log.ego_x) for log in alone)  # batched: fewer calls than steps


@pytest.mark.ray
@pytest.mark.e2e  # a `takead eval` process of its own, starting its own Ray instance and workers
def test_ray_workers_import_the_installed_package_not_a_folder_of_that_name_where_the_user_is(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    scratch = tmp_path / "scratch"  # where the user happens to be: folders named like ours
    for name in ("takead", "actors", "learner"):
        (scratch / name).mkdir(parents=True)
        (scratch / name / "__init__.py").write_text(f"raise ImportError('the decoy {name}/ in the current directory')\n")
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS", "TAKEAD_METRICS_PORT")}
    out = tmp_path / "eval.json"
    done = subprocess.run([str(Path(sys.executable).parent / "takead"), "eval", "--policy", "idm", "--routes", "2",
                           "--workers", "2", "--quiet", "--json", str(out)], cwd=scratch, env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "decoy" not in done.stdout + done.stderr
    assert len(json.loads(out.read_text())["routes"]) == 2  # two Ray workers, each importing takead, drove them
