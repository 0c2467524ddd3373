"""Bench2Drive-style closed-loop metrics, computed from per-route logs.

Everything here is a pure function of :class:`RouteLog` records, so each metric can be tested on
hand-built logs.

* route score = ``RC × P × (1 − off_road_pct/100)``, ``P`` the product of the penalties of
  :data:`PENALTIES` over the infraction events; DS = mean route score over all routes.
* success = the route was completed with no infraction at all (and no off-road driving).
* efficiency = mean over 1 s checkpoints of ``100 · ego speed / mean speed of moving traffic
  within 50 m`` (checkpoints with no such traffic are skipped).
* comfort = share (%) of 20-step windows whose smoothed kinematics stay inside nuPlan's bounds.
* abilities = success rate per ability group, and their mean.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

import numpy as np

ABILITIES = ("merging", "overtaking", "emergency_brake", "give_way", "traffic_sign")

PENALTIES = {
    "collision_vehicle": 0.60,
    "collision_static": 0.65,
    "red_light": 0.70,
    "stop_sign": 0.80,
    "speeding": 0.80,
    "emergency_blocked": 0.70,
    "timeout": 0.70,
    "blocked": 0.70,
    "route_deviation": 1.00,  # ends the route; route completion carries the cost
}
"""Penalty coefficient per infraction event (Bench2Drive's, plus speeding and blocking)."""

# nuPlan's comfort bounds
COMFORT_BOUNDS = {
    "lon_acc": (-4.05, 2.40),
    "lat_acc": (-4.89, 4.89),
    "jerk": (-8.37, 8.37),
    "lon_jerk": (-4.13, 4.13),
    "yaw_acc": (-1.93, 1.93),
    "yaw_rate": (-0.95, 0.95),
}
COMFORT_WINDOW = 20  # steps
SMOOTHING = 5  # steps of the centred moving average applied to every derived signal


@dataclass
class Infraction:
    kind: str
    step: int
    time: float
    detail: str = ""

    def __post_init__(self) -> None:
        if self.kind not in PENALTIES:
            raise ValueError(f"unknown infraction kind {self.kind!r}; known: {sorted(PENALTIES)}")


@dataclass
class RouteLog:
    """Everything one closed-loop route produced, enough to compute every metric."""

    scenario: str
    seed: int
    split: str
    abilities: tuple[str, ...]
    route_length: float  # [m]
    commands: list[str]
    dt: float  # policy step [s]
    completion: float = 0.0  # route completion RC [%]
    ended: str = "running"  # completed | collision | timeout | blocked | route_deviation | error
    infractions: list[Infraction] = field(default_factory=list)
    distance: float = 0.0  # driven [m]
    off_road_distance: float = 0.0  # driven with the ego centre on no lane [m]
    off_road_step: int | None = None  # the first step that ended with the ego centre on no lane
    ego_x: list[float] = field(default_factory=list)
    ego_y: list[float] = field(default_factory=list)
    ego_heading: list[float] = field(default_factory=list)
    ego_speed: list[float] = field(default_factory=list)
    efficiency_samples: list[float] = field(default_factory=list)
    takeovers: int = 0
    takeover_events: list[dict] = field(default_factory=list)
    """Each takeover start of a shadowed evaluation (``takead triggers``): trigger, step, the ego's
    lateral offset from its lane centre [m] and speed [m/s] then."""
    trigger_steps: dict[str, list[int]] = field(default_factory=dict)
    """A coverage run of ``takead triggers``: per trigger, the policy steps (0 = the first action)
    it fired on, each trigger evaluated on its own at every step."""
    entropy: list[float] = field(default_factory=list)
    """A coverage run: the entropy [nats] of the policy's trajectory scores at each step."""
    error: str = ""
    decisions: list[dict] = field(default_factory=list)
    """What the policy decided at each infraction and at the end (policies that explain themselves:
    the learned one's branches), for the failure breakdown."""

    @property
    def off_road_pct(self) -> float:
        return 100.0 * self.off_road_distance / self.distance if self.distance > 0 else 0.0


def penalty(log: RouteLog) -> float:
    return float(np.prod([PENALTIES[i.kind] for i in log.infractions])) if log.infractions else 1.0


def route_score(log: RouteLog) -> float:
    """``RC × P × (1 − off_road_pct/100)``; a route that failed to run scores 0."""
    if log.ended == "error":
        return 0.0
    return float(log.completion * penalty(log) * (1.0 - log.off_road_pct / 100.0))


def route_success(log: RouteLog) -> bool:
    return log.ended == "completed" and not log.infractions and log.off_road_distance == 0.0


def efficiency(log: RouteLog) -> float | None:
    return float(np.mean(log.efficiency_samples)) if log.efficiency_samples else None


def _smooth(x: np.ndarray) -> np.ndarray:
    if len(x) < SMOOTHING:
        return x
    kernel = np.ones(SMOOTHING) / SMOOTHING
    pad = SMOOTHING // 2
    return np.convolve(np.pad(x, pad, mode="edge"), kernel, mode="valid")


def kinematics(log: RouteLog) -> dict[str, np.ndarray]:
    """Smoothed ego kinematics per step (finite differences of the logged states)."""
    dt = log.dt
    speed = np.asarray(log.ego_speed, dtype=np.float64)
    heading = np.unwrap(np.asarray(log.ego_heading, dtype=np.float64))
    yaw_rate = _smooth(np.gradient(heading, dt))
    lon_acc = _smooth(np.gradient(speed, dt))
    lat_acc = speed * yaw_rate
    acc = np.hypot(lon_acc, lat_acc)
    return {
        "lon_acc": lon_acc,
        "lat_acc": lat_acc,
        "jerk": _smooth(np.gradient(acc, dt)),
        "lon_jerk": _smooth(np.gradient(lon_acc, dt)),
        "yaw_acc": _smooth(np.gradient(yaw_rate, dt)),
        "yaw_rate": yaw_rate,
    }


def comfort(log: RouteLog) -> float | None:
    """Share (%) of non-overlapping 20-step windows with every signal inside its bounds."""
    n = len(log.ego_speed)
    if n < COMFORT_WINDOW:
        return None
    sig = kinematics(log)
    ok = np.ones(n, dtype=bool)
    for name, (lo, hi) in COMFORT_BOUNDS.items():
        ok &= (sig[name] >= lo) & (sig[name] <= hi)
    windows = n // COMFORT_WINDOW
    per_window = ok[: windows * COMFORT_WINDOW].reshape(windows, COMFORT_WINDOW).all(axis=1)
    return 100.0 * float(per_window.mean())


def route_record(log: RouteLog) -> dict:
    """The per-route JSON record of ``takead eval``."""
    return {
        "scenario": log.scenario,
        "seed": log.seed,
        "split": log.split,
        "abilities": list(log.abilities),
        "score": round(route_score(log), 4),
        "completion": round(log.completion, 4),
        "success": route_success(log),
        "ended": log.ended,
        "infractions": [asdict(i) for i in log.infractions],
        "off_road_pct": round(log.off_road_pct, 4),
        "efficiency": None if efficiency(log) is None else round(efficiency(log), 4),
        "comfort": None if comfort(log) is None else round(comfort(log), 4),
        "route_length": round(log.route_length, 3),
        "distance": round(log.distance, 3),
        "commands": list(log.commands),
        "steps": max(len(log.ego_speed) - 1, 0),
        "takeovers": log.takeovers,
        "takeover_events": log.takeover_events,
        **({"trigger_steps": log.trigger_steps, "entropy": log.entropy} if log.entropy else {}),
        "off_road_step": log.off_road_step,
        "error": log.error,
        "decisions": log.decisions,
    }


def _mean(values) -> float:
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else 0.0


def summarize(logs: list[RouteLog]) -> dict:
    """Aggregate metrics over routes: the top-level keys of ``takead eval``'s JSON."""
    if not logs:
        raise ValueError("no routes to summarise")
    success = [route_success(log) for log in logs]
    abilities = {}
    for ability in ABILITIES:
        group = [s for s, log in zip(success, logs) if ability in log.abilities]
        abilities[ability] = 100.0 * float(np.mean(group)) if group else None
    present = [v for v in abilities.values() if v is not None]
    abilities["mean"] = float(np.mean(present)) if present else 0.0
    km = sum(log.distance for log in logs) / 1000.0
    counts: dict[str, int] = {}
    for log in logs:
        for inf in log.infractions:
            counts[inf.kind] = counts.get(inf.kind, 0) + 1
    return {
        "ds": _mean(route_score(log) for log in logs),
        "sr": 100.0 * float(np.mean(success)),
        "efficiency": _mean(efficiency(log) for log in logs),
        "comfort": _mean(comfort(log) for log in logs),
        "rc": _mean(log.completion for log in logs),
        "is": _mean(penalty(log) for log in logs),
        "abilities": abilities,
        "takeovers_per_km": (sum(log.takeovers for log in logs) / km) if km > 0 else 0.0,
        "infractions": dict(sorted(counts.items())),
        "timeouts": sum(log.ended == "timeout" for log in logs),
        "n_routes": len(logs),
        "km": km,
    }


@dataclass(frozen=True)
class EvaluationSummary:
    """An evaluation's aggregate over its routes: the top-level fields of ``takead eval``'s JSON
    (:func:`summarize`, the policy's name, the split), without the per-route records."""

    policy: str
    ds: float
    sr: float
    efficiency: float
    comfort: float
    rc: float
    infraction_score: float
    """The mean infraction penalty (the JSON's ``is``)."""
    abilities: dict[str, float | None]
    takeovers_per_km: float
    infractions: dict[str, int]
    timeouts: int
    n_routes: int
    km: float
    split: str | None = None

    @classmethod
    def from_report(cls, doc: dict) -> EvaluationSummary:
        """The summary of an evaluation report (``takead eval``'s JSON); a missing field is named."""
        names = {f.name: ("is" if f.name == "infraction_score" else f.name) for f in fields(cls)}
        missing = [key for name, key in names.items() if key not in doc and name != "split"]
        if missing:
            raise ValueError(f"evaluation report of {doc.get('policy', '?')}: no field(s) {missing}")
        return cls(**{name: doc.get(key) for name, key in names.items()})

    def to_json(self) -> dict:
        """The report's top-level fields, in its order (``is`` for :attr:`infraction_score`)."""
        return {("is" if k == "infraction_score" else k): v for k, v in asdict(self).items()}
