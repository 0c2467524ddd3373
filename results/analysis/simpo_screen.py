"""The SimPO screen on the val split: SimPO run offline (``takead learn``) on top of one takeover-only
DAgger round, each setting from the same checkpoint and the same round's takeover samples, evaluated
on the 112 val routes. Prints (and writes) one row per setting: DS, SR, time-outs, ΔDS against the
DAgger round it started from (paired by route, 95 % bootstrap), and per head the agreement of the
argmax with the expert and the mean log π(y_w) on the round's takeover samples, before → after.

    python results/analysis/simpo_screen.py SCREEN_DIR [--out results/val/takeover/simpo-screen.json]

SCREEN_DIR holds ``base/eval-val.json`` (the DAgger round) and, per setting, ``NAME/`` (the
checkpoint, with the learner's metrics in its config's meta) with ``NAME/eval-val.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from takead.breakdown import pooled_interval

HEADS = ("traj", "throttle", "brake", "steer")


def rows(screen: Path) -> list[dict]:
    base = json.loads((screen / "base" / "eval-val.json").read_text())
    out = [{"setting": "base (DAgger round, no SimPO)", "ds": base["ds"], "sr": base["sr"], "timeouts": base["timeouts"]}]
    for d in sorted(p for p in screen.iterdir() if p.is_dir() and p.name != "base" and (p / "eval-val.json").is_file()):
        ev = json.loads((d / "eval-val.json").read_text())
        meta = json.loads((d / "config.json").read_text())["meta"]
        m, learner = meta["losses"]["simpo"], meta["learner"]
        mean, lo, hi = pooled_interval([(base, ev)])
        out.append({"setting": d.name, "simpo_lr": learner["simpo_lr"], "optimizer": learner["simpo_optimizer"],
                    "rejected": learner["simpo_rejected"], "anchor": learner["simpo_anchor"], "beta": learner["beta"],
                    "pairs": m.get("pairs", m["samples"] // learner["simpo_epochs"]),
                    "ds": ev["ds"], "sr": ev["sr"], "timeouts": ev["timeouts"],
                    "delta_ds": mean, "ci95": [lo, hi],
                    "agree": {h: [m[f"before/{h}/agree"], m[f"after/{h}/agree"]] for h in HEADS},
                    "logp_w": {h: [m[f"before/{h}/logp_w"], m[f"after/{h}/logp_w"]] for h in HEADS}})
    return out


def markdown(table: list[dict]) -> str:
    lines = ["| setting | LR | optimiser | y_l | anchor | DS | SR % | time-outs | ΔDS vs base [95 %] | "
             "agreement traj / throttle / steer, before → after | log π(y_w) traj / steer, before → after |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in table:
        if "delta_ds" not in r:
            lines.append(f"| {r['setting']} | — | — | — | — | {r['ds']:.2f} | {r['sr']:.1f} | {r['timeouts']} | — | — | — |")
            continue
        agree = " / ".join(f"{r['agree'][h][0]:.2f} → {r['agree'][h][1]:.2f}" for h in ("traj", "throttle", "steer"))
        logp = " / ".join(f"{r['logp_w'][h][0]:.2f} → {r['logp_w'][h][1]:.2f}" for h in ("traj", "steer"))
        lines.append(f"| {r['setting']} | {r['simpo_lr']:g} | {r['optimizer']} | {r['rejected']} | {r['anchor']:g} | "
                     f"{r['ds']:.2f} | {r['sr']:.1f} | {r['timeouts']} | {r['delta_ds']:+.2f} [{r['ci95'][0]:+.2f}, "
                     f"{r['ci95'][1]:+.2f}] | {agree} | {logp} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("screen", type=Path)
    ap.add_argument("--out", type=Path, help="also write the rows as JSON here (and the table beside it, .md)")
    args = ap.parse_args()
    table = rows(args.screen)
    print(markdown(table))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(table, indent=1) + "\n")
        args.out.with_suffix(".md").write_text(markdown(table) + "\n")


if __name__ == "__main__":
    main()
