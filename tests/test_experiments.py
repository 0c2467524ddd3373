"""`takead experiment all` + `takead report` on the smoke preset: every table gets measured rows,
the report fills every block, checkpoints are committed-size safetensors that `takead eval`
reloads, and a rerun redoes nothing."""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import asdict
from pathlib import Path

import pytest

from takead.actors.takeover import TRIGGERS
from takead.app.cli import main
from takead.app.definitions import ROWS, TIERS
from takead.app.workdir import chosen_checkpoint
from takead.config import LearnerConfig, TakeoverConfig
from takead.presets import load_preset

ROOT = Path(__file__).resolve().parents[1]
ARGS = ["--preset", "smoke", "--seeds", "0", "--rounds", "1", "--strategy-rounds", "1", "--local",
        "--eval-routes", "1", "--episodes", "1", "--workers", "1", "--actors", "1", "--set", "run.samples=30",
        "--set", "run.eval_workers=1", "--videos", "1", "--zero-shot-envs", "highway-fast-v0",
        "--set", "demos.samples=600", "--set", "demos.scene=false", "--set", "rollout.scene=false"]
# (Foxglove scenes are test_demo's and test_collect's subject, not this one's)
pytestmark = [pytest.mark.e2e, pytest.mark.timeout(2400)]  # the module's fixture runs every experiment once
# (in this process: `--local` runs, one evaluation / demo worker; Ray is covered where it is the subject)


def _index(run_dir: Path) -> list[dict]:
    return [json.loads(x) for x in (run_dir / "store" / "index.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    work = tmp_path_factory.mktemp("exp") / "work"
    assert main(["experiment", "all", "--work", str(work), *ARGS]) == 0
    return work


def test_every_experiment_leaves_its_products(experiment):
    w = experiment
    for p in ("eval-idm.json", "eval-expert.json", "eval-expert-binned.json",
              "il-s0/eval.json", "il-s0/eval-val.json", "il-s0/l2.json", *[f"{row}-s0/summary.json" for row in ROWS],
              *[f"{row}-s0/round-01/eval-val.json" for row in ROWS], "ablation-il.json",
              *[f"{row}-s0/round-{r:02d}/probe.json" for row in ROWS for r in (0, 1)],
              "ablation-dagger-all.json", "zeroshot.json", "dagger-all-s0/round-01/eval.json",
              *[f"t5-{n}-s0/round-01/eval.json" for n in ("dagger-only", "simpo-only", "trajectory-only", "control-only")]):
        assert (w / p).is_file(), p
    for row in ROWS:  # the round chosen on val is tested (round 0: the IL itself)
        chosen = chosen_checkpoint(w / f"{row}-s0")
        assert (chosen / "eval.json").is_file() and (chosen / "l2.json").is_file()
        assert json.loads((chosen / "eval.json").read_text())["split"] == "test"
    # each row learns from the data its name says (the paper's row: the paper's triggers, no relabels);
    # a smoke round ends before the oracle's first batch of policy steps leaves an actor, so only the
    # takeover rows' absence of them is checked
    for row, tier in (("takead", "takeover"), ("takead+pre", "takeover+pre"), ("dagger-all", "every-state")):
        ran = json.loads((w / f"{row}-s0" / "run.json").read_text())["config"]["takeover"]
        assert ran == asdict(load_preset("smoke", list(TIERS[tier])).takeover), row
    for row in ("takead", "takead+pre", "takead-paper", "takead-rules"):
        assert all(x["kind"] == "takeover" for x in _index(w / f"{row}-s0")), row
    rules = json.loads((w / "takead-rules-s0" / "run.json").read_text())["config"]["takeover"]
    takead = json.loads((w / "takead-s0" / "run.json").read_text())["config"]["takeover"]
    on = ("red_light", "stop_sign", "speeding", "off_route", "emergency")
    assert rules == {**takead, **{f"{t}_trigger": True for t in on}}  # takead's data and triggers, and the rules
    # arm (d): takead-rules' data and triggers, SimPO after DAgger inside every round (Algorithm 1)
    simpo_row = json.loads((w / "takead-rules-simpo-s0" / "run.json").read_text())["config"]
    assert simpo_row["takeover"] == rules and simpo_row["learner"]["dagger"] and simpo_row["learner"]["simpo"]
    assert {k: simpo_row["learner"][k] for k in ("simpo_data", "simpo_rejected", "simpo_anchor", "simpo_pairs")} == \
        {"simpo_data": "takeover", "simpo_rejected": "argmax", "simpo_anchor": 0.0, "simpo_pairs": "disagree"}
    losses = json.loads((w / "takead-rules-simpo-s0/round-01/config.json").read_text())["meta"]["losses"]
    assert {"dagger", "simpo"} <= set(losses), losses
    probe = json.loads((w / "takead-rules-s0/round-01/probe.json").read_text())
    assert probe["probe_routes"] == 1 and set(on) <= set(probe["triggers_on"])
    assert set(probe["starts_per_km"]) == set(TRIGGERS) and probe["union"]["name"] == "+".join(probe["triggers_on"])
    assert all(x["pre"] == 0 for x in _index(w / "takead-s0"))
    gifs = sorted(g.name for g in (w / "videos").glob("*.gif"))
    routes = {g.removesuffix(f"-{k}.gif") for g in gifs for k in ("il", "dagger-all") if g.endswith(f"-{k}.gif")}
    assert len(routes) == 1 and gifs == sorted(f"{r}-{k}.gif" for r in routes for k in ("il", "dagger-all"))
    zeroshot = json.loads((w / "zeroshot.json").read_text())
    assert sorted(zeroshot) == sorted(f"highway-fast-v0/{r}" for r in ("il", *ROWS))
    assert all(len(d["routes"]) == 1 for d in zeroshot.values())  # each episode's score kept
    assert len(json.loads((w / "eval-idm.json").read_text())["routes"]) == 1
    reference = sorted((x for x in _index(w / "dagger-all-s0") if x["round"] == 1), key=json.dumps)
    # the smoke preset's learner is the paper's (both stages, both branches): Table V's "both" is the
    # reference run's round 1 itself, read there (tested once on test), not learned again
    assert json.loads((w / "t5-same-as.json").read_text()) == {"t5-both-s0": "dagger-all-s0"}
    assert not (w / "t5-both-s0").exists()
    assert json.loads((w / "dagger-all-s0/round-01/eval.json").read_text())["split"] == "test"
    for name in ("dagger-only", "simpo-only", "trajectory-only", "control-only"):  # one set of takeovers
        t5 = w / f"t5-{name}-s0"
        assert json.loads((t5 / "round-01" / "collect.json").read_text())["collected_by"] == "../dagger-all-s0"
        assert sorted(_index(t5), key=json.dumps) == reference and "r1/collect" in json.loads(
            (t5 / "progress.json").read_text())["done"]
    t5 = json.loads((w / "t5-simpo-only-s0" / "run.json").read_text())
    assert "learner.dagger=false" in t5["request"]["overrides"] and "learner.seed=0" in t5["request"]["overrides"]
    paper = json.loads((w / "takead-paper-s0" / "run.json").read_text())["config"]
    assert paper["takeover"] == asdict(TakeoverConfig()) and paper["run"]["collect_below"] == 60
    assert paper["learner"] == asdict(LearnerConfig(seed=0))


def test_report_fills_every_table_and_ships_checkpoints(experiment, tmp_path):
    out = tmp_path / "results"
    out.mkdir()
    shutil.copy(ROOT / "results" / "README.md", out / "README.md")
    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    assert main(["report", "--work", str(experiment), "--out", str(out), "--seeds", "0", "--strategy-rounds", "1",
                 "--readme", str(tmp_path / "README.md")]) == 0
    from takead.app.headline import headline_table, shown

    assert shown((tmp_path / "README.md").read_text()) == headline_table(json.loads((out / "results.json").read_text()))
    text = (out / "README.md").read_text()
    simpo = re.search(r"<!-- BEGIN simpo -->\n(.*?)<!-- END simpo -->", text, re.S).group(1)
    takead_round = json.loads((experiment / "takead-s0" / "chosen.json").read_text())["round"]
    if takead_round == 0:  # SimPO sits on the DAgger round chosen: none here, so the block keeps what it showed
        shown = (ROOT / "results" / "README.md").read_text()
        assert simpo.strip() == re.search(r"<!-- BEGIN simpo -->\n(.*?)<!-- END simpo -->", shown, re.S).group(1).strip()
    else:
        assert "| argmax |" in simpo and "| recorded |" in simpo
    arms = re.search(r"<!-- BEGIN simpo-arms -->\n(.*?)<!-- END simpo-arms -->", text, re.S).group(1)  # its own test
    assert "Not run yet" not in text.replace(simpo, "").replace(arms, "")
    assert "TakeAD w.o. post (IL)" in text and "dagger-only" in text
    assert "TakeAD (paper's settings) − IL (paired by seed, n = 1)" in text and "of the IL-to-expert DS gap" in text
    assert "round chosen on val: seed 0 →" in text
    assert re.search(r"\| 3 \| simpo-only \| × \| ✓ \| × \| ✓ \|", text)  # Table V's stages as each run ran them
    assert re.search(r"\| 4 \| trajectory-only \| ✓ \| ✓ \| × \| × \|", text)
    both = r"\| 6 \| both: this project's DAgger \+ the paper's SimPO \(= `dagger-all`'s round 1\)"
    assert re.search(both + r" \| ✓ \| ✓ \| ✓ \| ✓ \|", text)
    records = json.loads((out / "results.json").read_text())
    tables = {(r["table"], r["row"]) for r in records}
    assert {("I/II", "idm"), ("I/II", "il"), ("I/II", "expert"), ("IV", "il"), ("IV", "dagger-all"), ("III", "il"),
            ("III", "dagger-all"), ("V", "both: this project's DAgger + the paper's SimPO"),
            *[(t, row) for row in ROWS for t in ("I/II", "fig4", "headline", "labels")]} <= tables
    assert all("ds" in r and "sr" in r for r in records if r["table"] not in ("headline", "wall-times", "lr-schedule",
                                                                              "labels"))
    # every post-optimised row says how many expert labels it learned from; only the oracle labels policy states
    for r in records:
        if r["table"] == "I/II" and r["row"] in ROWS:
            assert r["expert_labels"] == sum(r["labels"].values()), r
            assert r["labels"]["policy"] == 0 or r["row"] == "dagger-all", r
    head = {r["row"]: r for r in records if r["table"] == "headline"}
    table1 = re.search(r"<!-- BEGIN table-1 -->\n(.*?)<!-- END table-1 -->", text, re.S).group(1)
    oracle = head["dagger-all"]["expert_labels"]  # a smoke run may choose round 0 (none) in every row
    assert all(len(h["expert_labels"]) == 1 for h in head.values()) and ("% of `dagger-all`'s" in table1) == (oracle != [0])
    assert "expert labels to the chosen round" in text and (out / "fig_labels.png").is_file()
    # the run, and its test-split evaluation of the tables' round unless the run chose that round itself
    for row in ROWS:
        assert re.search(rf"\| {re.escape(row)} \| `takead experiment {re.escape(row)}` \| [12] \|", text), row
    assert "| il | `takead experiment il` | 3 |" in text  # pre-training, its test and its val evaluation
    assert f"| probe | `takead experiment probe` | {len(ROWS)} |" in text  # round 0 of each row (a smoke run)
    assert (out / "fig4_rounds.png").is_file()
    assert sorted(g.name for g in (out / "videos").glob("*.gif")) == sorted(g.name for g in (experiment / "videos").glob("*.gif"))
    # a row whose run chose round 0 is the IL itself: checkpoints/il, not a second copy
    shipped = ["il", *(row for row in ROWS
                       if json.loads((experiment / f"{row}-s0" / "chosen.json").read_text())["round"] > 0)]
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == sorted(shipped)
    for name in shipped:
        ck = out / "checkpoints" / name
        assert sorted(p.name for p in ck.iterdir()) == ["config.json", "model.safetensors", "vocab.safetensors"]
        assert main(["eval", "--policy", str(ck), "--routes", "2", "--workers", "1", "--quiet"]) == 0


def test_simpo_on_takeover_data_sits_on_the_chosen_round(experiment, tmp_path):
    # a smoke run may choose round 0 on its one val route; say it chose round 1, as a real run does
    work = tmp_path / "work"
    shutil.copytree(experiment, work, ignore=shutil.ignore_patterns("videos", "t5-*", "simpo-*"))
    (work / "takead-s0" / "chosen.json").write_text(json.dumps({"round": 1, "chosen_by": "test", "checkpoint": "round-01"}))
    assert main(["experiment", "simpo", "--work", str(work), *ARGS]) == 0
    takeover = sum(x["samples"] - (x["pre"] or 0) for x in _index(work / "takead-s0")
                   if x["round"] == 1 and x["kind"] == "takeover" and not x["discarded"])
    start = json.loads((work / "takead-s0" / "round-01" / "eval.json").read_text())
    for rejected in ("argmax", "recorded"):
        d = work / f"simpo-{rejected}-s0"
        meta = json.loads((d / "config.json").read_text())["meta"]
        assert meta["round"] == 1 and meta["offline"]["init"].endswith("takead-s0/round-01")
        assert meta["learner"]["simpo_rejected"] == rejected and meta["learner"]["simpo_data"] == "takeover"
        assert not meta["learner"]["dagger"] and "dagger" not in meta["losses"]
        assert meta["losses"]["simpo"]["pairs"] == takeover > 0  # SimPO saw the round's takeover samples only
        ev = json.loads((d / "eval.json").read_text())
        assert ev["split"] == "test" and [r["seed"] for r in ev["routes"]] == [r["seed"] for r in start["routes"]]
    out = tmp_path / "results"
    out.mkdir()
    shutil.copy(ROOT / "results" / "README.md", out / "README.md")
    assert main(["report", "--work", str(work), "--out", str(out), "--seeds", "0"]) == 0
    body = re.search(r"<!-- BEGIN simpo -->\n(.*?)<!-- END simpo -->", (out / "README.md").read_text(), re.S).group(1)
    assert [line.split(" | ")[0] for line in body.splitlines()[2:]] == ["| argmax", "| recorded"]
    records = [r for r in json.loads((out / "results.json").read_text()) if r["table"] == "V-takeover"]
    rows = {(f"simpo-{y}", per_seed) for y in ("argmax", "recorded") for per_seed in (True, False)}
    assert {(r["row"], "seed" in r) for r in records} == rows


def test_simpo_arms_screen_on_val_choose_there_and_pair_on_test_and_ext(experiment, tmp_path):
    from takead.app.definitions import ROUND_SIMPO_ROW
    from takead.app.simpo_arms import SPLITS, settings

    # as above: say the rule-trigger run chose round 1 (a smoke run may choose round 0)
    work = tmp_path / "work"
    shutil.copytree(experiment, work, ignore=shutil.ignore_patterns("videos", "t5-*", "simpo-*", "arms-*"))
    for run in ("takead-rules-s0", f"{ROUND_SIMPO_ROW}-s0"):  # (arm (d) pairs only a round that learned)
        (work / run / "chosen.json").write_text(json.dumps({"round": 1, "chosen_by": "test", "checkpoint": "round-01"}))
    assert main(["experiment", "simpo-arms", "--work", str(work), *ARGS]) == 0  # one seed: the screen only
    doc = json.loads((work / "simpo-arms.json").read_text())
    names = [s.name for s in settings()]
    assert sorted(r["setting"] for r in doc["screen"]) == sorted(names) and "choice" not in doc
    assert not list(work.glob("arms-s0/*/eval.json"))
    assert main(["experiment", "simpo-arms", "--work", str(work), "--screen-seeds", "1", *ARGS]) == 0
    doc = json.loads((work / "simpo-arms.json").read_text())
    assert sorted(doc["choice"]) == ["anchor", "both-argmax", "both-recorded", "simpo-argmax", "simpo-recorded"]
    start = work / "takead-rules-s0" / "round-01"
    for s in settings():
        d = work / "arms-s0" / s.name
        meta = json.loads((d / "config.json").read_text())["meta"]
        learner = meta["learner"]
        assert meta["offline"]["init"].endswith("takead-rules-s0/round-01") and not learner["dagger"]
        assert learner["simpo_lr"] == s.lr and learner["simpo_data"] == "takeover"
        assert (learner["simpo_preference"], learner["simpo_anchor"]) == {"anchor": (0.0, 1.0), "simpo": (1.0, 0.0),
                                                                          "both": (1.0, 1.0)}[s.arm]
        assert s.rejected is None or learner["simpo_rejected"] == s.rejected
        assert json.loads((d / "eval-val.json").read_text())["split"] == "val"
        tested = doc["choice"][s.key] == s.lr  # only the LR chosen on val is evaluated on test and ext
        for split, file in SPLITS.items():
            assert (d / file).is_file() == tested, (s.name, file)
            if tested:
                ev, base = (json.loads((p / file).read_text()) for p in (d, start))
                assert ev["split"] == base["split"] == split
                assert [r["seed"] for r in ev["routes"]] == [r["seed"] for r in base["routes"]]
    every_round = chosen_checkpoint(work / f"{ROUND_SIMPO_ROW}-s0")  # arm (d): its run's chosen round, both splits
    assert all(json.loads((every_round / file).read_text())["split"] == split for split, file in SPLITS.items())
    assert {(p["setting"], p["split"]) for p in doc["paired"]} == {
        (s.name, split) for s in settings() if doc["choice"][s.key] == s.lr for split in SPLITS} | {
        (ROUND_SIMPO_ROW, split) for split in SPLITS}
    d = [p for p in doc["paired"] if p["setting"] == ROUND_SIMPO_ROW]
    assert all(p["rounds"] == {"0": 1} and (p["rejected"], p["lr"]) == ("argmax", 1e-5) for p in d)  # from its run
    out = tmp_path / "results"
    out.mkdir()
    shutil.copy(ROOT / "results" / "README.md", out / "README.md")
    assert main(["report", "--work", str(work), "--out", str(out), "--seeds", "0"]) == 0
    body = re.search(r"<!-- BEGIN simpo-arms -->\n(.*?)<!-- END simpo-arms -->", (out / "README.md").read_text(),
                     re.S).group(1)
    assert body.count("**chosen** |") == 5 and "| ext |" in body and "| test |" in body  # one LR per arm and y_l
    records = [r for r in json.loads((out / "results.json").read_text()) if r["table"] == "simpo-arms"]
    assert len(records) == len(names) + 6 * len(SPLITS)


def test_a_rerun_redoes_nothing(experiment, capsys):
    stamp = {p: p.stat().st_mtime_ns for p in experiment.rglob("*") if p.suffix in (".safetensors", ".json", ".gif")}
    assert main(["experiment", "all", "--work", str(experiment), *ARGS]) == 0
    after = {p: p.stat().st_mtime_ns for p in stamp}
    changed = [str(p.relative_to(experiment)) for p in stamp if after[p] != stamp[p]]
    # takead run --auto-resume rewrites summary.json/rounds.png from the same records; nothing is retrained
    assert all(c.endswith("summary.json") for c in changed), changed


def test_unknown_experiment_and_bad_seeds_are_refused(capsys):
    assert main(["experiment", "table-9"]) == 2
    assert "unknown experiment 'table-9'" in capsys.readouterr().err
    assert main(["experiment", "il", "--seeds", "0,x"]) == 2
    assert main(["experiment", "il", "--seeds", "0,0"]) == 2


def test_render_takeovers_needs_a_checkpoint_on_a_route(capsys, tmp_path):
    assert main(["render", "--policy", "idm", "--takeovers", "--out", str(tmp_path / "x.gif")]) == 2
    assert "--takeovers needs a checkpoint" in capsys.readouterr().err


def test_videos_mark_the_steps_where_the_expert_would_take_over(experiment):
    import imageio.v2 as imageio
    import numpy as np

    marked = 0
    for gif in (experiment / "videos").glob("*.gif"):
        frames = imageio.mimread(gif)
        red = [f[2, f.shape[1] // 2, :3] for f in frames]
        marked += sum(int(p[0]) > 180 and int(p[1]) < 80 for p in red)
        assert not np.array_equal(frames[0], frames[-1])
    assert marked > 0, "an untrained smoke policy disagrees with the expert somewhere"
