"""The failure breakdown: a learned policy's evaluation records its branches' decisions at each
infraction and at the end; ``takead breakdown`` tabulates them per scenario type."""

import json

from takead.app.cli import main
from takead.breakdown import breakdown, disagree, markdown, paired_delta, paired_interval


def _route(scenario, seed, score, success, ended, kinds=(), decision=None):
    return {"scenario": scenario, "seed": seed, "score": score, "success": success, "ended": ended,
            "infractions": [{"kind": k, "step": 3, "time": 0.6, "detail": ""} for k in kinds],
            "decisions": [] if decision is None else [{"at": kinds[0] if kinds else f"end:{ended}", **decision}]}


APART = {"control_branch": [0.7, 0.0, 0.0], "trajectory_branch": [0.0, 0.0, -0.3], "executed": [0.35, 0.0, -0.15],
         "plan_end": [10.0, -3.5], "creeping": False, "disagree": True, "recent_disagree": 4, "recent_steps": 10}
AGREE = {"control_branch": [0.0, 1.0, 0.0], "trajectory_branch": [0.0, 1.0, 0.05], "executed": [0.0, 1.0, 0.02],
         "plan_end": [0.0, 0.0], "creeping": True}


def test_breakdown_counts_endings_infractions_and_branch_decisions():
    doc = {"routes": [_route("cut_in", 1, 20.0, False, "collision", ["collision_vehicle"], APART),
                      _route("cut_in", 2, 100.0, True, "completed"),
                      _route("stop_sign", 1, 50.0, False, "timeout", (), AGREE)]}
    rows = {b.scenario: b for b in breakdown(doc)}
    cut, stop = rows["cut_in"], rows["stop_sign"]
    assert (cut.routes, cut.successes, cut.sr, round(cut.ds, 1)) == (2, 1, 50.0, 60.0)
    assert cut.ended == {"collision": 1} and cut.infractions == {"collision_vehicle": 1}
    assert (cut.explained, cut.disagree, cut.disagree_before, cut.braking, cut.creeping) == (1, 1, 1, 0, 0)
    assert (stop.explained, stop.disagree, stop.disagree_before, stop.braking, stop.creeping) == (1, 0, 0, 1, 1)
    assert disagree(APART) and not disagree(AGREE)
    off = {"routes": [{**_route("exit", 3, 96.0, False, "completed"), "off_road_pct": 4.0}]}
    assert breakdown(off)[0].ended == {"completed off-road": 1}
    new = {"routes": [_route("cut_in", 1, 90.0, True, "completed"), _route("stop_sign", 1, 50.0, False, "timeout"),
                      _route("merge", 9, 100.0, True, "completed")]}  # merge/9 is not in the base: not paired
    delta = paired_delta(doc, new)
    assert delta["all"] == (35.0, 50.0, 2) and delta["cut_in"] == (70.0, 100.0, 1)
    lo, hi = paired_interval(doc, new)
    assert lo <= 35.0 <= hi and (lo, hi) == paired_interval(doc, new)  # around the mean, reproducible
    table = markdown(breakdown(new), delta)
    assert "| cut_in | 1 | 100 | 90.0 |" in table and "Paired over 2 routes: ΔDS +35.00, ΔSR +50.0." in table


def test_a_learned_policy_explains_each_infraction_and_the_end(tiny_ckpt, tmp_path, capsys):
    from takead.evaluate import report, run_route
    from takead.policy.agent import LearnedPolicy
    from takead.scenarios import split_routes

    specs = split_routes("val", n=3)
    logs = [run_route(LearnedPolicy.load(tiny_ckpt), s) for s in specs]
    for log in logs:
        assert log.decisions and log.decisions[-1]["at"] == f"end:{log.ended}"
        assert [d["at"] for d in log.decisions[:-1]] == [i.kind for i in log.infractions]
        assert set(log.decisions[-1]) >= {"control_branch", "trajectory_branch", "executed", "plan_end", "creeping",
                                          "disagree", "recent_disagree", "recent_steps"}
        assert 1 <= log.decisions[-1]["recent_steps"] <= 10
    path = tmp_path / "eval.json"
    path.write_text(json.dumps(report("tiny", logs, {"split": "val"})))
    assert main(["breakdown", str(path), "--vs", str(path), "--md", str(tmp_path / "b.md")]) == 0
    out = capsys.readouterr().out
    assert "Failures of tiny (val, 3 routes)" in out
    assert "Paired over 3 routes: ΔDS +0.00 (95 % route bootstrap [+0.00, +0.00])" in out
    assert (tmp_path / "b.md").read_text().strip() == out.strip()
    (tmp_path / "bad.json").write_text("{}")
    assert main(["breakdown", str(tmp_path / "bad.json")]) == 2
    assert "not a takead eval report" in capsys.readouterr().err
    assert main(["breakdown", str(tmp_path / "missing.json")]) == 2
