"""Table III's bookkeeping (``takead experiment zeroshot``) without a simulator: what it keeps of
each episode, and which entries it runs again."""

from __future__ import annotations

import json


def test_zero_shot_keeps_every_episode_and_runs_again_an_entry_that_kept_none(tmp_path, monkeypatch):
    """``takead experiment zeroshot`` keeps each episode's score (Table III's paired intervals); an entry
    of an earlier generation without them is run again, a complete one is not (no simulator: the
    evaluation is replaced by one that scores episode k as 10·k)."""
    from takead.app import experiments
    from takead.app.definitions import ZERO_SHOT_EPISODE
    from takead.app.workdir import ExperimentConfig

    ran = []

    def fake_evaluate(policy, specs, workers, pools):
        ran.append([s.seed for s in specs])
        return specs

    def fake_report(ckpt, specs, extra):
        routes = [{"scenario": s.scenario, "seed": s.seed, "score": 10.0 * s.seed, "success": False,
                   "ended": "timeout", "decisions": ["dropped"]} for s in specs]
        return {"ds": 15.0, "routes": routes, **extra}

    monkeypatch.setattr(experiments, "evaluate", fake_evaluate)
    monkeypatch.setattr(experiments, "report", fake_report)
    monkeypatch.setattr(experiments, "checkpoint_policy", lambda path: path)
    cfg = ExperimentConfig(str(tmp_path / "work"), preset="smoke", seeds=(0,), zero_shot_episodes=4,
                           zero_shot_envs=("merge-v0",))
    runner = experiments.Runner(cfg)
    monkeypatch.setattr(runner, "zeroshot_checkpoints", lambda: {"il": tmp_path / "il", "takead": tmp_path / "t"})
    (runner.work / "zeroshot.json").write_text(json.dumps({"merge-v0/il": {"ds": 1.0}}))  # no episodes kept
    runner.zeroshot()
    doc = json.loads((runner.work / "zeroshot.json").read_text())
    assert ran == [[0, 1, 2, 3]] * 2 and doc["merge-v0/il"]["ds"] == 15.0
    assert [tuple(e) for e in doc["merge-v0/takead"]["routes"]] == [ZERO_SHOT_EPISODE] * 4
    assert [e["score"] for e in doc["merge-v0/takead"]["routes"]] == [0.0, 10.0, 20.0, 30.0]
    runner.zeroshot()
    assert len(ran) == 2  # both complete: nothing ran again
