"""Why routes fail: a per-scenario-type breakdown of an evaluation (``takead breakdown EVAL.json``).

For every type: routes, success rate, mean score, how the failed routes ended, the infractions,
and — for a learned policy, whose evaluation records its decisions (:meth:`LearnedPolicy.explain`)
— what the two branches did when each failed route ended or first went wrong: whether they
disagreed then (steer apart by ``STEER_APART`` or more, or one braking and the other not) or on
``DISAGREE_STEPS`` or more of the 10 steps before, whether the executed control braked, and
whether safety creeping was on. With a second evaluation of the same
routes, the paired per-type change.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from takead.control import Control
from takead.policy.follower import branches_disagree

STEER_APART = 0.2  # steer units (1 = 8 m/s² lateral) between the branches that count as disagreeing
DISAGREE_STEPS = 3  # of the recorded window before an infraction (takead.evaluate.RECENT_STEPS)


@dataclass
class TypeBreakdown:
    """One scenario type's failures."""

    scenario: str
    routes: int = 0
    successes: int = 0
    score_sum: float = 0.0
    ended: Counter = field(default_factory=Counter)
    """How the failed routes ended."""
    infractions: Counter = field(default_factory=Counter)
    explained: int = 0
    """Failed routes with a recorded decision."""
    disagree: int = 0
    """... whose branches disagreed at the first infraction (or the end) ..."""
    disagree_before: int = 0
    """... or on at least ``DISAGREE_STEPS`` of the steps just before it."""
    braking: int = 0
    creeping: int = 0

    @property
    def sr(self) -> float:
        return 100.0 * self.successes / self.routes if self.routes else 0.0

    @property
    def ds(self) -> float:
        return self.score_sum / self.routes if self.routes else 0.0  # route scores are 0–100


def disagree(decision: dict) -> bool:
    """The two branches asked for different manoeuvres (:func:`takead.policy.follower.branches_disagree`)."""
    return branches_disagree(Control(*decision["control_branch"]), Control(*decision["trajectory_branch"]), STEER_APART)


def _failure_decision(route: dict) -> dict | None:
    """The decision at the first infraction, else at the end."""
    ds = route.get("decisions") or []
    return next((d for d in ds if not d["at"].startswith("end:")), ds[-1] if ds else None)


def breakdown(doc: dict) -> list[TypeBreakdown]:
    """Per-type breakdown of a ``takead eval`` JSON document, in the document's type order."""
    rows: dict[str, TypeBreakdown] = {}
    for r in doc["routes"]:
        b = rows.setdefault(r["scenario"], TypeBreakdown(r["scenario"]))
        b.routes += 1
        b.score_sum += r["score"]
        if r["success"]:
            b.successes += 1
            continue
        off_road = r["ended"] == "completed" and not r["infractions"] and r.get("off_road_pct", 0) > 0
        b.ended["completed off-road" if off_road else r["ended"]] += 1  # no infraction: the off-road share cost it
        b.infractions.update(i["kind"] for i in r["infractions"])
        d = _failure_decision(r)
        if d is not None:
            b.explained += 1
            b.disagree += disagree(d)
            b.disagree_before += d.get("recent_disagree", 0) >= DISAGREE_STEPS
            b.braking += d["executed"][1] > 0.5
            b.creeping += bool(d["creeping"])
    return list(rows.values())


def _paired(base: dict, new: dict) -> list[tuple[str, float, float]]:
    """(type, Δscore, Δsuccess) for every route (scenario, seed) both evaluations ran."""
    return [(scenario, ds, sr) for scenario, _, ds, sr in _paired_routes(base, new)]


def _paired_routes(base: dict, new: dict) -> list[tuple[str, int, float, float]]:
    """(type, route seed, Δscore, Δsuccess) for every route both evaluations ran."""
    before = {(r["scenario"], r["seed"]): r for r in base["routes"]}
    out = [(r["scenario"], r["seed"], r["score"] - before[k]["score"], float(r["success"]) - float(before[k]["success"]))
           for r in new["routes"] if (k := (r["scenario"], r["seed"])) in before]
    if not out:
        raise ValueError("the two evaluations share no route (scenario, seed)")
    return out


def paired_delta(base: dict, new: dict) -> dict[str, tuple[float, float, int]]:
    """Per type (and ``all``): (ΔDS, ΔSR, routes) of ``new`` − ``base`` over the routes both ran."""
    acc: dict[str, list] = {}
    for scenario, ds, sr in _paired(base, new):
        for key in (scenario, "all"):
            a = acc.setdefault(key, [0.0, 0.0, 0])
            a[0], a[1], a[2] = a[0] + ds, a[1] + sr, a[2] + 1
    return {k: (d / n, 100.0 * s / n, n) for k, (d, s, n) in acc.items()}  # scores 0–100, success 0/1


def paired_interval(base: dict, new: dict, resamples: int = 2000, seed: int = 0) -> tuple[float, float]:
    """95 % interval of ΔDS over the shared routes: a bootstrap over routes (paired, fixed seed)."""
    return pooled_interval([(base, new)], resamples, seed)[1:]


def pooled_interval(pairs: list[tuple[dict, dict]], resamples: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Mean ΔDS and its 95 % bootstrap interval over the shared routes of every ``(base, new)`` pair of
    evaluations (e.g. one pair per seed), the routes resampled as clusters: a route drawn brings the
    Δ of every pair that ran it (its three seeds together), since the seeds' Δ on one route are not
    independent samples of the benchmark."""

    clusters: dict[tuple, list[float]] = {}
    for base, new in pairs:
        for scenario, route, ds, _ in _paired_routes(base, new):
            clusters.setdefault((scenario, route), []).append(ds)
    sums = np.array([sum(v) for v in clusters.values()])
    sizes = np.array([len(v) for v in clusters.values()])
    draw = np.random.default_rng(seed).integers(0, len(sums), (resamples, len(sums)))
    means = sums[draw].sum(axis=1) / sizes[draw].sum(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(sums.sum() / sizes.sum()), float(lo), float(hi)  # scores 0–100


def markdown(rows: list[TypeBreakdown], delta: dict | None = None, top: int = 3,
             interval: tuple[float, float] | None = None) -> str:
    """The breakdown as a Markdown table."""
    head = ["type", "routes", "SR %", "DS", "failed routes ended", "infractions",
            "branches disagreed at / before the failure, braking, creeping (of failed, explained)"]
    if delta is not None:
        head += ["ΔDS", "ΔSR"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def common(c: Counter) -> str:
        return ", ".join(f"{k} {v}" for k, v in c.most_common(top)) or "—"

    for b in rows:
        cells = [b.scenario, str(b.routes), f"{b.sr:.0f}", f"{b.ds:.1f}", common(b.ended), common(b.infractions),
                 f"{b.disagree} / {b.disagree_before}, {b.braking}, {b.creeping} of {b.explained}" if b.explained else "—"]
        if delta is not None:
            d = delta.get(b.scenario)
            cells += [f"{d[0]:+.1f}", f"{d[1]:+.0f}"] if d else ["—", "—"]
        lines.append("| " + " | ".join(cells) + " |")
    if delta is not None and "all" in delta:
        d = delta["all"]
        ci = f" (95 % route bootstrap [{interval[0]:+.2f}, {interval[1]:+.2f}])" if interval else ""
        lines.append(f"\nPaired over {d[2]} routes: ΔDS {d[0]:+.2f}{ci}, ΔSR {d[1]:+.1f}.")
    return "\n".join(lines) + "\n"
