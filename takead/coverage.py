"""Which takeover triggers are worth their expert labels (results/analysis/triggers.md), from a coverage run.

A coverage run (``takead triggers``) lets the policy drive every route with the expert in shadow
and records, per route, the steps each trigger fires on — every trigger evaluated on its own at
every step (``trigger_steps``). From that, per trigger (and for a union of triggers):

* **failure recall** — the share of failed routes on which it fired within ``window`` seconds
  before the route's first failure event (its first infraction, time-outs and route deviations
  included, or its first step off the road);
* **false alarms / km** — the takeovers it would start on routes that end well, per km driven there;
* **cost** — the expert-labelled samples its takeovers would collect per km (each start holds the
  wheel for ``duration`` seconds; no new start inside a takeover).

Everything here is a pure function of the evaluation JSON, so it can be tested on hand-built routes.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

WINDOW = 3.0  # [s] before the first failure event
POLICY_DT = 0.2  # the suite's policy step [s] (5 Hz)


def first_failure(route: dict) -> tuple[int, str] | None:
    """The monitor step of a failed route's first failure event and its kind (None: the route
    succeeded, or failed with no event to time, e.g. an error)."""
    if route["success"]:
        return None
    events = [(int(i["step"]), i["kind"]) for i in route["infractions"]]
    if route.get("off_road_step") is not None:
        events.append((int(route["off_road_step"]), "off_road"))
    return min(events) if events else None


def starts(steps: list[int], hold: int) -> list[int]:
    """The takeover starts of a trigger firing on ``steps``: a start holds the wheel for ``hold``
    steps, and a firing inside a takeover starts nothing."""
    out: list[int] = []
    for k in sorted(steps):
        if not out or k >= out[-1] + hold:
            out.append(k)
    return out


def union_steps(route: dict, triggers: tuple[str, ...]) -> list[int]:
    fired = route.get("trigger_steps") or {}
    return sorted({k for t in triggers for k in fired.get(t, ())})


def caught(steps: list[int], event_step: int, window_steps: int) -> bool:
    """A firing within the window before the event: the action at policy step k precedes monitor step k + 1."""
    return any(event_step - window_steps <= k + 1 <= event_step for k in steps)


@dataclass
class Coverage:
    """One trigger's (or union's) figures over a coverage run."""

    name: str
    failed: int = 0
    """Failed routes with a failure event."""
    recalled: int = 0
    """... on which it fired within the window before the first event."""
    fired_on_failed: int = 0
    """... on which it fired at all."""
    good_km: float = 0.0
    good_starts: int = 0
    """Takeover starts on routes that ended well."""
    km: float = 0.0
    starts: int = 0
    """Takeovers it would start on every route."""
    samples: int = 0
    """Expert-labelled samples those takeovers would collect."""
    good_steps: int = 0
    good_firing_steps: int = 0
    by_type: dict = field(default_factory=dict)
    """scenario type → [failed, recalled, good starts, good km]."""

    @property
    def recall(self) -> float:
        return 100.0 * self.recalled / self.failed if self.failed else float("nan")

    @property
    def false_alarms_per_km(self) -> float:
        return self.good_starts / self.good_km if self.good_km > 0 else float("nan")

    @property
    def starts_per_km(self) -> float:
        return self.starts / self.km if self.km > 0 else float("nan")

    @property
    def samples_per_km(self) -> float:
        return self.samples / self.km if self.km > 0 else float("nan")

    @property
    def good_step_share(self) -> float:
        """Share (%) of the steps of routes that ended well on which it fires."""
        return 100.0 * self.good_firing_steps / self.good_steps if self.good_steps else float("nan")

    def record(self) -> dict:
        return {"name": self.name, "failed_routes": self.failed, "recalled": self.recalled,
                "recall_pct": _round(self.recall), "fired_on_failed": self.fired_on_failed,
                "false_alarms_per_km": _round(self.false_alarms_per_km), "good_step_pct": _round(self.good_step_share),
                "starts_per_km": _round(self.starts_per_km), "samples_per_km": _round(self.samples_per_km),
                "starts": self.starts, "samples": self.samples, "km": round(self.km, 3),
                "by_type": {k: {"failed": v[0], "recalled": v[1], "false_alarms": v[2], "good_km": round(v[3], 3)}
                            for k, v in sorted(self.by_type.items())}}


def _round(x: float) -> float | None:
    return None if np.isnan(x) else round(float(x), 3)


def coverage(doc: dict, triggers: tuple[str, ...], duration: float = 2.0, window: float = WINDOW,
             dt: float = POLICY_DT, name: str | None = None) -> Coverage:
    """The figures of firing when any of ``triggers`` fires (one trigger: that trigger's own)."""
    cov = Coverage(name or "+".join(triggers))
    hold, w = max(1, int(round(duration / dt))), int(round(window / dt))
    for r in doc["routes"]:
        if "trigger_steps" not in r:
            raise ValueError(f"route {r['scenario']}/{r['seed']} has no trigger_steps: not a coverage run "
                             "(takead triggers)")
        steps = union_steps(r, triggers)
        km = r["distance"] / 1000.0
        n_starts = len(starts(steps, hold))
        cov.km += km
        cov.starts += n_starts
        cov.samples += n_starts * hold
        t = cov.by_type.setdefault(r["scenario"], [0, 0, 0, 0.0])
        if r["success"]:
            cov.good_km += km
            cov.good_starts += n_starts
            cov.good_steps += r["steps"]
            cov.good_firing_steps += len(steps)
            t[2] += n_starts
            t[3] += km
            continue
        event = first_failure(r)
        if event is None:
            continue
        cov.failed += 1
        t[0] += 1
        cov.fired_on_failed += bool(steps)
        if caught(steps, event[0], w):
            cov.recalled += 1
            t[1] += 1
    return cov


def missed(doc: dict, triggers: tuple[str, ...], window: float = WINDOW, dt: float = POLICY_DT) -> Counter:
    """The failed routes no trigger of ``triggers`` caught in time: (scenario type, first event) → count."""
    w = int(round(window / dt))
    out: Counter = Counter()
    for r in doc["routes"]:
        event = first_failure(r)
        if event is not None and not caught(union_steps(r, triggers), event[0], w):
            out[(r["scenario"], event[1])] += 1
    return out


def entropy_quantiles(doc: dict, good: bool = True, qs=(0.5, 0.9, 0.99)) -> dict[str, float]:
    """Quantiles of the per-step trajectory entropy on routes that ended well (``good``) or failed."""
    values = [e for r in doc["routes"] if r["success"] == good for e in r.get("entropy", ())]
    return {f"q{int(q * 100)}": round(float(np.quantile(values, q)), 3) for q in qs} if values else {}


def _fmt(x: float | None, digits: int = 1) -> str:
    return "—" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x:.{digits}f}"


def markdown(rows: list[Coverage], window: float = WINDOW) -> str:
    """The trigger table: one row per trigger or union."""
    head = ["trigger", f"failure recall ({window:g} s)", "fired on failed routes", "false alarms / km (routes that end well)",
            "steps firing on routes that end well", "expert samples / km"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in rows:
        lines.append("| " + " | ".join([
            c.name, f"{_fmt(c.recall, 0)} % ({c.recalled}/{c.failed})", f"{c.fired_on_failed}/{c.failed}",
            _fmt(c.false_alarms_per_km, 2), f"{_fmt(c.good_step_share, 1)} %", _fmt(c.samples_per_km, 1)]) + " |")
    return "\n".join(lines) + "\n"


def type_markdown(rows: list[Coverage]) -> str:
    """Failure recall per scenario type (caught / failed routes of that type) for each row."""
    types = sorted({t for c in rows for t in c.by_type})
    head = ["scenario type", "failed routes", *(c.name for c in rows)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for t in types:
        failed = max(c.by_type.get(t, [0])[0] for c in rows)
        cells = []
        for c in rows:
            f, rec = c.by_type.get(t, [0, 0])[:2]
            cells.append(f"{rec}/{f}" if f else "—")
        lines.append("| " + " | ".join([t, str(failed), *cells]) + " |")
    return "\n".join(lines) + "\n"


def missed_markdown(counts: Counter) -> str:
    if not counts:
        return "_Every failed route was caught._\n"
    lines = ["| scenario type | first failure event | routes |", "|---|---|---|"]
    lines += [f"| {t} | {k} | {n} |" for (t, k), n in sorted(counts.items(), key=lambda x: (-x[1], x[0]))]
    return "\n".join(lines) + "\n"


def report(docs: list[dict], triggers: tuple[str, ...], unions: dict[str, tuple[str, ...]], duration: float = 2.0,
           window: float = WINDOW) -> tuple[str, dict]:
    """The trigger study of one or more coverage runs (their routes pooled, e.g. one per seed's
    checkpoint): Markdown tables and a JSON summary — every trigger of ``triggers`` on its own,
    then each named union, recall per scenario type, and the failures the last union misses."""
    pooled = {"routes": [r for d in docs for r in d["routes"]]}
    rows = [coverage(pooled, (t,), duration, window) for t in triggers]
    rows += [coverage(pooled, ts, duration, window, name=name) for name, ts in unions.items()]
    widest = list(unions.values())[-1] if unions else triggers
    gone = missed(pooled, widest, window)
    n = len(pooled["routes"])
    failed = sum(not r["success"] for r in pooled["routes"])
    text = (f"{n} routes, {failed} failed; a takeover holds the wheel {duration:g} s.\n\n"
            f"{markdown(rows, window)}\n### Failure recall per scenario type (caught / failed routes)\n\n"
            f"{type_markdown(rows)}\n### Failed routes that `{'+'.join(widest)}` does not catch in time\n\n"
            f"{missed_markdown(gone)}")
    good_q, bad_q = entropy_quantiles(pooled, True), entropy_quantiles(pooled, False)
    if good_q:
        text += (f"\nTrajectory-score entropy per step [nats]: routes that end well {good_q}, "
                 f"failed routes {bad_q}.\n")
    summary = {"routes": n, "failed": failed, "duration": duration, "window": window,
               "rows": [c.record() for c in rows], "unions": {k: list(v) for k, v in unions.items()},
               "missed": [{"scenario": t, "event": k, "routes": m} for (t, k), m in sorted(gone.items())],
               "entropy": {"good": good_q, "failed": bad_q}}
    return text, summary
