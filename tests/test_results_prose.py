"""The numbers results/README.md's prose states outside the blocks `takead report` writes, against the
JSON they come from (results.json, the SimPO screen's JSON, the committed runs' configs): a number
edited by hand, or a result regenerated without its sentence, fails here."""

from __future__ import annotations

import importlib.util
import json
import re
import statistics
from pathlib import Path

import pytest

from takead.app.report import _ms

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"


def _prose(page: str = "README.md") -> str:
    """A results page (results/README.md unless named) without its generated blocks, one line (prose
    wraps anywhere), ASCII minus signs."""
    text = (RESULTS / page).read_text()
    text = re.sub(r"<!-- BEGIN (\S+) -->.*?<!-- END \1 -->", "", text, flags=re.S)
    return " ".join(text.replace("−", "-").split())


def _records(table: str, row: str) -> list[dict]:
    return [r for r in json.loads((RESULTS / "results.json").read_text()) if r["table"] == table and r["row"] == row]


def _interval(record: dict) -> str:
    lo, hi = record["ci95"]
    return f"{record['mean']:+.2f} [95 % {lo:+.2f}, {hi:+.2f}]"


def _analysis(name: str):
    spec = importlib.util.spec_from_file_location(name, RESULTS / "analysis" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_each_post_optimised_row_is_quoted_as_results_json_has_it():
    text = _prose()
    il = {r["seed"]: r for r in _records("I/II", "il")}
    for row in ("dagger-all", "takead", "takead+pre"):
        rows, (head,) = _records("I/II", row), _records("headline", row)
        quoted = (f"{_ms([il[r['seed']]['ds'] for r in rows])} → {_ms([r['ds'] for r in rows])} DS, "
                  f"{_interval(head['delta_ds_by_route'])}")
        assert quoted in text, (row, quoted)
    (paper,) = _records("headline", "takead-paper")
    assert f"{_interval(paper['delta_ds_by_route'])} DS on test" in text
    (idm,) = _records("I/II", "idm")
    assert f"`idm` ({idm['ds']:.2f})" in text


def test_takeads_label_share_is_the_headlines():
    (head,) = _records("headline", "takead")
    (oracle,) = _records("headline", "dagger-all")
    share = statistics.mean(head["expert_labels"]) / statistics.mean(oracle["expert_labels"]) * 100
    assert abs(share - head["expert_labels_pct_of_oracle"]) < 1e-9
    assert f"{share:.1f} % of `dagger-all`'s expert labels" in _prose()


def test_the_simpo_screen_table_is_its_json_and_the_choice_its_best_mean():
    screen = _analysis("simpo_screen")
    rows = json.loads((RESULTS / "val" / "takeover" / "simpo-screen-s0.json").read_text())
    page = "analysis/simpo-screen.md"  # the screen's own page; results/README.md links it
    assert screen.markdown(rows) in (RESULTS / page).read_text()
    ds = {r["setting"]: r["ds"] for r in rows}
    settings = {"paper": ("paper-argmax", "paper-recorded"), "own1e-5": ("own1e-5-argmax", "own1e-5-recorded"),
                "own1e-5-anchor1": ("own1e-5-argmax-anchor1", "own1e-5-recorded-anchor1")}
    both = {name: (ds[a] + ds[r]) / 2 for name, (a, r) in settings.items()}  # every setting run with both y_l
    best = max(both, key=both.get)
    assert best.endswith("anchor1")  # what takead.app.definitions.SIMPO_SETTING runs
    text = _prose(page)
    assert f"({both['own1e-5-anchor1']:.2f}), tied with the paper's 1e-6 on DAgger's AdamW ({both['paper']:.2f})" in text
    deltas = [r["delta_ds"] for r in rows if "delta_ds" in r]
    assert max(deltas) < 0 and f"**Every setting lowers val DS** ({max(deltas):.1f} to {min(deltas):.1f})" in text


def test_simpos_marginal_effect_on_test_is_results_jsons():
    text = _prose()
    for rejected in ("argmax", "recorded"):
        (pooled,) = [r for r in _records("V-takeover", f"simpo-{rejected}") if "seed" not in r]
        assert f"y_l = {rejected}: {_interval(pooled['delta_ds_by_route'])}" in text, rejected
        per_seed = [r for r in _records("V-takeover", f"simpo-{rejected}") if "seed" in r]
        signs = " / ".join(f"{r['ds'] - r['start_ds']:+.2f}" for r in sorted(per_seed, key=lambda r: r["seed"]))
        assert f"{rejected} {signs}" in text, (rejected, signs)
        assert f"± {statistics.stdev(r['ds'] - r['start_ds'] for r in per_seed):.1f}" in text


def test_the_seed_simpo_helps_is_its_runs():
    """The Discussion's seed-2 SimPO gain (y_l = argmax) and the type it sits on, from the committed runs."""
    from takead.breakdown import pooled_interval

    runs = RESULTS / "runs"
    chosen = json.loads((runs / "takead-s2" / "chosen.json").read_text())
    base = json.loads((runs / "takead-s2" / chosen["checkpoint"] / "eval.json").read_text())
    new = json.loads((runs / "simpo-argmax-s2" / "eval.json").read_text())
    m, lo, hi = pooled_interval([(base, new)])
    text = _prose()
    assert f"Seed 2's gain ({m:+.2f} [{lo:+.2f}, {hi:+.2f}] alone)" in text
    appear = [b["score"] - a["score"] for a, b in zip(base["routes"], new["routes"]) if a["scenario"] == "obstacle_appear"]
    assert f"obstacle_appear, {statistics.mean(appear):+.0f} DS per route" in text
    tested = [json.loads((runs / f"takead-s{s}" / "chosen.json").read_text())["test"]["ds"] for s in (0, 1, 2)]
    assert min(tested) == tested[2] and f"({tested[2]:.2f}, against {tested[0]:.2f} and {tested[1]:.2f})" in text


def test_the_discussions_agreement_after_dagger_is_table_vs_runs():
    """Table V's `both` runs: the argmax agreement on the round's samples when SimPO starts (after DAgger)."""
    runs = sorted((RESULTS / "runs").glob("t5-both-s*/round-01/config.json"))
    assert len(runs) == 3
    m = [json.loads(p.read_text())["meta"]["losses"]["simpo"] for p in runs]
    steer = statistics.mean(x["before/steer/agree"] for x in m) * 100
    brake = statistics.mean(x["before/brake/agree"] for x in m) * 100
    assert f"{steer:.0f} % of its steer labels and {brake:.0f} % of its brake labels" in _prose()


def test_where_takeover_data_falls_short_is_by_type_json():
    doc = json.loads((RESULTS / "analysis" / "by_type.json").read_text())
    t = doc["by_type"]
    assert doc["rows"] == ["takead", "dagger-all"]
    rows = ("il", "takead", "dagger-all")
    text = _prose()
    off = lambda sc: " / ".join(str(t[sc][r]["off_road"]) for r in rows)  # noqa: E731
    n = t["exit"]["il"]["routes"]
    assert f"exit {off('exit')} of {n} (IL / `takead` / `dagger-all`), roundabout {off('roundabout')}" in text
    blocked = " / ".join(str(t["emergency_vehicle"][r]["emergency_blocked"]) for r in rows)
    assert f"routes with an `emergency_blocked` infraction {blocked}" in text
    stop = " / ".join(f"{t['stop_sign'][r]['ds']:.1f}" for r in rows)
    assert f"stop_sign DS {stop}" in text
    assert f"--seeds {','.join(map(str, doc['seeds']))}`" in text


def test_takead_pre_against_takead_is_the_runs_paired_interval():
    """The hindsight relabels' effect: `takead+pre` − `takead`, the same ILs, routes and seeds, from
    the chosen rounds' test evaluations of the committed runs."""
    from takead.breakdown import pooled_interval
    from takead.run.directory import RunDir

    runs = RESULTS / "runs"
    pairs = [tuple(json.loads((RunDir(runs / f"{row}-s{s}").chosen_checkpoint() / "eval.json").read_text())
                   for row in ("takead", "takead+pre")) for s in (0, 1, 2)]
    mean, lo, hi = pooled_interval(pairs)
    quoted = f"{mean:+.2f} [95 % {lo:+.2f}, {hi:+.2f}] DS against `takead`"
    assert quoted in _prose(), quoted
    (head,) = _records("headline", "takead+pre")
    assert f"{head['expert_labels_pct_of_oracle']:.1f} % of `dagger-all`'s expert labels" in _prose()



def test_the_project_readme_shows_the_committed_headline_table():
    from takead.app.headline import headline_table, shown

    text = (RESULTS.parent / "README.md").read_text()
    records = json.loads((RESULTS / "results.json").read_text())
    assert shown(text) == headline_table(records)  # `takead report --readme README.md` writes it
    first = text.splitlines()[:40]
    assert sum(line.startswith("python3 -m venv") for line in first) == 2  # both commands on the first screen
    assert any("fig_labels.png" in line for line in first) and any("mermaid" in line for line in first)
    assert "takead run --preset takead" in "\n".join(first)  # the main job is the method


def test_the_results_summary_is_the_committed_json():
    from takead.app.headline import SUMMARY, SUMMARY_ROWS, headline_table, shown

    records = json.loads((RESULTS / "results.json").read_text())
    text = (RESULTS / "README.md").read_text()
    assert shown(text, SUMMARY) == headline_table(records, SUMMARY_ROWS, 2)  # `takead report` writes it
    assert text.index("<!-- BEGIN summary -->") < text.index("\n## ", text.index("## Summary") + 1)  # it opens the page


def test_the_trigger_study_is_its_coverage_run_and_its_prose_the_json():
    from takead.actors.takeover import TRIGGERS
    from takead.coverage import report

    summary = json.loads((RESULTS / "analysis" / "triggers.json").read_text())
    coverage = json.loads((RESULTS / "analysis" / "triggers" / "coverage-takead-s0-val.json").read_text())
    unions = {k: tuple(v) for k, v in summary["unions"].items()}
    text, regenerated = report([coverage], TRIGGERS, unions, summary["duration"])
    md = (RESULTS / "analysis" / "triggers.md").read_text()
    assert text in md and regenerated["rows"] == summary["rows"]  # the tables are what the run gives
    rows = {r["name"]: r for r in summary["rows"]}
    prose = " ".join(md.split("112 routes, ")[0].split())
    preset, rules, off = rows["preset"], rows["rules"], rows["off_route"]
    assert f"{preset['recall_pct']:.0f} % of the failed routes ({preset['recalled']}/{preset['failed_routes']})" in prose
    assert f"{rules['recall_pct']:.0f} % ({rules['recalled']}/{rules['failed_routes']})" in prose
    assert f"{rules['false_alarms_per_km']:.2f} false alarms per km" in prose
    assert f"(the preset: {preset['false_alarms_per_km']:.2f})" in prose
    assert f"{rules['samples_per_km']:.0f} expert samples per km (the preset: {preset['samples_per_km']:.0f})" in prose
    assert f"`off_route` alone catches {off['recalled']} failures at {off['false_alarms_per_km']:.2f}" in prose
    assert f"({coverage['ds']:.2f} DS" in prose or f"{coverage['ds']:.2f} DS" in prose
    from collections import Counter

    from takead.coverage import first_failure

    first = Counter(e[1] for r in coverage["routes"] if (e := first_failure(r)))
    assert (f"{first['off_road']} of the {sum(first.values())} failures start by leaving the road" in prose
            and f"{first['collision_vehicle']} with a collision, {first['emergency_blocked']} by holding up an "
                f"emergency vehicle, {first['timeout']} with a time-out" in prose)
    for name in ("steer", "plan", "entropy", "branches"):
        assert f"`{name}` {'fires ' if name == 'steer' else ''}on {rows[name]['good_step_pct']:.0f} %" in prose, name
    e = summary["entropy"]
    assert f"median {e['failed']['q50']:.2f} vs {e['good']['q50']:.2f}" in prose
    wide = rows["rules+branches"]
    assert (f"`rules+branches` ({wide['recall_pct']:.0f} % recall, but {wide['false_alarms_per_km']:.1f} false alarms "
            f"per km and {wide['samples_per_km']:.0f} samples per km)" in prose)


def test_user_documentation_cites_no_issue_numbers():
    for doc in (ROOT / "README.md", ROOT / "ARCHITECTURE.md"):
        hits = re.findall(r"[Ii]ssue \d+", doc.read_text())
        assert not hits, (doc.name, hits)  # a reader cannot see the tracker


def test_readme_quotes_the_trigger_study_as_its_json():
    rows = {r["name"]: r for r in json.loads((RESULTS / "analysis" / "triggers.json").read_text())["rows"]}
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert (f"the rule triggers raise recall from {rows['preset']['recall_pct']:.0f} % to "
            f"{rows['rules']['recall_pct']:.0f} %") in readme


def _rules_seeds() -> list[int]:
    """The seeds the committed rule-trigger page shows (its ``## Seed N`` sections)."""
    return [int(s) for s in re.findall(r"^## Seed (\d+)$", (RESULTS / "analysis" / "rules_vs.md").read_text(), re.M)]


def test_the_rule_trigger_comparison_page_is_what_the_committed_runs_give():
    seeds = _rules_seeds()
    assert len(seeds) >= 2 and all((RESULTS / "runs" / f"takead-rules-s{s}" / "chosen.json").is_file() for s in seeds)
    page = _analysis("rules_vs").page(RESULTS / "runs", seeds)
    assert (RESULTS / "analysis" / "rules_vs.md").read_text() == page


def test_readme_quotes_the_rule_trigger_runs_as_their_page():
    import re

    page = (RESULTS / "analysis" / "rules_vs.md").read_text()
    readme = " ".join((ROOT / "README.md").read_text().split())
    results = " ".join((RESULTS / "README.md").read_text().split())
    for seed in _rules_seeds():
        sentence = " ".join(re.search(rf"Seed {seed}: `takead-rules` reaches .*?\)\.", page, re.S).group(0).split())
        assert sentence in readme and sentence in results
    pooled = re.search(r"\| `dagger-all` \| ([+-][\d.]+) \[([+-][\d.]+), ([+-][\d.]+)\] \| ([+-][\d.]+) \|", page).groups()
    gap = f"`takead-rules` − `dagger-all` is {pooled[0]} [{pooled[1]}, {pooled[2]}] DS (SR {pooled[3]} points)"
    assert gap.replace("-", "−") in readme.replace("-", "−") and gap.replace("-", "−") in results.replace("-", "−")


def test_table_iii_for_every_row_is_its_json(tmp_path):
    from takead.app.report import Report
    from takead.app.workdir import ExperimentConfig

    body = Report(ExperimentConfig(work=str(RESULTS / "analysis"), seeds=(0,)), tmp_path).table3().body
    assert body in (RESULTS / "analysis" / "zeroshot.md").read_text() and "TakeAD, rule triggers too" in body


def test_the_simpo_arms_prose_is_the_screens_json():
    doc = json.loads((RESULTS / "runs" / "simpo-arms.json").read_text())
    rows = {(r["setting"], r["seed"]): r for r in doc["screen"]}
    text = _prose().replace("−", "-")
    assert doc["seeds"] == [0, 1] and len(rows) == 20
    assert all(r["delta_ds"] < 0 for r in rows.values()) and "no setting raises val DS (all 20 settings" in text
    assert set(doc["choice"].values()) == {1e-5} and "the smaller LR, 1e-5, has the better mean and is chosen" in text
    sa = [rows["simpo-argmax-lr0.0001", s] for s in (0, 1)]
    traj = [r["learner"]["traj"] for r in sa]
    assert (f"trajectory margin from {traj[0]['margin'][0]:.3f} / {traj[1]['margin'][0]:.3f} to "
            f"{traj[0]['margin'][1]:.3f} / {traj[1]['margin'][1]:.3f}") in text
    assert (f"agreement with the expert from {traj[0]['agree'][0]:.3f} / {traj[1]['agree'][0]:.3f} to "
            f"{traj[0]['agree'][1]:.3f} / {traj[1]['agree'][1]:.3f}") in text
    assert all(t["margin"][1] > t["margin"][0] and t["agree"][1] > t["agree"][0] for t in traj)  # it moves
    def gap(r):
        return f"{r['delta_ds']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:+.2f}]"

    assert all(r["delta_ds"] < 0 for r in sa) and f"Its val DS changes by {gap(sa[0])} and {gap(sa[1])}" in text
    bad = [rows["simpo-recorded-lr0.0001", s] for s in (0, 1)]
    assert f"collapses on both seeds ({gap(bad[0])} and {gap(bad[1])} DS)" in text
    mean = {}
    for r in doc["screen"]:
        mean.setdefault((r["arm"], r["rejected"], r["lr"]), []).append(r["ds"] / 2)
    lead = [sum(mean[a, y, 1e-5]) - sum(mean[a, y, 1e-4]) for a, y, lr in mean if lr == 1e-5]
    floor = json.loads((RESULTS / "analysis" / "noise-floor" / "takead-rules-val-1e-3.json").read_text())["ds_range"]
    assert min(lead) > floor  # the choice is larger than the evaluation's noise
    assert f"is chosen, by {min(lead):.2f} to {max(lead):.2f} DS, above the noise floor on val ({floor:.2f})" in text
    # the chosen settings with their starts, on test and ext
    paired = {(p["setting"], p["split"]): p for p in doc["paired"]}
    assert len(paired) == 10 and all(p["seeds"] == [0, 1] and p["delta_ds"] < 0 for p in paired.values())
    assert "no chosen setting raises DS" in text
    ext = [p for p in paired.values() if p["split"] == "ext"]
    assert all(p["routes"] == 448 for p in ext)
    lo, hi = min(p["delta_ds"] for p in ext), max(p["delta_ds"] for p in ext)
    tops = [p["ci95"][1] for p in ext]
    assert f"the effects run from {lo:.2f} to {hi:.2f} DS" in text and max(tops) < 2.0
    assert f"every interval's upper end ({min(tops):+.2f} to {max(tops):+.2f}) lies below the paper's +2 DS" in text
    best = max(ext, key=lambda p: p["delta_ds"])
    cell = f"{best['delta_ds']:.2f} [{best['ci95'][0]:.2f}, {best['ci95'][1]:+.2f}]"
    assert best["setting"] == "simpo-argmax-lr1e-05" and f"y_l = argmax: {cell} on `ext`" in text
    readme = " ".join((ROOT / "README.md").read_text().split()).replace("−", "-")
    assert f"the best, SimPO alone with y_l = argmax, is {cell} DS on `ext`" in readme
    half = sorted((p["ci95"][1] - p["ci95"][0]) / 2 for p in ext)
    assert f"The half-widths on `ext` are {half[0]:.2f} to {half[-1]:.2f} DS, short of the 1.5" in text and half[0] > 1.5
    third = [h * (2 / 3) ** 0.5 for h in (half[0], half[-1])]
    assert f"about {third[0]:.2f} to {third[1]:.2f} (× √(2/3))" in text


@pytest.mark.parametrize("seed", [1, 2])
def test_a_retrained_il_page_is_its_evaluations(seed):
    new, old = (json.loads((RESULTS / "runs" / f"il-s{seed}" / p / "eval.json").read_text()) for p in ("retrained", "."))
    text = (RESULTS / "runs" / f"il-s{seed}" / "retrained" / "README.md").read_text()
    differ = sum(a["score"] != b["score"] for a, b in zip(new["routes"], old["routes"]))
    assert f"test DS {new['ds']:.2f} and SR {new['sr']:.2f}, against the original's {old['ds']:.2f} and {old['sr']:.2f}" \
        f" ({differ} of {len(new['routes'])} routes score differently)" in text


def test_the_stop_sign_bound_is_its_coverage_run_and_collection():
    cov = json.loads((RESULTS / "analysis" / "triggers" / "coverage-takead-rules-s0-val-stop_sign.json").read_text())
    failed = sum(not r["success"] for r in cov["routes"])
    page = (RESULTS / "analysis" / "triggers" / "coverage-takead-rules-s0-val-stop_sign.md").read_text()
    caught = re.search(r"\| rules \| \d+ % \((\d+)/(\d+)\)", page)
    collect = RESULTS / "runs" / "takead-rules-s0" / "round-05" / "collect.json"
    takeovers = json.loads(collect.read_text())["totals"]["takeovers"]
    text = _prose()
    assert {r["scenario"] for r in cov["routes"]} == {"stop_sign"} and int(caught.group(2)) == failed
    assert f"fails {failed} of the {len(cov['routes'])} stop-sign val routes" in text
    assert f"catch {caught.group(1)} of those {failed} in time" in text
    assert f"took over {takeovers['stop_sign']} times on `stop_sign` out of {sum(takeovers.values())} takeovers" in text


def test_the_table_iii_prose_is_its_json():
    """The sentence above Table III: every gap it names, against the IL, from ``runs/zeroshot.json``."""
    z = json.loads((RESULTS / "runs" / "zeroshot.json").read_text())
    envs = ("highway-fast-v0", "merge-v0", "roundabout-v0", "intersection-v0")
    gap = {(row, e): z[f"{e}/{row}"]["ds"] - z[f"{e}/il"]["ds"] for row in ("dagger-all", "takead", "takead-rules")
           for e in envs}
    oracle = [gap["dagger-all", e] for e in envs]
    gains = [gap[r, e] for r in ("takead", "takead-rules") for e in ("merge-v0", "roundabout-v0")]
    page = " ".join((RESULTS / "README.md").read_text().split()).replace("−", "-")
    sr = {(r, e): z[f"{e}/{r}"]["sr"] for r in ("il", "dagger-all") for e in envs}
    assert (f"on all four environments ({min(oracle):+.2f} to {max(oracle):+.2f} DS; SR {sr['il', envs[0]]:.0f} → "
            f"{sr['dagger-all', envs[0]]:.0f} on highway-fast, {sr['il', envs[3]]:.0f} → {sr['dagger-all', envs[3]]:.0f} "
            "on intersection)") in page and min(oracle) > 0
    assert f"on merge-v0 and roundabout-v0 ({min(gains):+.2f} to {max(gains):+.2f} DS)" in page
    assert (f"lose to the IL on highway-fast-v0 ({gap['takead-rules', envs[0]]:+.2f} and {gap['takead', envs[0]]:+.2f}) "
            f"and intersection-v0 ({gap['takead-rules', envs[3]]:+.2f} and {gap['takead', envs[3]]:+.2f})") in page
    assert all("routes" not in d for d in z.values()) and "These gaps have no interval" in page  # said, as it is


def test_the_noise_floor_on_each_split_is_printed_from_its_json():
    page = (RESULTS / "README.md").read_text()
    for split in ("val", "ext"):
        floor = json.loads((RESULTS / "analysis" / "noise-floor" / f"takead-rules-{split}-1e-3.json").read_text())
        assert floor["split"] == split and floor["scale"] == 1e-3
        assert f"noise floor on {split} (DS range of 1e-3 weight copies): {floor['ds_range']:.2f}" in page
        md = (RESULTS / "analysis" / "noise-floor" / f"takead-rules-{split}-1e-3.md").read_text()
        assert f"range {floor['ds_range']:.2f}" in md


def test_the_rule_trigger_rows_per_type_and_label_sentences_are_their_json():
    """results/README.md's per-type bound (the largest SR gaps to `dagger-all`, pooled over the seeds) is
    by_type_rules.json's, and the label share over the seeds is results.json's."""
    text = " ".join((RESULTS / "README.md").read_text().split())
    by_type = json.loads((RESULTS / "analysis" / "by_type_rules.json").read_text())["by_type"]
    gaps = sorted((v["takead-rules"]["sr"] - v["dagger-all"]["sr"], k, v) for k, v in by_type.items())
    (g0, t0, v0), (_, t1, v1) = gaps[0], gaps[1]
    assert (f"its SR is at most {-g0:.1f} points below `dagger-all`'s: {t0} {v0['takead-rules']['sr']:.1f} against "
            f"{v0['dagger-all']['sr']:.1f}, the largest gap, then {t1} {v1['takead-rules']['sr']:.1f} against "
            f"{v1['dagger-all']['sr']:.1f}") in text
    records = json.loads((RESULTS / "results.json").read_text())
    labels = {row: [r["expert_labels"] for r in records if r["table"] == "I/II" and r.get("row") == row and "seed" in r]
              for row in ("takead-rules", "dagger-all")}
    mine, oracle = (statistics.mean(labels[r]) for r in ("takead-rules", "dagger-all"))
    assert len(labels["takead-rules"]) == 3 and \
        f"over the three seeds, {mine:.0f} against {oracle:.0f} on average ({100 * mine / oracle:.1f} %)" in text
    s2 = json.loads((RESULTS / "runs" / "takead-rules-s2" / "progress.json").read_text())["rounds"]
    chosen = json.loads((RESULTS / "runs" / "takead-rules-s2" / "chosen.json").read_text())["round"]
    assert chosen == len(s2) - 1 == 8 and (f"Seed 2 chose its last round, 8 (val {s2[7]['ds']:.2f} at round 7, "
                                          f"{s2[8]['ds']:.2f} at round 8)") in text


def test_the_learner_screens_page_is_its_runs():
    page = _analysis("screens").page(RESULTS / "runs", RESULTS / "analysis")
    assert (RESULTS / "analysis" / "screens.md").read_text() == page


def test_the_split_queries_sentence_is_its_screen():
    on, off = (json.loads((RESULTS / "runs" / f"screen-split-queries-{arm}-s0" / "eval-val.json").read_text())
               for arm in ("on", "off"))
    mean, lo, hi = _analysis("screens").pooled_interval([(on, off)])
    text = " ".join((RESULTS / "README.md").read_text().split()).replace("−", "-")
    assert (f"scores {on['ds']:.2f} DS on val with it on and {off['ds']:.2f} with it off: {mean:+.2f} [{lo:+.2f}, {hi:+.2f}] DS"
            in text)
