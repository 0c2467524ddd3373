"""Faults a run survives: every component SIGKILLed in turn while ``takead run`` goes on (the chaos
harness, ``takead chaos``), and the pool control started again on its state."""

from __future__ import annotations

import json

import pytest

from takead.errors import InputError
from takead.run.chaos import KILLS, check_run, run_chaos
from takead.run.pool_control import PoolControl


def test_a_restarted_pool_control_keeps_the_target_it_was_scaled_to(tmp_path, monkeypatch):
    import takead.run.pool_control as pool

    class Gauge:  # no Ray here: the gauges only record
        def set(self, value, tags=None):
            pass

    monkeypatch.setattr(pool, "metric", lambda name: Gauge())
    state = tmp_path / "control.json"
    first = PoolControl(2, 4, str(state))
    assert first.target_actors() == 2 and not state.exists()  # nothing to keep until a scale
    assert first.scale(3) == 2 and json.loads(state.read_text()) == {"target": 3}
    again = PoolControl(2, 4, str(state))  # what Ray's restart runs: the same arguments
    assert again.target_actors() == 3
    assert PoolControl(2, 4).target_actors() == 2  # no state file: the asked-for size
    with pytest.raises(InputError, match=r"rollout actors must be an integer in 1..2"):
        PoolControl(1, 2, str(state))  # a state beyond the slots is refused, not followed


def test_chaos_refuses_what_it_cannot_do(tmp_path):
    with pytest.raises(InputError, match="each of rollout, store, control, learner, driver at most once"):
        run_chaos(["--preset", "smoke"], tmp_path / "run", ["rollout", "network"])
    with pytest.raises(InputError, match="neither --out nor --resume"):
        run_chaos(["--preset", "smoke", "--out", "x"], tmp_path / "run")
    (tmp_path / "taken").mkdir()
    with pytest.raises(InputError, match="exists"):
        run_chaos(["--preset", "smoke"], tmp_path / "taken")


def test_the_invariants_name_what_a_damaged_run_lost(tmp_path):
    """check_run on a run directory whose index and shards disagree (no run needed: files only)."""
    run = tmp_path / "run"
    (run / "store").mkdir(parents=True)
    (run / "run.json").write_text(json.dumps({"config": {"run": {"rounds": 1, "eval_split": "val"}}}))
    rec = {"round": 1, "actor": "actor-0", "scenario": "merge", "seed": 1, "segment": 0, "samples": 5,
           "shard": "round-01/shard-0000.mcap", "discarded": "", "kind": "takeover"}
    (run / "store" / "index.jsonl").write_text(json.dumps(rec) + "\n" + json.dumps(rec) + "\n")
    res = check_run(run)
    assert res["completed"].startswith("not finished") and "round-01/collect.json" in res["rounds complete"]
    assert res["each segment indexed once"].startswith("indexed twice")
    assert res["index equals shards"].startswith("index {'round-01/shard-0000.mcap': 10} vs shards {}")
    assert res["acknowledged segments stored"].startswith("1 segments differ")


@pytest.mark.e2e
@pytest.mark.timeout(1500)
def test_a_run_survives_each_component_killed_in_turn(tmp_path, monkeypatch):
    """A smoke run on Ray (2 rollout actors): a rollout actor, the store and the pool control killed
    during the collection, the learner while it trains, then the driver and every process it
    started; ``--resume`` finishes. Nothing stored is lost, nothing is stored twice."""
    monkeypatch.delenv("TAKEAD_METRICS_PORT", raising=False)  # the run's own Ray instance, its own port
    from takead.learner.store_records import FAULT_ENV

    marker = tmp_path / "store-fault-fired"  # and the store killed once between a segment's flush and its index
    monkeypatch.setenv(FAULT_ENV, str(marker))
    out = tmp_path / "chaos"
    report = run_chaos(["--preset", "smoke", "--rounds", "1", "--set", "run.samples=300", "--quiet"], out,
                       timeout_s=1200, log=lambda line: None)
    log = (tmp_path / "chaos.chaos.log").read_text()
    assert [k.what for k in report.kills] == list(KILLS), (report.to_json(), log[-3000:])
    assert not report.missed and report.returncodes[-1] == 0, (report.to_json(), log[-3000:])
    assert marker.is_file()  # the fault point was reached: the index still equals the shards (no duplicate)
    assert report.invariants == {k: "ok" for k in report.invariants} and len(report.invariants) == 5, report.invariants
    collected = [k for k in report.kills if k.what in ("rollout", "store", "control")]
    assert all(k.stored for k in collected)  # each one killed while the collection had stored samples


def test_a_learner_that_dies_in_a_call_is_started_again_and_its_calls_made_again(monkeypatch):
    """What the chaos run's learner kill relies on, without Ray: every call so far, replayed in order
    on the new learner (a checkpoint asked after a retried round saves the retried round)."""
    import ray

    from takead.run.roles import learner_actor as roles

    log, dying = [], {"checkpoint": 1}  # the first learner dies in its first checkpoint call

    class Learner:
        def __init__(self, n):
            self.n = n

        def __getattr__(self, name):
            learner = self

            class Method:
                @staticmethod
                def remote(*args):
                    log.append((learner.n, name, args))
                    if dying.get(name, 0) > 0:
                        dying[name] -= 1
                        raise ray.exceptions.RayActorError()
                    return f"{name}{args} on {learner.n}"
            return Method

    started = []
    monkeypatch.setattr(roles.ray, "get", lambda x: x)
    handle = roles.RelaunchingLearner(lambda: started.append(len(started)) or Learner(started[-1]))
    assert handle.train_round("sources") == "train_round('sources',) on 0"
    assert handle.checkpoint("dir") == "checkpoint('dir',) on 1"
    assert log == [(0, "train_round", ("sources",)), (0, "checkpoint", ("dir",)),
                   (1, "train_round", ("sources",)), (1, "checkpoint", ("dir",))]
    dying["train_round"] = roles.LEARNER_RESTARTS + 1  # one that keeps dying: the error, after the restarts
    with pytest.raises(ray.exceptions.RayActorError):
        handle.train_round("more")
    assert len(started) == 1 + roles.LEARNER_RESTARTS


def test_a_stop_raised_in_a_remote_call_prints_as_its_own_one_line():
    """Ray wraps an error raised in an actor (the store's StoreWriteError, seen through a rollout
    actor: wrapped twice); the CLI prints the error itself, not the remote traceback."""
    from takead.errors import cause_line, root_cause
    from takead.learner.store_records import StoreWriteError

    inner = StoreWriteError("store/round-01/shard-0000.mcap: cannot write (No space left on device); ...")

    class Wrapped(StoreWriteError):  # what RayTaskError.as_instanceof_cause builds: the cause's class, a traceback text
        def __init__(self, cause):
            super().__init__("Traceback (most recent call last):\n  ...")
            self.cause = cause

    assert root_cause(Wrapped(Wrapped(inner))) is inner and root_cause(inner) is inner
    died = RuntimeError("The actor died because of an error raised in its creation task\nTraceback (most recent call last):\n"
                        "  File \"rollout.py\", line 3\nCheckpointError: model.safetensors: truncated\n")
    assert cause_line(died) == "CheckpointError: model.safetensors: truncated"  # the line naming the error
    assert cause_line(Wrapped(inner)) == str(inner)
