"""``takead report`` from a partial work directory: the blocks it has products for are regenerated
(with an earlier generation's rows from ``before.json`` below Tables I/II and IV); every other block
keeps what it showed and its records. No simulator: the products are written here."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from takead.app.cli import main
from takead.app.report import Report
from takead.app.workdir import ExperimentConfig
from takead.errors import InputError
from takead.metrics import ABILITIES

ROOT = Path(__file__).resolve().parents[1]


def doc(ds: float, **extra) -> dict:
    return {"policy": "p", "ds": ds, "sr": ds / 2, "efficiency": 100.0, "comfort": 80.0, "rc": 90.0, "is": 0.8,
            "timeouts": 1, "infractions": {"blocked": 0, "collision_vehicle": 2},
            "abilities": {**{a: ds for a in ABILITIES}, "mean": ds}, "routes": [], **extra}


def block(text: str, name: str) -> str:
    return re.search(rf"<!-- BEGIN {name} -->\n(.*?)<!-- END {name} -->", text, re.S).group(1)


@pytest.fixture
def work(tmp_path):
    w = tmp_path / "work"
    (w / "il-s0").mkdir(parents=True)
    for name, ds in (("idm", 79.0), ("expert", 95.0), ("expert-binned", 93.0)):
        (w / f"eval-{name}.json").write_text(json.dumps(doc(ds)))
    (w / "il-s0" / "eval.json").write_text(json.dumps(doc(66.0)))
    (w / "il-s0" / "l2.json").write_text(json.dumps({"l2/mean": 1.2}))
    (w / "ablation-il.json").write_text(json.dumps([{**doc(60.0), "variant": "hybrid"}]))
    return w


def test_a_partial_work_directory_regenerates_its_tables_and_keeps_the_others(work, tmp_path):
    out = tmp_path / "results"
    out.mkdir()
    shutil.copy(ROOT / "results" / "README.md", out / "README.md")
    before_text = (out / "README.md").read_text()
    previous = [{"table": "III", "row": "il-v1", "env": "merge-v0", "ds": 49.2, "sr": 0.0},
                {"table": "lr-schedule", "row": "TakeAD v1", "schedule": "constant", "rounds": []},
                {"table": "I/II", "row": "il", "ds": 1.0, "sr": 0.0}]  # a table-1 record: replaced, not kept
    (out / "results.json").write_text(json.dumps(previous))
    (out / "before.json").write_text(json.dumps([{"table": "I/II", "row": "il-v1", "seed": 0, **doc(55.0), "l2": 1.3},
                                                 {"table": "IV", "row": "il-v1", **doc(52.0), "variant": "hybrid"}]))
    report = Report(ExperimentConfig(str(work), seeds=(0,)), str(out))
    report.write()
    text = (out / "README.md").read_text()
    t1 = block(text, "table-1")
    rows = [line.split(" | ")[0].lstrip("| ") for line in t1.splitlines() if line.startswith("| ") and "---" not in line]
    assert rows[1:] == ["IDM (rule-based baseline)", "TakeAD w.o. post (IL)", "Expert through the policy's control bins",
                        "Expert (privileged, the PDM-Lite row)", "before: IL v1"]
    assert "| TakeAD w.o. post (IL) | 1 | 66.00 |" in t1 and "| before: IL v1 | 1 | 55.00 |" in t1
    t4 = block(text, "table-4")
    assert "| il | hybrid | 60.00 |" in t4 and "| il-v1 | hybrid | 52.00 |" in t4
    # no products for these: kept word for word, with their records
    for name in ("rounds", "labels", "table-3", "table-5", "videos"):
        assert block(text, name) == block(before_text, name), name
        assert name in report.kept
    assert block(text, "lr-schedule") == block(before_text, "lr-schedule")  # v1's: no experiment makes it any more
    assert "table-1" not in report.kept and "table-4" not in report.kept
    records = json.loads((out / "results.json").read_text())
    got = {(r["table"], r["row"]) for r in records}
    assert {("I/II", "il"), ("I/II", "il-v1"), ("I/II", "expert-binned"), ("IV", "il"), ("IV", "il-v1"),
            ("III", "il-v1"), ("lr-schedule", "TakeAD v1")} <= got
    assert [r["ds"] for r in records if (r["table"], r["row"]) == ("I/II", "il")] == [66.0]


def test_an_empty_page_says_what_to_run_and_a_bad_before_file_is_named(work, tmp_path):
    out = tmp_path / "results"
    out.mkdir()
    names = ("table-1", "rounds", "labels", "table-3", "table-4", "table-5", "simpo", "simpo-arms", "lr-schedule",
             "videos", "wall-times")
    (out / "README.md").write_text("".join(f"<!-- BEGIN {n} -->\n<!-- END {n} -->\n" for n in names))
    Report(ExperimentConfig(str(work), seeds=(0,)), str(out)).write()
    text = (out / "README.md").read_text()
    assert "_Not run yet: `takead experiment takead`._" in block(text, "rounds")
    assert "_Not run yet: `takead experiment takead`" in block(text, "labels")
    assert "TakeAD w.o. post (IL)" in block(text, "table-1")
    assert "_Not run yet: `takead experiment simpo`._" in block(text, "simpo")
    assert "_Not run yet: `takead experiment simpo-arms`._" in block(text, "simpo-arms")
    bad = tmp_path / "before.json"
    bad.write_text(json.dumps({"il": 1}))
    with pytest.raises(InputError, match="before.json: not a list of result records"):
        Report(ExperimentConfig(str(work), seeds=(0,)), str(out), str(bad))


def routes(scores: list[float]) -> list[dict]:
    return [{"scenario": "merge", "seed": i, "score": x, "success": x == 100.0} for i, x in enumerate(scores)]


def test_the_tables_read_the_round_each_run_chose_on_val_paired_by_route(work, tmp_path):
    # tagged as `takead experiment` tags them: the report names rows itself, whatever the tags say
    (work / "il-s0" / "eval.json").write_text(json.dumps(doc(66.0, routes=routes([60.0, 70.0, 68.0]), row="il", seed=0)))
    run = work / "takead-s0"
    for r, ds in ((1, 90.0), (2, 75.0)):  # round 1 scores best on test, but val chose round 2
        (run / f"round-{r:02d}").mkdir(parents=True)
        tagged = doc(ds, routes=routes([ds - 5, ds, ds + 5]), row="il", seed=0, policy=str(run / f"round-{r:02d}"))
        (run / f"round-{r:02d}" / "eval.json").write_text(json.dumps(tagged))
    (run / "chosen.json").write_text(json.dumps({"round": 2, "checkpoint": "round-02", "chosen_by": "best DS on val"}))
    out = tmp_path / "results"
    out.mkdir()
    shutil.copy(ROOT / "results" / "README.md", out / "README.md")
    Report(ExperimentConfig(str(work), seeds=(0,)), str(out)).write()
    t1 = block((out / "README.md").read_text(), "table-1")
    assert "| TakeAD (takeover data only) | 1 | 75.00 |" in t1
    assert "TakeAD (takeover data only) − IL (paired by seed, n = 1): DS 9.00" in t1
    assert "by route (3 routes × 1 seed(s), each route resampled with all its seeds) DS +9.00 " \
           "[95 % +5.00, +12.00]" in t1 and "seed 0 → 2" in t1
    records = json.loads((out / "results.json").read_text())
    assert {(r["row"], r["ds"]) for r in records if r["table"] == "I/II" and r.get("seed") == 0} == {("il", 66.0),
                                                                                                 ("takead", 75.0)}
    # the checkpoint path is the work directory's, not this machine's
    assert [r["policy"] for r in records if r["table"] == "I/II" and r["row"] == "takead"] == ["takead-s0/round-02"]
    head = [r for r in records if r["table"] == "headline"]
    assert head[0]["rounds"] == [2] and head[0]["delta_ds_by_route"]["mean"] == pytest.approx(9.0)



def fake_run(run: Path, stats: dict[int, dict], chosen: int, new_records: bool) -> None:
    """A finished run's products as the report reads them: each round's checkpoint config with the
    store's figures of every round so far (``meta.store``), the round records, the chosen round."""
    records = [{"round": 0, **doc(66.0, split="val", n_routes=3)}]
    for r in stats:
        (run / f"round-{r:02d}").mkdir(parents=True)
        store = {str(k): stats[k] for k in stats if k <= r}
        (run / f"round-{r:02d}" / "config.json").write_text(json.dumps({"meta": {"round": r, "store": store}}))
        (run / f"round-{r:02d}" / "collect.json").write_text(json.dumps({"totals": {"km": 2.0}}))
        extra = {"collection_km": 4.0, "expert_labels": stats[r]["expert_labels"]} if new_records else {}
        records.append({"round": r, **doc(70.0 + r, split="val", n_routes=3), "collection_takeovers_per_km": 3.0 / r,
                        "takeover_samples": stats[r]["samples"], **extra})
    (run / "summary.json").write_text(json.dumps(records))
    (run / f"round-{chosen:02d}" / "eval.json").write_text(json.dumps(doc(80.0, routes=routes([70.0, 80.0, 90.0]))))
    for f in ("model.safetensors", "vocab.safetensors"):  # the rest of the chosen checkpoint
        (run / f"round-{chosen:02d}" / f).write_text(f)
    (run / "chosen.json").write_text(json.dumps({"round": chosen, "checkpoint": f"round-{chosen:02d}"}))


def test_a_rows_expert_labels_are_its_rounds_store_counts_up_to_the_chosen_round(work, tmp_path):
    (work / "il-s0" / "eval.json").write_text(json.dumps(doc(66.0, routes=routes([60.0, 70.0, 68.0]))))
    # an oracle run of before issue 37 (its store did not count the pre-trigger labels apart) ...
    old = {r: {"samples": 1000 * r, "policy_samples": 5000 * r, "segments": 9, "by_trigger": {}} for r in (1, 2, 3)}
    fake_run(work / "dagger-all-s0", old, chosen=2, new_records=False)
    # ... and a takeover-only run that counts every label by where it sits
    new = {r: {"samples": 800, "policy_samples": 0, "labels": {"takeover": 700, "pre": 100, "policy": 0},
               "expert_labels": 800} for r in (1, 2)}
    fake_run(work / "takead-s0", new, chosen=1, new_records=True)
    out = tmp_path / "results"
    out.mkdir()
    shutil.copy(ROOT / "results" / "README.md", out / "README.md")
    Report(ExperimentConfig(str(work), seeds=(0,)), str(out)).write()
    records = json.loads((out / "results.json").read_text())
    t1 = {r["row"]: r for r in records if r["table"] == "I/II" and r["row"] in ("takead", "dagger-all")}
    store = json.loads((work / "dagger-all-s0" / "round-02" / "config.json").read_text())["meta"]["store"]
    assert t1["dagger-all"]["expert_labels"] == sum(s["samples"] + s["policy_samples"] for s in store.values()) == 18000
    assert t1["dagger-all"]["round"] == 2 and t1["dagger-all"]["labels"] == {"takeover+pre": 3000, "policy": 15000}
    assert t1["takead"]["expert_labels"] == 800 and t1["takead"]["labels"] == {"takeover": 700, "pre": 100, "policy": 0}
    text = (out / "README.md").read_text()
    assert "TakeAD (takeover data only) − IL" in block(text, "table-1")
    assert "expert labels to the chosen round 800 (4.4 % of `dagger-all`'s)" in block(text, "table-1")
    # the rounds table: labels so far, and a round's own per km of its collection (collection_km, else collect.json's)
    rounds = block(text, "rounds")
    assert "| DAgger, every state labelled (oracle reference) | 2 | 1 | 72.00 |" in rounds
    assert "| 18000 | 6000.0 |" in rounds and "| 1600 | 200.0 |" in rounds
    labels = block(text, "labels")
    assert "| DAgger, every state labelled (oracle reference) | 3 | 1 | 73.00 | 36000 | 1.00 |" in labels
    assert "| TakeAD (takeover data only) | 0 | 1 | 66.00 | 0 | — |" in labels and "fig_labels.png" in labels
    assert (out / "fig_labels.png").is_file()
    got = [(r["row"], r["round"], r["expert_labels"]) for r in records if r["table"] == "labels"]
    assert got == [("takead", 0, 0), ("takead", 1, 800), ("takead", 2, 1600),
                   ("dagger-all", 0, 0), ("dagger-all", 1, 6000), ("dagger-all", 2, 18000), ("dagger-all", 3, 36000)]


def test_pooled_interval_pools_the_routes_of_every_pair():
    from takead.breakdown import paired_interval, pooled_interval

    il, new = doc(0, routes=routes([50.0, 60.0])), doc(0, routes=routes([55.0, 60.0]))
    mean, lo, hi = pooled_interval([(il, new), (il, doc(0, routes=routes([50.0, 70.0])))])
    assert mean == 3.75 and 0.0 <= lo <= mean <= hi <= 10.0
    assert pooled_interval([(il, new)])[1:] == paired_interval(il, new)


def test_a_table5_row_names_the_seeds_that_read_another_runs_round():
    from takead.app.report import _same_as_note

    assert _same_as_note({0: "t5-both-s0", 1: "t5-both-s1"}, 1) == ""
    assert _same_as_note({0: "dagger-all-s0", 1: "dagger-all-s1"}, 1) == " (= `dagger-all`'s round 1)"
    assert _same_as_note({0: "dagger-all-s0", 1: "dagger-all-s1", 2: "t5-dagger-only-s2"}, 1) == \
        " (= `dagger-all`'s round 1 in seeds 0, 1)"
    assert _same_as_note({0: "t5-x-s0", 2: "dagger-all-s2"}, 2) == " (= `dagger-all`'s round 2 in seed 2)"


def test_a_row_that_chose_round_0_ships_no_second_copy_of_the_il(work, tmp_path):
    for f in ("config.json", "model.safetensors", "vocab.safetensors"):
        (work / "il-s0" / f).write_text(f)
    (work / "il-s0" / "eval.json").write_text(json.dumps(doc(66.0, routes=routes([60.0, 70.0, 68.0]))))
    run = work / "takead-paper-s0"  # chose round 0: its chosen checkpoint is the IL's directory
    run.mkdir()
    (run / "chosen.json").write_text(json.dumps({"round": 0, "checkpoint": "../il-s0", "chosen_by": "best DS on val"}))
    out = tmp_path / "results"
    (out / "checkpoints" / "takead-paper").mkdir(parents=True)  # a stale copy from an earlier report
    (out / "checkpoints" / "takead-paper" / "model.safetensors").write_text("old")
    shutil.copy(ROOT / "results" / "README.md", out / "README.md")
    report = Report(ExperimentConfig(str(work), seeds=(0,)), str(out))
    report.write()
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["il"]
    assert (out / "checkpoints" / "il" / "model.safetensors").read_text() == "model.safetensors"
    assert report.same_checkpoint == {"takead-paper": "il"}
    t1 = block((out / "README.md").read_text(), "table-1")
    assert "| TakeAD (paper's settings) | 1 | 66.00 |" in t1 and "seed 0 → 0" in t1


def test_every_seeds_il_is_shipped_the_first_as_il(work, tmp_path):
    for seed in (0, 1):  # the rows of seed 1 start from il-s1: its weights are kept too
        (work / f"il-s{seed}").mkdir(exist_ok=True)
        for f in ("config.json", "model.safetensors", "vocab.safetensors"):
            (work / f"il-s{seed}" / f).write_text(f"{f} {seed}")
    report = Report(ExperimentConfig(str(work), seeds=(0, 1)), str(tmp_path / "results"))
    assert report.checkpoints() == ["il", "il-s1"]
    assert (tmp_path / "results" / "checkpoints" / "il-s1" / "model.safetensors").read_text() == "model.safetensors 1"


def test_the_interval_over_seeds_resamples_routes_with_all_their_seeds():
    """Three seeds' Δ on one route move together: the cluster bootstrap resamples 2 routes (each with
    its 3 pairs), so its interval is wider than that of 6 independent pairs would be."""
    from takead.breakdown import pooled_interval

    def ev(scores):
        return {"routes": [{"scenario": "merge", "seed": i, "score": x, "success": False} for i, x in enumerate(scores)]}

    base = ev([50.0, 50.0])
    pairs = [(base, ev([60.0, 40.0]))] * 3  # route 0: +10 in every seed, route 1: −10 in every seed
    mean, lo, hi = pooled_interval(pairs, resamples=4000)
    assert mean == 0.0 and lo == pytest.approx(-10.0) and hi == pytest.approx(10.0)  # all of one route, or all of the other
    assert pooled_interval(pairs[:1], resamples=4000) == (mean, lo, hi)  # one seed: the plain paired bootstrap


def test_the_report_gathers_the_same_blocks_in_any_order(tmp_path):
    """Blocks are pure: each gathers its body and records from the work directory (here the committed
    runs), so asking for them in another order gives the same page and the same results.json."""
    cfg = ExperimentConfig(str(ROOT / "results" / "runs"), seeds=(0, 1, 2))
    previous = json.loads((ROOT / "results" / "results.json").read_text())
    report = Report(cfg, str(tmp_path / "a"))
    forward = report.blocks(previous)
    methods = {"table-1": report.table1, "rounds": report.table_rounds, "labels": report.table_labels,
               "table-3": report.table3, "table-4": report.table4, "table-5": report.table5,
               "simpo": report.table_simpo, "simpo-arms": report.table_simpo_arms, "videos": report.videos,
               "wall-times": lambda: report.wall_times(previous)}
    assert list(methods) == list(forward)
    backward = {name: methods[name]() for name in reversed(list(methods))}
    assert {k: backward[k] for k in forward} == forward
    assert forward["table-1"].records and forward["simpo"].records  # something was gathered


def test_a_report_into_a_fresh_directory_writes_a_whole_page_from_runs_kept_without_weights(tmp_path, capsys):
    out = tmp_path / "fresh"  # no README.md there to fill: the report writes its own page
    assert main(["report", "--work", str(ROOT / "results" / "runs"), "--out", str(out)]) == 0
    text = (out / "README.md").read_text()
    for name in [*Report(ExperimentConfig(str(ROOT / "results" / "runs")), str(tmp_path / "x")).blocks([]), "summary"]:
        assert f"<!-- BEGIN {name} -->" in text, name
    assert "| `takead-rules` |" in block(text, "summary") and "TakeAD w.o. post (IL)" in block(text, "table-1")
    from takead.app.report import _ms

    probes = [json.loads(p.read_text())["takeovers_per_km"] for s in (0, 1, 2)
              if (p := ROOT / "results" / "runs" / f"takead-rules-s{s}" / "round-05" / "probe.json").is_file()]
    # the label-efficiency table: round 5's val DS, labels and collection rate over the three seeds, its rate
    # on the fixed probe routes over the seeds that drove them
    assert len(probes) == 3 and f"| TakeAD, rule triggers too (takeover data only) | 5 | 3 | 87.97 ± 1.62 | 7598 ± 11 | " \
           f"3.21 ± 0.10 | {_ms(probes)} |" in block(text, "labels")
    rows = {(r["row"], r["seed"]): r for r in json.loads((out / "results.json").read_text())
            if r["table"] == "I/II" and "seed" in r}
    rules, takead = rows[("takead-rules", 0)], rows[("takead", 0)]  # each row and seed: its triggers and round
    assert rules["triggers"] == ["collision_risk", "red_light", "stop_sign", "speeding", "off_route", "emergency", "stall"]
    assert takead["triggers"] == ["collision_risk", "stall"] and rules["round"] == 5 and rules["expert_labels"] == 7599
    printed = capsys.readouterr().out
    assert "checkpoints/takead-rules: not copied" in printed and "holds no weights" in printed  # said, not a traceback


def test_the_simpo_arms_block_prints_each_splits_noise_floor_beside_its_table(tmp_path):
    from takead.app import simpo_arms as arms

    learner = {h: {"agree": [0.7, 0.8], "margin": [-0.02, -0.01]} for h in arms.HEADS} | {"pairs": 10}
    screen = [{"setting": "anchor-lr1e-05", "arm": "anchor", "rejected": None, "lr": 1e-5, "seed": 0, "ds": 80.0,
               "sr": 50.0, "base_ds": 81.0, "delta_ds": -1.0, "ci95": [-2.0, 0.5], "learner": learner}]
    paired = [{"setting": "anchor-lr1e-05", "arm": "anchor", "rejected": None, "lr": 1e-5, "split": "ext",
               "seeds": [0], "routes": 448, "base_ds": 81.0, "ds": 80.5, "base_sr": 50.0, "sr": 49.0,
               "delta_ds": -0.5, "ci95": [-1.5, 0.5]}]
    work, out = tmp_path / "work", tmp_path / "out"
    (out / "analysis" / "noise-floor").mkdir(parents=True)
    work.mkdir()
    (work / arms.CHOICE).write_text(json.dumps({"row": "takead-rules", "seeds": [0], "screen": screen,
                                                "choice": {"anchor": 1e-5}, "paired": paired}))
    report = Report(ExperimentConfig(work=str(work), seeds=(0,)), out)
    body = report.table_simpo_arms().body
    assert "noise floor on val" not in body and "noise floor on ext" not in body  # none measured: none printed
    for split, value in (("val", 0.88), ("ext", 1.23)):
        (out / "analysis" / "noise-floor" / f"takead-rules-{split}-1e-3.json").write_text(json.dumps({"ds_range": value}))
    body = report.table_simpo_arms().body
    assert "noise floor on val (DS range of 1e-3 weight copies): 0.88" in body.split("| arm |")[0]  # above the screen
    assert "noise floor on ext (DS range of 1e-3 weight copies): 1.23" in body.split("| ext |")[0].split("DS start")[0]


def test_table_iii_gives_each_row_its_gap_to_the_il_paired_by_episode(tmp_path):
    """Zero-shot entries with their episodes get ΔDS against the IL with a bootstrap interval over the
    episodes both ran; an entry written before episodes were kept says so instead of a number."""
    def zs(scores: list[float], **extra) -> dict:
        episodes = [{"scenario": "merge-v0", "seed": k, "score": s, "success": s == 100.0, "ended": "completed"}
                    for k, s in enumerate(scores)]
        return {**doc(sum(scores) / len(scores)), "routes": episodes, **extra}

    work = tmp_path / "work"
    work.mkdir()
    legacy = {k: v for k, v in doc(40.0).items() if k != "routes"}
    (work / "zeroshot.json").write_text(json.dumps({
        "merge-v0/il": zs([20.0, 40.0, 60.0, 80.0]), "merge-v0/takead": zs([30.0, 50.0, 70.0, 90.0]),
        "merge-v0/dagger-all": legacy}))
    block3 = Report(ExperimentConfig(str(work), seeds=(0,)), str(tmp_path / "out")).table3()
    rec = {r["row"]: r for r in block3.records}
    assert rec["takead"]["delta_ds_vs_il"] == {"mean": 10.0, "ci95": [10.0, 10.0]}  # +10 on every episode
    assert "delta_ds_vs_il" not in rec["dagger-all"] and "delta_ds_vs_il" not in rec["il"]
    assert "| merge-v0 | +10.00 [+10.00, +10.00] | no episodes kept |" in block3.body
    (work / "zeroshot.json").write_text(json.dumps({"merge-v0/il": legacy, "merge-v0/takead": legacy}))
    assert "paired by episode" not in Report(ExperimentConfig(str(work), seeds=(0,)), str(tmp_path / "o2")).table3().body


def test_simpo_in_every_round_is_paired_with_the_same_starts_as_the_offline_arms(tmp_path):
    """Arm (d)'s row: each seed's checkpoint of the SimPO-in-every-round run against that seed's start
    (``ARMS_ROW``'s chosen round), per split, seeds pooled; a seed whose run has no evaluation yet is
    left out of its split."""
    from takead.app import simpo_arms as arms

    def ev(path: Path, scores: list[float]) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        routes = [{"scenario": "merge", "seed": k, "score": x, "success": x == 100.0} for k, x in enumerate(scores)]
        path.write_text(json.dumps({"ds": sum(scores) / len(scores), "sr": 0.0, "routes": routes}))

    starts = {s: tmp_path / f"start-{s}" for s in (0, 1)}
    runs = {s: tmp_path / f"every-{s}" for s in (0, 1)}
    for s in (0, 1):
        ev(starts[s] / "eval.json", [50.0, 60.0])
        ev(starts[s] / "eval-ext.json", [50.0, 60.0, 70.0])
        ev(runs[s] / "eval.json", [52.0, 62.0])
    ev(runs[0] / "eval-ext.json", [40.0, 50.0, 60.0])  # seed 1 has no ext evaluation yet
    every = {s: arms.EveryRound(runs[s], 4 + s, "argmax", 1e-5) for s in (0, 1)}
    rows = arms.paired(tmp_path, [0, 1], starts, {}, every)
    got = {r["split"]: r for r in rows}
    assert {r["arm"] for r in rows} == {arms.EVERY_ROUND} and (got["test"]["rejected"], got["test"]["lr"]) == ("argmax", 1e-5)
    assert got["test"]["rounds"] == {"0": 4, "1": 5}  # each seed's chosen round, as its run chose it
    assert got["test"]["seeds"] == [0, 1] and got["test"]["delta_ds"] == pytest.approx(2.0)
    assert got["ext"]["seeds"] == [0] and got["ext"]["delta_ds"] == pytest.approx(-10.0) and got["ext"]["routes"] == 3
    assert arms.paired(tmp_path, [0, 1], starts, {}) == []  # no run: no row
    every[1] = arms.EveryRound(runs[1], 5, "recorded", 1e-5)
    with pytest.raises(ValueError, match="differ in their SimPO setting"):  # one row, one setting
        arms.paired(tmp_path, [0, 1], starts, {}, every)
