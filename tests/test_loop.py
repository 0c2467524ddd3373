"""The round loop's logic on :class:`takead.run.fakes.FakeServices`: the stages in order, the round
chosen on val, resuming after a crash in any stage (nothing done is redone, nothing stored is lost),
Ctrl-C, extending a finished run, auto-resume. No simulator and no training: each test takes well
under a second (the same loop on the real services: tests/test_run.py, marked e2e)."""

from __future__ import annotations

import json

import pytest

from takead.run.directory import RunDir
from takead.run.fakes import STORE_FILE, FakeServices
from takead.run.launch import RunRequest, run

FAST = ("run.eval_routes=2", "run.samples=40")


class Crash(Exception):
    pass


def _run(out, *overrides, services=None, resume=False, **kw):
    """A smoke run (small) on fakes, or ``resume`` the one in ``out``; the services and the rounds."""
    services = services or FakeServices()
    request = RunRequest(str(out), **kw.pop("request", {})) if resume else RunRequest(str(out), "smoke", (*FAST, *overrides))
    return services, run(request, resume=resume, log=lambda s: None, services=services, **kw)


def _stages(services):
    return [c for c in services.calls if c[0] != "close"]


def test_a_run_does_every_stage_once_and_tests_only_the_round_chosen_on_val(tmp_path):
    by_round = {0: 50.0, 1: 70.0, 2: 90.0, 3: 80.0}
    services, rounds = _run(tmp_path / "run", "run.rounds=3", services=FakeServices(lambda v, spec: by_round[v]))
    assert _stages(services) == [
        ("demos", str(tmp_path / "run" / "demos")), ("pretrain", 0), ("evaluate", (0, "val")),
        *[c for r in (1, 2, 3) for c in (("collect", r), ("train_round", r), ("evaluate", (r, "val")))],
        ("evaluate", (2, "test"))]
    assert services.calls[-1] == ("close", None)
    assert [r["ds"] for r in rounds] == [50.0, 70.0, 90.0, 80.0]
    chosen = RunDir(tmp_path / "run").chosen()
    assert chosen["round"] == 2 and chosen["chosen_by"] == "best DS on val" and chosen["test"]["split"] == "test"
    assert [r.get("takeover_samples") for r in rounds] == [None, 40, 40, 40]  # each round's collection, recorded
    assert json.loads((tmp_path / "run" / "store" / STORE_FILE).read_text()) == {"1": 40, "2": 40, "3": 40}


def test_of_rounds_with_equal_val_ds_the_earliest_is_chosen(tmp_path):
    _run(tmp_path / "run", "run.rounds=2", services=FakeServices(lambda v, spec: 60.0 if v else 10.0))
    assert RunDir(tmp_path / "run").chosen()["round"] == 1


def test_a_crash_mid_collection_resumes_there_without_redoing_a_stage_or_storing_twice(tmp_path):
    out = tmp_path / "run"

    def die(status):
        if status.round == 2 and 0 < status.stored < status.target:
            raise Crash("mid-collection")

    with pytest.raises(Crash):
        _run(out, "run.rounds=2", on_status=die)
    assert RunDir(out).done() == ["demos", "pretrain", "r0/eval", "r1/collect", "r1/learn", "r1/eval"]
    stored = json.loads((out / "store" / STORE_FILE).read_text())
    assert stored["1"] == 40 and 0 < stored["2"] < 40  # what was stored before the crash is kept
    services, rounds = _run(out, resume=True)
    assert _stages(services) == [("collect", 2), ("train_round", 2), ("evaluate", (2, "val")), ("evaluate", (2, "test"))]
    assert json.loads((out / "store" / STORE_FILE).read_text()) == {"1": 40, "2": 40}  # topped up, not collected again
    assert [r["round"] for r in rounds] == [0, 1, 2]


def test_a_failed_learning_stage_keeps_the_collection_and_a_resume_learns_from_it(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="injected learner failure"):
        _run(out, "run.rounds=2", services=FakeServices(fail_learning=True))
    assert RunDir(out).done()[-1] == "r1/collect" and not (out / "round-01" / "model.safetensors").exists()
    services, _ = _run(out, resume=True)
    assert _stages(services)[0] == ("train_round", 1) and ("collect", 1) not in services.calls


def test_each_round_learns_from_the_previous_rounds_state(tmp_path):
    out = tmp_path / "run"
    _run(out, "run.rounds=2")
    assert json.loads((out / "round-01" / "learner.json").read_text())["state_from"] is None  # round 0: pre-trained
    assert json.loads((out / "round-02" / "learner.json").read_text())["state_from"] == str(out / "round-01")


def test_ctrl_c_in_a_stage_keeps_what_is_done_and_closes_the_services(tmp_path):
    out = tmp_path / "run"
    services = FakeServices()

    def interrupt(key):
        if key == "r1/learn":
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _run(out, "run.rounds=1", services=services, before_stage=interrupt)
    assert services.calls[-1] == ("close", None)
    assert RunDir(out).done() == ["demos", "pretrain", "r0/eval", "r1/collect"]
    resumed, _ = _run(out, resume=True)
    assert _stages(resumed)[0] == ("train_round", 1)


def test_extending_a_finished_run_adds_its_rounds_and_chooses_again(tmp_path):
    out = tmp_path / "run"
    _run(out, "run.rounds=1", services=FakeServices(lambda v, spec: 50.0 + v))
    assert RunDir(out).chosen()["round"] == 1
    services, rounds = _run(out, resume=True, request={"rounds": 2}, services=FakeServices(lambda v, spec: 50.0 + v))
    assert _stages(services) == [("collect", 2), ("train_round", 2), ("evaluate", (2, "val")), ("evaluate", (2, "test"))]
    assert RunDir(out).chosen()["round"] == 2 and [r["round"] for r in rounds] == [0, 1, 2]


def test_auto_resume_continues_the_same_request_and_refuses_another(tmp_path):
    from takead.errors import InputError

    out = tmp_path / "run"
    def die(key):
        if key == "r1/eval":
            raise Crash(key)

    with pytest.raises(Crash):
        _run(out, "run.rounds=1", before_stage=die)
    services = FakeServices()
    run(RunRequest(str(out), "smoke", (*FAST, "run.rounds=1")), auto_resume=True, log=lambda s: None, services=services)
    assert _stages(services) == [("evaluate", (1, "val")), ("evaluate", (1, "test"))]
    with pytest.raises(InputError, match="it holds another run"):
        run(RunRequest(str(out), "smoke", (*FAST, "run.rounds=1", "learner.dagger_lr=1e-3")), auto_resume=True,
            log=lambda s: None, services=FakeServices())


def test_a_run_from_init_keeps_round_0_in_the_run_and_never_writes_into_the_init_checkpoint(tmp_path, tiny_ckpt):
    import shutil

    from takead.scenarios import split_routes

    init = tmp_path / "il"
    shutil.copytree(tiny_ckpt, init)
    before = {p.name: p.stat().st_mtime_ns for p in init.iterdir()}

    def from_init(out):
        services = FakeServices()
        run(RunRequest(str(out), "smoke", (*FAST, "run.rounds=1"), demos=str(tmp_path / "demos"), init=str(init)),
            log=lambda s: None, services=services)
        return services

    services = from_init(tmp_path / "a")
    assert {p.name: p.stat().st_mtime_ns for p in init.iterdir()} == before  # nothing written there
    assert (tmp_path / "a" / "round-00" / "eval-val.json").is_file() and ("evaluate", (0, "val")) in services.calls
    # an evaluation of the same routes beside the init checkpoint is read (and copied into the run), not redone
    FakeServices().evaluate(str(init), split_routes("val", None, 2), init / "eval-val.json", 1, "val")
    services = from_init(tmp_path / "b")
    assert ("evaluate", (0, "val")) not in services.calls
    assert (tmp_path / "b" / "round-00" / "eval-val.json").read_text() == (init / "eval-val.json").read_text()
