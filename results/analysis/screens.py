"""The learner's val screens: each arm one checkpoint learned offline (`takead learn`) from
the same start and the same stored collection, paired by route on val against the screen's reference
arm, with the sample passes each arm's learning took and the val noise floor beside them.

    bash results/work/screen-split-queries.sh; bash results/work/screen-epochs.sh   # the arms (results/work)
    python results/analysis/screens.py [--work results/runs] [--out results/analysis/screens.md]

* ``split_queries``: round 1 of `takead-rules-s0` from `il-s0`, `learner.split_queries` on (the default)
  and off — the same arithmetic up to float rounding, so any gap is the evaluation's sensitivity;
* ``dagger_epochs``: round 3 of `takead-rules-s0` from its round 2 (its learner state too), 10 epochs
  (the recipe), 5 and 3 — fewer sample passes for the same val DS?
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from takead.breakdown import pooled_interval

SCREENS = {  # screen: (reference arm, {arm: directory})
    "split_queries": ("on", {"on": "screen-split-queries-on-s0", "off": "screen-split-queries-off-s0"}),
    "dagger_epochs": ("10", {"10": "screen-epochs-10-s0", "5": "screen-epochs-5-s0", "3": "screen-epochs-3-s0"}),
}
FLOOR = "noise-floor/takead-rules-val-1e-3.json"


def _arm(d: Path) -> tuple[dict, int | None]:
    ev = json.loads((d / "eval-val.json").read_text())
    losses = json.loads((d / "config.json").read_text())["meta"].get("losses", {}) if (d / "config.json").is_file() else {}
    return ev, losses.get("dagger", {}).get("samples")


def table(work: Path, screen: str) -> str | None:
    ref, arms = SCREENS[screen]
    got = {k: _arm(work / v) for k, v in arms.items() if (work / v / "eval-val.json").is_file()}
    if ref not in got:
        return None
    base = got[ref][0]
    lines = [f"### `{screen}` (reference: {ref})", "",
             "| arm | val DS | val SR (%) | ΔDS vs reference [95 %, routes resampled] | sample passes |", "|---|---|---|---|---|"]
    for k, (ev, passes) in got.items():
        delta = "—" if k == ref else "{:+.2f} [{:+.2f}, {:+.2f}]".format(*pooled_interval([(base, ev)]))
        lines.append(f"| {k} | {ev['ds']:.2f} | {ev['sr']:.1f} | {delta} | {passes if passes is not None else '—'} |")
    return "\n".join(lines)


def page(work: Path, analysis: Path) -> str:
    floor = json.loads((analysis / FLOOR).read_text())["ds_range"] if (analysis / FLOOR).is_file() else None
    out = ["# The learner's val screens", "", "Made by `python results/analysis/screens.py` from the committed arms "
           "(`results/runs`). One seed: learning is deterministic, so a screen ranks settings; a gap smaller than "
           f"the val noise floor{f' ({floor:.2f} DS, the range of weight copies perturbed by 1e-3)' if floor else ''} "
           "decides nothing.", ""]
    for screen in SCREENS:
        out += [table(work, screen) or f"### `{screen}`\n\nNot run yet.", ""]
    return "\n".join(out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--work", default="results/runs")
    p.add_argument("--out", default="results/analysis/screens.md")
    a = p.parse_args()
    text = page(Path(a.work), Path(a.out).parent)
    Path(a.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
