"""`takead-rules` (takeover segments only, the rule triggers on) against `takead` (the same data tier
and learner, the collision and stall triggers only) and `dagger-all` (every state labelled), per seed
that all three ran: val DS/SR per round, the expert labels up to the chosen round, and the test
breakdown paired by route (`takead breakdown`'s table and route-bootstrap interval).

    python results/analysis/rules_vs.py [--runs results/runs] [--seeds 0] [--out results/analysis/rules_vs.md]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from takead.app.report import cumulative_labels
from takead.breakdown import breakdown, markdown, paired_delta, paired_interval, pooled_interval

ROWS = ("takead-rules", "takead", "dagger-all")


def _run(runs: Path, row: str, seed: int) -> tuple[list[dict], dict, dict]:
    d = runs / f"{row}-s{seed}"
    rounds = json.loads((d / "progress.json").read_text())["rounds"]
    chosen = json.loads((d / "chosen.json").read_text())
    test = json.loads((d / chosen["checkpoint"] / "eval.json").read_text())
    return rounds, chosen, test


def page(runs: Path, seeds: list[int]) -> str:
    out = ["# `takead-rules` against `takead` and `dagger-all`", "",
           "Made by `python results/analysis/rules_vs.py` from the committed runs (`results/runs`).", ""]
    for seed in seeds:
        runs_ = {row: _run(runs, row, seed) for row in ROWS}
        n = max(len(r[0]) for r in runs_.values())
        out += [f"## Seed {seed}", "", "Val DS / SR (%) per round (the chosen round in bold):", "",
                "| round | " + " | ".join(f"`{r}`" for r in ROWS) + " |", "|---|" + "---|" * len(ROWS)]
        for k in range(n):
            cells = []
            for row in ROWS:
                rounds, chosen = runs_[row][0], runs_[row][1]
                if k < len(rounds):
                    cell = f"{rounds[k]['ds']:.2f} / {rounds[k]['sr']:.1f}"
                    cells.append(f"**{cell}**" if k == chosen["round"] else cell)
                else:
                    cells.append("—")
            out.append(f"| {k} | " + " | ".join(cells) + " |")
        out += ["", "| row | chosen round | expert labels to it (by kind) | test DS | test SR (%) |",
                "|---|---|---|---|---|"]
        for row in ROWS:
            rounds, chosen, test = runs_[row]
            labels = cumulative_labels(runs / f"{row}-s{seed}", chosen["round"])
            kinds = ", ".join(f"{k} {v}" for k, v in labels["labels"].items() if v)
            out.append(f"| `{row}` | {chosen['round']} | {labels['expert_labels']} ({kinds}) | {test['ds']:.2f} | "
                       f"{test['sr']:.1f} |")
        probes = [json.loads(f.read_text()) for k in range(n)
                  if (f := runs / f"takead-rules-s{seed}" / f"round-{k:02d}" / "probe.json").is_file()]
        if probes:
            out += ["", f"`takead-rules`' takeovers per km on the same {probes[0]['probe_routes']} probe routes each round "
                    "(train split, the policy driving, the expert in shadow; `takead experiment probe`), beside "
                    "the collection's own rate (new routes each round):", "",
                    "| round | probe takeovers / km | probe DS | collection takeovers / km |", "|---|---|---|---|"]
            rounds = runs_["takead-rules"][0]
            for k, pr in enumerate(probes):
                col = rounds[k + 1].get("collection_takeovers_per_km") if k + 1 < len(rounds) else None
                out.append(f"| {k} | {pr['takeovers_per_km']:.2f} | {pr['ds']:.1f} | "
                           f"{'—' if col is None else f'{col:.2f} (round {k + 1})'} |")
        new = runs_["takead-rules"][2]
        mine = cumulative_labels(runs / f"takead-rules-s{seed}", runs_["takead-rules"][1]["round"])["expert_labels"]
        oracle = cumulative_labels(runs / f"dagger-all-s{seed}", runs_["dagger-all"][1]["round"])["expert_labels"]
        lines = [f"Seed {seed}: `takead-rules` reaches {new['ds']:.2f} DS and {new['sr']:.1f} % SR on test from {mine} "
                 f"expert labels, all takeover segments ({100 * mine / oracle:.1f} % of `dagger-all`'s {oracle})."]
        for base in ("takead", "dagger-all"):
            old = runs_[base][2]
            d, ci = paired_delta(old, new)["all"], paired_interval(old, new)
            lines.append(f"Against `{base}`: ΔDS {d[0]:+.2f} [95 % {ci[0]:+.2f}, {ci[1]:+.2f}], ΔSR {d[1]:+.1f}.")
        out += ["", " ".join(lines)]
        for base in ("takead", "dagger-all"):
            old = runs_[base][2]
            d, ci = paired_delta(old, new)["all"], paired_interval(old, new)
            out += ["", f"### Test, `takead-rules` − `{base}` (seed {seed}, paired by route)", "",
                    f"ΔDS {d[0]:+.2f} (95 % route bootstrap [{ci[0]:+.2f}, {ci[1]:+.2f}]), ΔSR {d[1]:+.1f}.", "",
                    markdown(breakdown(new), paired_delta(old, new), interval=ci)]
    if len(seeds) > 1:
        out += ["", f"## Seeds {', '.join(map(str, seeds))} pooled", "",
                "Test, paired by route with the seeds pooled (95 % interval resampling routes, each with all its seeds):", "",
                "| `takead-rules` − | ΔDS [95 %] | ΔSR (points) |", "|---|---|---|"]
        tests = {row: [_run(runs, row, seed)[2] for seed in seeds] for row in ROWS}
        for base in ("takead", "dagger-all"):
            mean, lo, hi = pooled_interval(list(zip(tests[base], tests["takead-rules"])))
            dsr = sum(n["sr"] - o["sr"] for o, n in zip(tests[base], tests["takead-rules"])) / len(seeds)
            out.append(f"| `{base}` | {mean:+.2f} [{lo:+.2f}, {hi:+.2f}] | {dsr:+.1f} |")
    return "\n".join(out) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", default="results/runs")
    p.add_argument("--seeds", default="0")
    p.add_argument("--out", default="results/analysis/rules_vs.md")
    a = p.parse_args()
    text = page(Path(a.runs), [int(s) for s in a.seeds.split(",")])
    Path(a.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
