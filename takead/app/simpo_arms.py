"""The decisive test of SimPO: arms that each add one thing to a takeover-only DAgger round.

On top of ``ARMS_ROW``'s round chosen on val (per seed), offline on that round's takeover samples
(``takead learn``), each arm of :data:`takead.app.definitions.SIMPO_ARMS` at each learning rate of
``ARMS_LRS`` and, where the arm has a y_l, both definitions of it (the current argmax; the policy's
recorded choice). Three stages, each product resumable:

1. **screen** (val): every setting, every seed → ``arms-s{S}/{setting}/`` (the checkpoint; the
   learner's margins and agreement before → after in its meta) and its ``eval-val.json``;
2. **choice**: per arm and y_l, the learning rate with the best val DS averaged over the screened
   seeds (at least ``screen_seeds`` of them) → ``simpo-arms.json``;
3. **report** (test and ``ext``): each chosen setting and its own starting checkpoint on the test
   split and the 448-route extended split, paired by route with the seeds pooled; and arm (d), the
   round ``ROUND_SIMPO_ROW``'s run (DAgger, then SimPO, in every round from the IL on) chose on val,
   against the same starting checkpoints.

This module holds what the stages compute from the products (names, the choice, the paired effects,
the table); :meth:`takead.app.experiments.Runner.simpo_arms` runs them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from takead.app.definitions import ARMS_LRS, ARMS_ROW, ROUND_SIMPO_ROW, SIMPO_ARMS, SIMPO_OFFLINE
from takead.breakdown import pooled_interval

HEADS = ("traj", "throttle", "brake", "steer")
CHOICE = "simpo-arms.json"
SPLITS = {"test": "eval.json", "ext": "eval-ext.json"}
EVERY_ROUND = "simpo in every round"  # arm (d): ROUND_SIMPO_ROW's run, not an offline setting


@dataclass(frozen=True)
class Setting:
    """One screened setting: an arm, its y_l (None: the arm has no dispreferred action) and its LR."""

    arm: str
    rejected: str | None
    lr: float

    @property
    def name(self) -> str:
        return f"{self.arm}{'-' + self.rejected if self.rejected else ''}-lr{self.lr:g}"

    @property
    def key(self) -> str:
        """The arm and y_l (what a choice of LR is made for)."""
        return f"{self.arm}{'-' + self.rejected if self.rejected else ''}"

    def overrides(self) -> list[str]:
        rejected = [f"learner.simpo_rejected={self.rejected}"] if self.rejected else []
        return [*SIMPO_OFFLINE, *SIMPO_ARMS[self.arm], *rejected, f"learner.simpo_lr={self.lr:g}"]


def settings() -> list[Setting]:
    """Every setting of the screen: the anchor arm has no y_l (its loss does not read one)."""
    out = []
    for arm, overrides in SIMPO_ARMS.items():
        rejected = (None,) if "learner.simpo_preference=0.0" in overrides else ("argmax", "recorded")
        out += [Setting(arm, r, lr) for r in rejected for lr in ARMS_LRS]
    return out


def setting_dir(work: Path, seed: int, s: Setting) -> Path:
    return work / f"arms-s{seed}" / s.name


def learner_metrics(ckpt: Path) -> dict:
    """Per head, the agreement of the argmax with the expert and the mean SimPO margin on the round's
    takeover samples, before → after (the learner's meta in the checkpoint's config)."""
    m = json.loads((ckpt / "config.json").read_text())["meta"]["losses"].get("simpo", {})
    return {h: {k: [m[f"before/{h}/{k}"], m[f"after/{h}/{k}"]] for k in ("agree", "margin")}
            for h in HEADS if f"before/{h}/agree" in m} | {"pairs": m.get("pairs", 0)}


def screen_rows(work: Path, seeds: list[int], start: dict[int, Path]) -> list[dict]:
    """One row per screened setting and seed: val DS / SR, ΔDS against its start (paired by route,
    95 % bootstrap), the learner's metrics."""
    rows = []
    for seed in seeds:
        base = json.loads((start[seed] / "eval-val.json").read_text())
        for s in settings():
            d = setting_dir(work, seed, s)
            if not (d / "eval-val.json").is_file():
                continue
            ev = json.loads((d / "eval-val.json").read_text())
            mean, lo, hi = pooled_interval([(base, ev)])
            rows.append({"setting": s.name, "arm": s.arm, "rejected": s.rejected, "lr": s.lr, "seed": seed,
                         "ds": ev["ds"], "sr": ev["sr"], "base_ds": base["ds"], "delta_ds": mean, "ci95": [lo, hi],
                         "learner": learner_metrics(d)})
    return rows


def choose(rows: list[dict], seeds: list[int]) -> dict[str, float]:
    """Per arm and y_l: the LR whose val DS, averaged over ``seeds`` (each must have screened it), is
    highest (a tie: the smaller LR)."""
    by: dict[tuple[str, float], list[float]] = {}
    for r in rows:
        if r["seed"] in seeds:
            by.setdefault((Setting(r["arm"], r["rejected"], r["lr"]).key, r["lr"]), []).append(r["ds"])
    best: dict[str, tuple[float, float]] = {}
    for (key, lr), ds in sorted(by.items(), key=lambda kv: kv[0][1]):
        if len(ds) == len(seeds):
            mean = sum(ds) / len(ds)
            if key not in best or mean > best[key][0]:
                best[key] = (mean, lr)
    return {key: lr for key, (_, lr) in best.items()}


def chosen_settings(choice: dict[str, float]) -> list[Setting]:
    return [s for s in settings() if choice.get(s.key) == s.lr]


def _pooled(meta: dict, split: str, sides: dict[int, tuple[Path, Path]]) -> dict | None:
    """``meta`` + ΔDS of each seed's (start, arm) evaluation pair on ``split`` (the seeds where both
    are evaluated), pooled (route-clustered 95 % bootstrap), with DS and SR of both sides."""
    pairs, used = [], []
    for seed, (base, arm) in sorted(sides.items()):
        if base.is_file() and arm.is_file():
            pairs.append((json.loads(base.read_text()), json.loads(arm.read_text())))
            used.append(seed)
    if not pairs:
        return None
    mean, lo, hi = pooled_interval(pairs)
    n = len(pairs)
    return {**meta, "split": split, "seeds": used, "routes": len(pairs[0][1]["routes"]),
            "base_ds": sum(b["ds"] for b, _ in pairs) / n, "ds": sum(a["ds"] for _, a in pairs) / n,
            "base_sr": sum(b["sr"] for b, _ in pairs) / n, "sr": sum(a["sr"] for _, a in pairs) / n,
            "delta_ds": mean, "ci95": [lo, hi]}


@dataclass(frozen=True)
class EveryRound:
    """Arm (d) for one seed: the round ``ROUND_SIMPO_ROW``'s run chose on val (≥ 1) and its SimPO
    setting, read from that run's own config."""

    checkpoint: Path
    round: int
    rejected: str
    lr: float


def paired(work: Path, seeds: list[int], start: dict[int, Path], choice: dict[str, float],
           every_round: dict[int, EveryRound] | None = None) -> list[dict]:
    """Per chosen setting and split: ΔDS against the starting checkpoints, pooled over the seeds whose
    pair is evaluated (route-clustered 95 % bootstrap), with DS and SR of both sides. ``every_round``:
    arm (d) per seed, SimPO inside every round from the IL on, against the same starts (each seed's
    chosen round in ``rounds``)."""
    out = []
    for s in chosen_settings(choice):
        meta = {"setting": s.name, "arm": s.arm, "rejected": s.rejected, "lr": s.lr}
        for split, file in SPLITS.items():
            row = _pooled(meta, split, {seed: (start[seed] / file, setting_dir(work, seed, s) / file) for seed in seeds})
            out += [row] if row else []
    runs = {seed: e for seed, e in (every_round or {}).items() if seed in start}
    if runs:
        settings_seen = {(e.rejected, e.lr) for e in runs.values()}
        if len(settings_seen) > 1:
            raise ValueError(f"{ROUND_SIMPO_ROW}'s runs differ in their SimPO setting (y_l, LR): {sorted(settings_seen)}")
        (rejected, lr), = settings_seen
        meta = {"setting": ROUND_SIMPO_ROW, "arm": EVERY_ROUND, "rejected": rejected, "lr": lr,
                "rounds": {str(seed): e.round for seed, e in sorted(runs.items())}}
        for split, file in SPLITS.items():
            row = _pooled(meta, split, {seed: (start[seed] / file, e.checkpoint / file) for seed, e in runs.items()})
            out += [row] if row else []
    return out


def markdown(doc: dict, floor: float | None = None, ext_floor: float | None = None) -> str:
    """The screen (val, per setting: DS per seed and mean; margins and agreement) and the paired
    effects of the chosen settings on test and ext; each evaluation's noise floor where given (the DS
    range of weight copies perturbed by 1e-3: val beside the screen, ext beside the effects)."""
    rows, choice = doc["screen"], doc.get("choice", {})
    seeds = sorted({r["seed"] for r in rows})
    floor_note = f" The evaluation's noise floor on val (DS range of 1e-3 weight copies): {floor:.2f}." if floor else ""
    lines = [f"Screen on val, from {ARMS_ROW}'s chosen round (seeds {', '.join(map(str, seeds))}); "
             f"**chosen** = the LR with the best mean val DS per arm and y_l.{floor_note}", "",
             "| arm | y_l | LR | val DS per seed | ΔDS vs start per seed [95 %] | traj agreement before → after | "
             "traj margin before → after | steer margin before → after |", "|---|---|---|---|---|---|---|---|"]
    for s in settings():
        got = [r for r in rows if r["setting"] == s.name]
        if not got:
            continue
        ds = " / ".join(f"{r['ds']:.2f}" for r in sorted(got, key=lambda r: r["seed"]))
        delta = " / ".join(f"{r['delta_ds']:+.2f} [{r['ci95'][0]:+.2f}, {r['ci95'][1]:+.2f}]"
                           for r in sorted(got, key=lambda r: r["seed"]))
        lm = [r["learner"] for r in got]

        def mean_of(head: str, key: str, k: int) -> str:
            vals = [m[head][key][k] for m in lm if head in m]
            return f"{sum(vals) / len(vals):.3f}" if vals else "—"

        mark = " **chosen**" if choice.get(s.key) == s.lr else ""
        lines.append(f"| {s.arm}{mark} | {s.rejected or '—'} | {s.lr:g} | {ds} | {delta} | "
                     f"{mean_of('traj', 'agree', 0)} → {mean_of('traj', 'agree', 1)} | "
                     f"{mean_of('traj', 'margin', 0)} → {mean_of('traj', 'margin', 1)} | "
                     f"{mean_of('steer', 'margin', 0)} → {mean_of('steer', 'margin', 1)} |")
    if doc.get("paired"):
        ext_note = f" The evaluation's noise floor on ext (DS range of 1e-3 weight copies): {ext_floor:.2f}." if ext_floor else ""
        lines += ["", f"Each chosen setting against its own starting checkpoint ({ARMS_ROW}'s chosen round), paired by "
                  f"route, seeds pooled (95 % route-resampled interval); `{EVERY_ROUND}` is {ROUND_SIMPO_ROW}'s chosen "
                  f"round against the same checkpoints.{ext_note}", "",
                  "| arm | y_l | LR | split | routes × seeds | DS start → arm | SR start → arm | ΔDS [95 %] |",
                  "|---|---|---|---|---|---|---|---|"]
        for p in doc["paired"]:
            lo, hi = p["ci95"]
            lines.append(f"| {p['arm']} | {p['rejected'] or '—'} | {p['lr']:g} | {p['split']} | "
                         f"{p['routes']} × {len(p['seeds'])} | {p['base_ds']:.2f} → {p['ds']:.2f} | "
                         f"{p['base_sr']:.1f} → {p['sr']:.1f} | {p['delta_ds']:+.2f} [{lo:+.2f}, {hi:+.2f}] |")
    return "\n".join(lines)
