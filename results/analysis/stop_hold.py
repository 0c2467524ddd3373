"""The stop-sign hypothesis (issue 49): does a stop-sign takeover that lasts until the expert has
stopped and moved off (`takeover.stop_hold`) teach the policy to stop? One round from `il-s0` with the
`takead-rules` triggers, in one process each (`--local`: the same collection order), the two arms
differing only in `takeover.stop_hold`; val, paired by route.

    bash results/analysis/stop_hold.sh        # the two runs (into results/work; their JSON kept in results/runs)
    python results/analysis/stop_hold.py [--work results/runs] [--out results/analysis/stop_hold.md]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from takead.breakdown import pooled_interval

ARMS = {"off": "screen-stop-hold-off-s0", "on": "screen-stop-hold-on-s0"}


def _arm(work: Path, name: str) -> tuple[dict, dict, dict]:
    d = work / name
    ev = json.loads((d / "round-01" / "eval-val.json").read_text())
    store = json.loads((d / "round-01" / "config.json").read_text())["meta"]["store"]["1"]
    record = next(r for r in json.loads((d / "progress.json").read_text())["rounds"] if r["round"] == 1)
    return ev, store, record


def _type_sr(ev: dict, scenario: str) -> tuple[int, int]:
    routes = [r for r in ev["routes"] if r["scenario"] == scenario]
    return sum(r["success"] for r in routes), len(routes)


def _stop_infractions(ev: dict) -> int:
    return sum(1 for r in ev["routes"] for i in r["infractions"] if i["kind"] == "stop_sign")


def page(work: Path) -> str:
    arms = {k: _arm(work, v) for k, v in ARMS.items()}
    off, on = arms["off"][0], arms["on"][0]
    mean, lo, hi = pooled_interval([(off, on)])
    stop_routes = {k: [r for r in a[0]["routes"] if r["scenario"] == "stop_sign"] for k, a in arms.items()}
    s_mean, s_lo, s_hi = pooled_interval([({"routes": stop_routes["off"]}, {"routes": stop_routes["on"]})])
    rows = []
    for k, (ev, store, record) in arms.items():
        ok, n = _type_sr(ev, "stop_sign")
        rows.append(f"| `stop_hold={'true' if k == 'on' else 'false'}` | {ev['ds']:.2f} | {ev['sr']:.1f} | "
                    f"{ok}/{n} | {_stop_infractions(ev)} | {store['by_trigger'].get('stop_sign', 0)} | "
                    f"{store['samples']} | {record.get('takeovers', {}).get('stop_sign', 0)} |")
    return "\n".join([
        "# Stop-sign takeovers held until the stop is complete (`takeover.stop_hold`)", "",
        "Made by `python results/analysis/stop_hold.py` from `results/runs/screen-stop-hold-{off,on}-s0` "
        "(`results/analysis/stop_hold.sh`): one round from `il-s0` with the `takead-rules` triggers, "
        "`learner.seed=0`, each arm in one process (`takead run --local`), val.", "",
        "| arm | val DS | val SR (%) | stop-sign routes passed | stop-sign infractions | stop-sign takeover samples | "
        "takeover samples | stop-sign takeovers |",
        "|---|---|---|---|---|---|---|---|", *rows, "",
        f"On − off, paired by route (95 % route-resampled interval): **{mean:+.2f} [{lo:+.2f}, {hi:+.2f}] DS** "
        f"over all {len(on['routes'])} val routes; {s_mean:+.2f} [{s_lo:+.2f}, {s_hi:+.2f}] DS over the "
        f"{len(stop_routes['on'])} stop-sign routes. The evaluation's noise floor on val is 0.88 DS "
        "(`noise-floor/`).", ""])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--work", default="results/runs")
    p.add_argument("--out", default=str(Path(__file__).with_suffix(".md")))
    args = p.parse_args()
    text = page(Path(args.work))
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
