"""`takead run` end to end on the smoke preset, a failure mid-run (through the round loop's stage
hook, in this process), and `takead run --resume` (the command, in its own process)."""

import json
import os
import subprocess
import sys

import pytest


def _takead(*args, env_extra=None, timeout=600):
    env = {k: v for k, v in os.environ.items() if k != "TAKEAD_METRICS_PORT"}  # its own Ray instance
    env.update(env_extra or {})
    return subprocess.run([sys.executable, "-m", "takead.cli", *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


FAST = ("run.eval_routes=4",)  # the smoke preset with fewer evaluation routes


class Crash(Exception):
    pass


def _crash_before(stage: str):
    def hook(key: str) -> None:
        if key == stage:
            raise Crash(f"injected failure in stage {key}")
    return hook


@pytest.fixture(scope="module")
def crashed_then_resumed(tmp_path_factory):
    from learner.run import RunRequest, run

    out = tmp_path_factory.mktemp("run") / "smoke"
    with pytest.raises(Crash) as first:
        run(RunRequest(str(out), "smoke", FAST), log=lambda s: None, before_stage=_crash_before("r2/learn"))
    progress_after_crash = json.loads((out / "progress.json").read_text())
    store_after_crash = [json.loads(x) for x in (out / "store" / "index.jsonl").read_text().splitlines()]
    second = _takead("run", "--resume", str(out), "--quiet")
    return out, first, progress_after_crash, store_after_crash, second


def test_a_failure_mid_run_stops_with_a_clear_error(crashed_then_resumed):
    _, first, progress, _, _ = crashed_then_resumed
    assert "injected failure in stage r2/learn" in str(first.value)
    assert progress["done"] == ["demos", "pretrain", "r0/eval", "r1/collect", "r1/learn", "r1/eval", "r2/collect"]


def test_resume_finishes_without_recollecting(crashed_then_resumed):
    out, _, _, store_before, second = crashed_then_resumed
    assert second.returncode == 0, second.stderr[-2000:]
    assert "r2/collect: done before, skipped" in second.stderr
    store_after = [json.loads(x) for x in (out / "store" / "index.jsonl").read_text().splitlines()]
    assert store_after == store_before  # nothing collected again
    summary = json.loads((out / "summary.json").read_text())
    assert [r["round"] for r in summary] == [0, 1, 2]
    for r in summary:
        assert {"ds", "sr", "abilities", "efficiency", "comfort", "takeovers_per_km", "n_routes"} <= set(r)
    assert summary[1]["takeover_samples"] >= 150 and sum(summary[2]["takeovers"].values()) > 0
    assert (out / "rounds.png").stat().st_size > 1000
    for r in (1, 2):
        ck = json.loads((out / f"round-{r:02d}" / "config.json").read_text())
        assert ck["version"] == r and (out / f"round-{r:02d}" / "optimizer.safetensors").exists()
    assert "TakeAD rounds" in second.stdout
    progress = json.loads((out / "progress.json").read_text())
    assert set(progress["seconds"]) == set(progress["done"]) and all(v >= 0 for v in progress["seconds"].values())
    assert progress["seconds"]["r2/collect"] > 0  # kept from before the crash


def test_actors_drive_the_broadcast_version(crashed_then_resumed):
    out = crashed_then_resumed[0]
    index = [json.loads(x) for x in (out / "store" / "index.jsonl").read_text().splitlines()]
    assert {r["policy_version"] for r in index if r["round"] == 1} == {0}  # the IL policy
    assert {r["policy_version"] for r in index if r["round"] == 2} == {1}  # round 1's weights


def test_resume_after_a_failure_during_collection(tmp_path):
    from learner.run import RunRequest, run

    out = tmp_path / "smoke"

    def die_mid_collection(status) -> None:  # the round loop's collection callback
        if 0 < status.stored < status.target:
            raise Crash(f"injected failure in stage r{status.round}/collect after {status.stored} samples")

    with pytest.raises(Crash, match="injected failure in stage r1/collect"):
        run(RunRequest(str(out), "smoke", FAST, rounds=1), log=lambda s: None, on_status=die_mid_collection)
    before = [json.loads(x) for x in (out / "store" / "index.jsonl").read_text().splitlines()]
    assert 0 < sum(r["samples"] for r in before) < 150
    second = _takead("run", "--resume", str(out), "--quiet")
    assert second.returncode == 0, second.stderr[-2000:]
    after = [json.loads(x) for x in (out / "store" / "index.jsonl").read_text().splitlines()]
    assert after[:len(before)] == before  # what was stored stays, the round is completed, not redone
    collect = json.loads((out / "round-01" / "collect.json").read_text())
    had = sum(r["samples"] for r in before)
    assert collect["target"] == 150 and collect["stored"] >= 150  # the round's total, not 150 more
    assert collect["new"] == collect["stored"] - had == sum(r["samples"] for r in after) - had
    assert collect["stored"] < 150 + 2 * 50 + 40  # overshoot: at most the actors' last chunks (2 × 50 steps) + in flight
    assert [r["round"] for r in json.loads((out / "summary.json").read_text())] == [0, 1]


def test_run_refuses_to_overwrite_a_run(crashed_then_resumed):
    out = crashed_then_resumed[0]
    again = _takead("run", "--preset", "smoke", "--out", str(out), "--quiet")
    assert again.returncode == 2 and "--resume" in again.stderr
