"""Where each row gains and where it does not: test DS and SR per scenario type, each row's round chosen
on val, pooled over its seeds (every route of every seed), beside the IL of the same seeds; plus, per
type, the routes completed with off-road driving and those ended with an ``emergency_blocked``
infraction (the two ways takeover-only post-optimisation is bounded: no trigger fires there).

    python results/analysis/by_type.py RUNS_DIR --rows takead dagger-all --seeds 0,1,2 \
        [--out results/analysis/by_type.json]

RUNS_DIR holds ``il-s{S}/eval.json`` and each row's ``{row}-s{S}/chosen.json`` with the chosen
round's ``eval.json`` (what ``takead experiment`` leaves, and ``results/runs``).
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path


def chosen_eval(runs: Path, row: str, seed: int) -> dict:
    """The test evaluation of ``{row}-s{seed}``'s round chosen on val (the IL's own for ``il``)."""
    if row == "il":
        return json.loads((runs / f"il-s{seed}" / "eval.json").read_text())
    run = runs / f"{row}-s{seed}"
    ckpt = json.loads((run / "chosen.json").read_text())["checkpoint"]
    path = Path(ckpt) if Path(ckpt).is_absolute() else run / ckpt
    return json.loads((path / "eval.json").read_text())


def by_type(runs: Path, rows: list[str], seeds: list[int]) -> dict:
    """``{type: {row: {ds, sr, routes, off_road, emergency_blocked}}}`` (DS, SR in %, pooled over seeds)."""
    out: dict[str, dict] = defaultdict(dict)
    for row in ["il", *rows]:
        routes = defaultdict(list)
        for s in seeds:
            for r in chosen_eval(runs, row, s)["routes"]:
                routes[r["scenario"]].append(r)
        for scenario, rs in routes.items():
            out[scenario][row] = {
                "ds": sum(r["score"] for r in rs) / len(rs),
                "sr": 100.0 * sum(r["success"] for r in rs) / len(rs),
                "routes": len(rs),
                "off_road": sum(r["ended"] == "completed" and r["off_road_pct"] > 0 for r in rs),
                "emergency_blocked": sum(any(i["kind"] == "emergency_blocked" for i in r["infractions"]) for r in rs)}
    return dict(out)


def markdown(table: dict, rows: list[str]) -> str:
    cols = ["il", *rows]
    lines = ["| type | " + " | ".join(f"{c} DS" for c in cols) + " | " + " | ".join(f"{c} SR %" for c in cols)
             + " | completed off-road (" + " / ".join(cols) + ") |",
             "|---|" + "---|" * (2 * len(cols) + 1)]
    for scenario, v in table.items():
        lines.append(f"| {scenario} | " + " | ".join(f"{v[c]['ds']:.1f}" for c in cols) + " | "
                     + " | ".join(f"{v[c]['sr']:.0f}" for c in cols) + " | "
                     + " / ".join(str(v[c]["off_road"]) for c in cols) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path)
    ap.add_argument("--rows", nargs="+", default=["takead", "dagger-all"])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    table = by_type(a.runs, a.rows, seeds)
    md = markdown(table, a.rows)
    print(md)
    if a.out:
        a.out.write_text(json.dumps({"seeds": seeds, "rows": a.rows, "by_type": table}, indent=1) + "\n")
        a.out.with_suffix(".md").write_text(md + "\n")


if __name__ == "__main__":
    main()
