"""`takead run` end to end on the smoke preset, every service in one process (``--local``; Ray's
side is covered where Ray is the subject: tests/test_collect.py, test_cluster.py): a failure
mid-collection and one between stages (through the round loop's callbacks), then `takead run
--resume` (the command, in its own process)."""

import json
import os
import subprocess
import sys

import pytest


def _takead(*args, timeout=600):
    env = {k: v for k, v in os.environ.items() if k != "TAKEAD_METRICS_PORT"}  # its own Ray instance
    return subprocess.run([sys.executable, "-m", "takead.app.cli", *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


TARGET = 100  # takeover samples per round
FAST = ("run.eval_routes=2", "run.eval_workers=1", "demos.samples=500", f"run.samples={TARGET}",  # smoke, smaller
        "run.wandb_project=takead-test",  # W&B offline (WANDB_MODE below): it mirrors TensorBoard's round scalars
        "demos.scene=false", "rollout.scene=false")  # Foxglove scenes: test_demo's and test_collect's subject
WANDB_ENV = {"WANDB_MODE": "offline", "WANDB_SILENT": "true", "WANDB_ERROR_REPORTING": "false"}


class Crash(Exception):
    pass


def _index(out):
    return [json.loads(x) for x in (out / "store" / "index.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def crashed_twice_then_resumed(tmp_path_factory):
    """One smoke run (2 rounds) that crashes mid-way through round 1's collection (through the
    collection callback), is resumed in process and crashes again before round 2's learning
    (through the stage hook), then is finished by ``takead run --resume`` in its own process."""
    from takead.run.launch import RunRequest, run

    out = tmp_path_factory.mktemp("run") / "smoke"

    def die_mid_collection(status) -> None:
        if 0 < status.stored < status.target:
            raise Crash(f"injected failure in stage r{status.round}/collect after {status.stored} samples")

    def die_before_r2_learn(key: str) -> None:
        if key == "r2/learn":
            raise Crash(f"injected failure in stage {key}")

    with pytest.MonkeyPatch.context() as mp:  # W&B offline, here and in the subprocess; restored whatever happens
        for k, v in WANDB_ENV.items():
            mp.setenv(k, v)
        with pytest.raises(Crash) as mid_collection:
            run(RunRequest(str(out), "smoke", FAST), log=lambda s: None, on_status=die_mid_collection, local=True)
        after_first = _index(out)
        with pytest.raises(Crash) as between_stages:
            run(RunRequest(str(out)), resume=True, log=lambda s: None, before_stage=die_before_r2_learn, local=True)
        after_second = {"progress": json.loads((out / "progress.json").read_text()), "index": _index(out)}
        finished = _takead("run", "--resume", str(out), "--quiet", "--local")
    return out, mid_collection, after_first, between_stages, after_second, finished


@pytest.mark.e2e
def test_a_failure_mid_collection_keeps_what_was_stored(crashed_twice_then_resumed):
    out, crash, before, _, second, _ = crashed_twice_then_resumed
    assert "injected failure in stage r1/collect" in str(crash.value)
    assert 0 < sum(r["samples"] for r in before) < TARGET
    after = second["index"]
    assert after[:len(before)] == before  # what was stored stays, the round is completed, not redone
    collect = json.loads((out / "round-01" / "collect.json").read_text())
    had = sum(r["samples"] for r in before)
    assert collect["target"] == TARGET and collect["stored"] >= TARGET  # the round's total, not TARGET more
    assert collect["new"] == collect["stored"] - had == sum(r["samples"] for r in after if r["round"] == 1) - had
    assert collect["stored"] < TARGET + 2 * 50 + 40  # overshoot: at most the actors' last chunks (2 × 50 steps) + in flight


@pytest.mark.e2e
def test_a_failure_between_stages_stops_with_a_clear_error(crashed_twice_then_resumed):
    _, _, _, crash, second, _ = crashed_twice_then_resumed
    assert "injected failure in stage r2/learn" in str(crash.value)
    assert second["progress"]["done"] == ["demos", "pretrain", "r0/eval", "r1/collect", "r1/learn", "r1/eval",
                                          "r2/collect"]


@pytest.mark.e2e
def test_resume_finishes_without_recollecting(crashed_twice_then_resumed):
    out, _, _, _, second, finished = crashed_twice_then_resumed
    assert finished.returncode == 0, finished.stderr[-2000:]
    assert "r2/collect: done before, skipped" in finished.stderr
    assert _index(out) == second["index"]  # nothing collected again
    summary = json.loads((out / "summary.json").read_text())
    assert [r["round"] for r in summary] == [0, 1, 2]
    for r in summary:
        assert {"ds", "sr", "abilities", "efficiency", "comfort", "takeovers_per_km", "n_routes"} <= set(r)
    assert summary[1]["takeover_samples"] >= TARGET and sum(summary[2]["takeovers"].values()) > 0
    assert (out / "rounds.png").stat().st_size > 1000
    for r in (1, 2):
        ck = json.loads((out / f"round-{r:02d}" / "config.json").read_text())
        assert ck["version"] == r and (out / f"round-{r:02d}" / "optimizer.safetensors").exists()
        assert ck["meta"]["preset"] == "smoke" and ck["meta"]["overrides"] == list(FAST)  # what it was trained with
    assert "TakeAD rounds" in finished.stdout and "val split" in finished.stdout
    # every round evaluated on val, the run's round chosen there, and only that one on the test split
    assert {r["split"] for r in summary} == {"val"}
    chosen = json.loads((out / "chosen.json").read_text())
    best = max(summary, key=lambda r: (r["ds"], -r["round"]))
    assert chosen["round"] == best["round"] and chosen["val"]["ds"] == best["ds"] and chosen["test"]["split"] == "test"
    test_eval = json.loads((out / chosen["checkpoint"] / "eval.json").read_text())
    assert test_eval["split"] == "test" and {x["split"] for x in test_eval["routes"]} == {"test"}
    for r in (1, 2):
        assert json.loads((out / f"round-{r:02d}" / "eval-val.json").read_text())["split"] == "val"
    assert f"chosen: round {chosen['round']}" in finished.stdout
    progress = json.loads((out / "progress.json").read_text())
    assert set(progress["seconds"]) == set(progress["done"]) and all(v >= 0 for v in progress["seconds"].values())
    assert progress["done"][-1] == "test"
    assert progress["seconds"]["r2/collect"] > 0  # kept from before the crash


@pytest.mark.e2e
def test_every_round_is_in_tensorboard(crashed_twice_then_resumed):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = crashed_twice_then_resumed[0]
    acc = EventAccumulator(str(out / "tensorboard" / "rounds"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"closed_loop/val/ds", "closed_loop/val/sr", "closed_loop/val/ability/merging", "collection/takeover_samples",
            "collection/env_steps_per_s", "collection/takeovers_per_km"} <= tags
    summary = json.loads((out / "summary.json").read_text())
    ds = {e.step: e.value for e in acc.Scalars("closed_loop/val/ds")}  # the resumed rounds are logged once more
    assert ds == pytest.approx({r["round"]: r["ds"] for r in summary})
    assert sorted({e.step for e in acc.Scalars("collection/takeover_samples")}) == [1, 2]
    # the run as one row of TensorBoard's hparams view: what it ran with, how its chosen round scored
    hp = EventAccumulator(str(out / "tensorboard" / "hparams"))
    hp.Reload()
    chosen = json.loads((out / "chosen.json").read_text())
    scores = {t: hp.Scalars(t)[-1].value for t in hp.Tags()["scalars"]}
    assert scores == pytest.approx({"hparams/val_ds": chosen["val"]["ds"], "hparams/val_sr": chosen["val"]["sr"],
                                    "hparams/test_ds": chosen["test"]["ds"], "hparams/test_sr": chosen["test"]["sr"]})
    plugin = hp.PluginTagToContent("hparams")
    assert plugin  # the session's hparams (preset, overrides, rounds, chosen round) are recorded


@pytest.mark.e2e
def test_wandb_mirrors_the_round_scalars_into_one_run_across_resumes(crashed_twice_then_resumed):
    from support import wandb_offline_history

    from takead.run.tracker import round_scalars

    out = crashed_twice_then_resumed[0]
    history = wandb_offline_history(out)
    run_id = json.loads((out / "wandb.json").read_text())["id"]
    assert list(history) == [run_id]  # the crashed run and both resumes log into one W&B run
    last = {row["round"]: row for row in history[run_id]}  # rounds re-logged after a resume: the last wins
    summary = json.loads((out / "summary.json").read_text())
    assert sorted(last) == [r["round"] for r in summary] == [0, 1, 2]
    for r in summary:
        expected = round_scalars(r)
        assert {k: last[r["round"]][k] for k in expected} == pytest.approx(expected)
    assert "collection/takeover_samples" in last[1] and "collection/takeover_samples" not in last[0]


def test_wandb_project_without_wandb_is_refused_before_the_run(tmp_path, monkeypatch):
    from takead.errors import InputError
    from takead.run.launch import RunRequest, run

    monkeypatch.setitem(sys.modules, "wandb", None)  # `import wandb` raises ImportError
    with pytest.raises(InputError, match=r"run.wandb_project='p' needs Weights & Biases: pip install 'takead\[wandb\]'"):
        run(RunRequest(str(tmp_path / "r"), "smoke", ("run.wandb_project=p",)), log=lambda s: None)
    assert not (tmp_path / "r").exists()  # refused before anything was written


@pytest.mark.e2e
def test_actors_drive_the_broadcast_version(crashed_twice_then_resumed):
    index = _index(crashed_twice_then_resumed[0])
    assert {r["policy_version"] for r in index if r["round"] == 1} == {0}  # the IL policy
    assert {r["policy_version"] for r in index if r["round"] == 2} == {1}  # round 1's weights


@pytest.mark.e2e
def test_run_refuses_to_overwrite_a_run(crashed_twice_then_resumed):
    out = crashed_twice_then_resumed[0]
    again = _takead("run", "--preset", "smoke", "--out", str(out), "--quiet")
    assert again.returncode == 2 and "--resume" in again.stderr


@pytest.mark.e2e
def test_resume_adds_rounds_to_a_finished_run_and_refuses_to_drop_them(crashed_twice_then_resumed):
    from takead.errors import InputError
    from takead.run.launch import RunRequest, run

    out = crashed_twice_then_resumed[0]  # finished: 2 rounds, its chosen round tested (this test runs last)
    with pytest.raises(InputError, match="can add rounds, not drop them"):
        run(RunRequest(str(out), rounds=1), resume=True, log=lambda s: None)
    started: list[str] = []

    def stop_at_round_3(key: str) -> None:
        started.append(key)
        if key == "r3/collect":
            raise Crash(key)

    logs: list[str] = []
    with pytest.raises(Crash):
        run(RunRequest(str(out), rounds=3), resume=True, log=logs.append, before_stage=stop_at_round_3)
    assert started == ["r3/collect"]  # rounds 1–2 are kept, round 3 is the next stage
    assert any("extending" in line and "from 2 to 3 rounds" in line for line in logs)
    assert json.loads((out / "run.json").read_text())["config"]["run"]["rounds"] == 3
    assert "test" not in json.loads((out / "progress.json").read_text())["done"]  # chosen again after round 3


def _started_run(out, preset, overrides=()):
    """A run directory as `takead run` leaves it before its first stage: ``run.json`` only."""
    from dataclasses import asdict

    from takead.io import write_json
    from takead.run.launch import RunRequest

    req = RunRequest(out=str(out), preset=str(preset), overrides=tuple(overrides))
    out.mkdir(parents=True)
    write_json(out / "run.json", {"request": {"preset": str(preset), "overrides": list(overrides), "rounds": None,
                                              "actors": None, "demos": None, "init": None},
                                  "config": asdict(req.config())})
    return req


def test_a_resumed_run_keeps_the_config_it_started_with_when_the_preset_changes(tmp_path):
    from takead.errors import InputError
    from takead.run.launch import RunRequest, resolve

    preset = tmp_path / "mine.yaml"
    preset.write_text("learner:\n  dagger_epochs: 3\n")
    _started_run(tmp_path / "run", preset, ["learner.dagger_lr=1e-4"])
    preset.write_text("learner:\n  dagger_epochs: 7\n")  # edited after the run started
    said: list[str] = []
    request, cfg, resume = resolve(RunRequest(out=str(tmp_path / "run"), rounds=6), True, False, said.append)
    assert resume and cfg.learner.dagger_epochs == 3 and cfg.learner.dagger_lr == 1e-4 and cfg.run.rounds == 6
    assert len(said) == 1 and "learner.dagger_epochs: 3 → 7" in said[0] and "run.rounds" not in said[0]
    with pytest.raises(InputError, match="it holds another run"):  # a retried job with today's preset is not this run
        resolve(RunRequest(out=str(tmp_path / "run"), preset=str(preset), overrides=("learner.dagger_lr=1e-4",)),
                 False, True)


def test_a_run_started_before_a_config_field_existed_auto_resumes_with_its_default(tmp_path):
    from takead.run.launch import resolve

    preset = tmp_path / "mine.yaml"
    preset.write_text("learner:\n  dagger_epochs: 3\n")
    req = _started_run(tmp_path / "run", preset)
    doc = json.loads((tmp_path / "run" / "run.json").read_text())
    del doc["config"]["learner"]["rollout_cap"]  # as written by a version without the field
    (tmp_path / "run" / "run.json").write_text(json.dumps(doc))
    said: list[str] = []
    _, cfg, resume = resolve(req, False, True, said.append)
    assert resume and cfg.learner.rollout_cap == 0 and cfg.learner.dagger_epochs == 3 and not said


def test_a_work_directory_moved_whole_still_auto_resumes(tmp_path, monkeypatch):
    """run.json keeps the demos / init / collected paths relative to the run directory: a work
    directory copied elsewhere (another machine, a committed ``results/runs/`` copy put back beside
    its IL and demos) resumes there, from any cwd; a run.json from before that reads them as the
    cwd's, as it was written."""
    import shutil

    from takead.errors import InputError
    from takead.run.launch import RunRequest, resolve, save_run_json

    old, new = tmp_path / "old" / "work", tmp_path / "new" / "work"
    for d in ("demos", "il-s0", "takead-s0"):
        (old / d).mkdir(parents=True)

    def request(work):
        return RunRequest(str(work / "takead-s0"), "smoke", ("learner.seed=0",), demos=str(work / "demos"),
                          init=str(work / "il-s0"))

    save_run_json(request(old), request(old).config())
    doc = json.loads((old / "takead-s0" / "run.json").read_text())
    assert doc["paths"] == "run" and doc["request"]["demos"] == "../demos" and doc["request"]["init"] == "../il-s0"
    shutil.move(old, new)
    monkeypatch.chdir(tmp_path)
    resumed, _, resume = resolve(request(new), False, True)
    assert resume and resumed.demos == str((new / "demos").resolve()) and resumed.init == str((new / "il-s0").resolve())
    with pytest.raises(InputError, match="it holds another run"):  # another IL is still another run
        resolve(RunRequest(str(new / "takead-s0"), "smoke", ("learner.seed=0",), demos=str(new / "demos"),
                            init=str(new / "demos")), False, True)
    del doc["paths"], doc["format_version"]  # format 0: the paths relative to the cwd it ran in
    doc["request"].update(demos="work/demos", init="work/il-s0")
    (new / "takead-s0" / "run.json").write_text(json.dumps(doc))
    monkeypatch.chdir(new.parent)
    assert resolve(request(new), False, True)[2]


def test_a_run_takes_round_1_only_from_a_run_that_collected_what_it_would(tmp_path, tiny_ckpt):
    """``collected``: refused without --init, from a run that has not collected, and from one whose
    config differs outside the learner's section (its takeovers would not be this run's)."""
    from takead.errors import InputError
    from takead.io import write_json
    from takead.run.directory import RunDir
    from takead.run.launch import RunRequest, run
    from takead.run.loop import RoundLoop
    from takead.run.services import LocalServices

    with pytest.raises(InputError, match="give --init"):
        run(RunRequest(str(tmp_path / "x"), "smoke", collected=str(tmp_path / "src")), log=lambda s: None)
    src = tmp_path / "src"
    _started_run(src, "smoke", ["takeover.pre_window=1.5", "learner.dagger_epochs=4"])
    doc = json.loads((src / "run.json").read_text())
    doc["request"]["init"] = str(tiny_ckpt)
    write_json(src / "run.json", doc)

    def loop(*overrides, init=str(tiny_ckpt)):
        rundir = RunDir(tmp_path / "run")
        return RoundLoop(LocalServices(), rundir, RunRequest(str(rundir.path), "smoke", overrides).config(),
                         rundir.progress(), lambda s: None, init=init, demos=str(src / "demos"), collected=str(src))

    with pytest.raises(InputError, match="no finished round-1 collection"):
        loop("takeover.pre_window=1.5").adopt(RunDir(src))
    write_json(src / "progress.json", {"done": ["r0/eval", "r1/collect"], "rounds": []})
    with pytest.raises(InputError, match=r"takeover.pre_window: 1.5 → 2.0"):
        loop("takeover.pre_window=2.0").adopt(RunDir(src))
    with pytest.raises(InputError, match="init or demos differ"):
        loop("takeover.pre_window=1.5", init=str(tmp_path)).adopt(RunDir(src))


def test_a_run_is_another_runs_first_rounds_only_with_the_same_config_init_demos_and_takeovers(tmp_path, tiny_ckpt):
    """``same_rounds``: Table V's variant with the headline's own config reads its rounds instead of
    learning them again; any other config, init, demos, data source, or an unfinished round is not."""
    from takead.app.workdir import same_rounds
    from takead.io import write_json
    from takead.run.launch import RunRequest

    src = tmp_path / "src"
    _started_run(src, "smoke", ["learner.seed=3"])
    doc = json.loads((src / "run.json").read_text())
    doc["request"].update(init=str(tiny_ckpt), demos=str(tmp_path / "demos"))
    write_json(src / "run.json", doc)
    write_json(src / "progress.json", {"done": ["r0/eval", "r1/collect", "r1/learn", "r1/eval", "r2/collect"], "rounds": []})

    def req(*overrides, init=str(tiny_ckpt), demos=str(tmp_path / "demos"), collected=str(src)):
        return RunRequest(str(tmp_path / "t5"), "smoke", ("learner.seed=3", *overrides), 1, None, demos, init, collected)

    assert same_rounds(req("run.test_chosen=false", "learner.dagger=true"), src, 1)  # no-op overrides
    assert not same_rounds(req("learner.simpo=false"), src, 1)
    assert not same_rounds(req("takeover.pre_window=1.5"), src, 1)
    assert not same_rounds(req(), src, 2)  # round 2 not finished there
    assert not same_rounds(req(init=str(tmp_path)), src, 1)
    assert not same_rounds(req(demos=str(src / "demos")), src, 1)
    assert not same_rounds(req(collected=None), src, 1)  # it would collect its own takeovers
    assert not same_rounds(req(), tmp_path / "missing", 1)


@pytest.mark.e2e
def test_ctrl_c_ends_a_run_with_one_line_saying_how_to_resume(tmp_path):
    import signal
    import time

    out = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if k != "TAKEAD_METRICS_PORT"}
    p = subprocess.Popen([sys.executable, "-m", "takead.app.cli", "run", "--preset", "smoke", "--local", "--out", str(out),
                          "--quiet"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         # as a terminal's Ctrl-C finds it: a suite started in the background inherits SIGINT ignored
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while not (out / "run.json").is_file() and time.time() < deadline and p.poll() is None:
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err[-2000:]
    assert "round 1:" not in err  # interrupted early, not finished
    assert f"takead run: interrupted; what is done is kept; continue with: takead run --resume {out}" in err
    assert "Traceback" not in err


def test_a_run_refuses_bad_scenarios_and_a_directory_of_other_files_before_any_stage(tmp_path):
    from takead.errors import InputError
    from takead.run.launch import RunRequest, run

    with pytest.raises(InputError, match=r"rollout.scenarios = \('nosuch',\): unknown scenario type\(s\) \['nosuch'\]"):
        run(RunRequest(str(tmp_path / "a"), "smoke", ("rollout.scenarios=[nosuch]",)), log=lambda s: None, local=True)
    assert not (tmp_path / "a" / "demos").exists()  # refused before the first stage
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("the user's")
    with pytest.raises(InputError, match="a directory that holds other files, not a run"):
        run(RunRequest(str(mine), "smoke"), log=lambda s: None, local=True)
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


def test_collect_refuses_unknown_scenarios_before_starting_an_actor():
    from takead.actors.rollout import RolloutSpec
    from takead.config import RolloutConfig
    from takead.errors import InputError

    with pytest.raises(InputError, match=r"unknown scenario type\(s\) \['nosuch'\]"):
        RolloutSpec(RolloutConfig(scenarios=("merge", "nosuch")))


def test_a_run_from_a_checkpoint_without_demos_is_refused_before_any_work(tiny_ckpt, tmp_path, capsys):
    from takead.app.cli import main

    out = tmp_path / "run"
    assert main(["run", "--preset", "smoke", "--init", tiny_ckpt, "--out", str(out), "--local"]) == 2
    err = capsys.readouterr().err
    assert "without --demos" in err and "add --demos DIR" in err and "learner.dagger=false" in err
    assert not out.exists()  # nothing written

