"""``simpo-arms.json`` from the products in a work directory as they stand: the screen, the choice
and the paired effects of every pair already evaluated (the experiment writes the same document
when it ends; this one lets a page report an experiment still running, each paired row naming
the seeds it pools).

    python results/analysis/simpo_arms_snapshot.py [--work results/work] [--seeds 0,1] [--out results/runs/simpo-arms.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from takead.app import simpo_arms as arms
from takead.app.definitions import ARMS_ROW
from takead.run.directory import RunDir


def snapshot(work: Path, seeds: list[int], screen_seeds: int = 2) -> dict:
    starts = {s: Path(RunDir(work / f"{ARMS_ROW}-s{s}").chosen_checkpoint()) for s in seeds}
    rows = arms.screen_rows(work, seeds, starts)
    doc = {"row": ARMS_ROW, "seeds": seeds, "screen": rows}
    if len(seeds) >= screen_seeds:
        doc["choice"] = choice = arms.choose(rows, seeds)
        doc["paired"] = arms.paired(work, seeds, starts, choice)
    return doc


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", default="results/work")
    p.add_argument("--seeds", default="0,1")
    p.add_argument("--out", default="results/runs/simpo-arms.json")
    a = p.parse_args()
    doc = snapshot(Path(a.work), [int(s) for s in a.seeds.split(",")])
    Path(a.out).write_text(json.dumps(doc, indent=1) + "\n")
    for r in doc.get("paired", []):
        print(f"{r['setting']:24s} {r['split']:4s} seeds {r['seeds']} {r['delta_ds']:+.2f} "
              f"[{r['ci95'][0]:+.2f}, {r['ci95'][1]:+.2f}] half-width {(r['ci95'][1] - r['ci95'][0]) / 2:.2f}")


if __name__ == "__main__":
    main()
