"""The takeover monitor: when the shadow expert takes the wheel, and for how long (paper §III-B).

Every step the policy drives, the monitor compares it with the expert running in shadow mode.
The paper's triggers: the expert forecasts that the policy's plan collides (``collision_risk``),
or the policy's steer differs from the expert's by more than ``steer_threshold`` (both in the
normalised steer unit of :mod:`takead.control`). Optional, not in the paper: the policy's chosen
plan leaves the expert's plan sideways by more than ``plan_threshold`` m within ``plan_horizon`` s
(``plan``: a missed overtake, a turn run wide); the two plans ask for speeds more than
``speed_threshold`` m/s apart over their first second (``speed``: going where the expert stops,
or standing where it drives on); the ego has stood still for ``stall_after`` s while the expert
would drive off (``stall``). Once triggered
the expert drives for a fixed ``duration``; those steps form one segment; then the policy drives
again. A segment is kept only if the expert itself did not collide, leave the road or get stuck
during it (the paper's manual inspection, automated from the infraction log).
"""

from __future__ import annotations

import math

import numpy as np

from takead.config import TakeoverConfig
from takead.control import PLAN_DT, Control

TRIGGERS = ("collision_risk", "steer", "plan", "speed", "stall")  # checked in this order
__all__ = ["TakeoverConfig", "TakeoverMonitor", "discard_reason", "plan_lateral_gap", "plan_speed", "TRIGGERS"]
DISCARD_KINDS = frozenset({"collision_vehicle", "collision_static", "off_road", "blocked", "route_deviation"})


def plan_lateral_gap(policy_plan: np.ndarray, expert_plan: np.ndarray, horizon: float) -> float:
    """The largest sideways distance [m] between two ego-frame plans' waypoints of the same time,
    up to ``horizon`` seconds."""
    k = max(1, int(round(horizon / PLAN_DT)))
    return float(np.max(np.abs(np.asarray(policy_plan)[:k, 1] - np.asarray(expert_plan)[:k, 1])))


def plan_speed(plan: np.ndarray) -> float:
    """The speed [m/s] an ego-frame plan asks for over its first second (what the follower tracks)."""
    return float(np.linalg.norm(np.asarray(plan)[1]) / (2 * PLAN_DT))


class TakeoverMonitor:
    """Per-env state machine: ``decide`` once per policy step says who drives this step."""

    def __init__(self, cfg: TakeoverConfig, dt: float):
        self.cfg = cfg
        self.steps = max(1, int(round(cfg.duration / dt)))
        self.stall_steps = max(1, int(round(cfg.stall_after / dt)))
        self.reset()

    def reset(self) -> None:
        self.left = 0
        self.trigger: str | None = None
        self.segment = -1  # index of the current/last segment in this episode
        self.counts = {t: 0 for t in TRIGGERS}
        self.still = 0  # consecutive steps the ego has stood still

    @property
    def active(self) -> bool:
        return self.left > 0

    def decide(self, policy_steer: float, expert: Control, risk, speed: float = math.inf,
               plans: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[str, str | None, bool]:
        """``(driver, trigger, started)`` for this step, given the shadow expert's ``Control``.
        ``risk`` is a zero-argument callable, asked only when the policy drives and the risk trigger
        is on (it costs a forecast query); ``speed`` (the ego's true speed) feeds the stall trigger;
        ``plans`` (the policy's chosen plan, the expert's plan; ego frame) feed the plan and speed
        triggers, which stay silent without them."""
        self.still = self.still + 1 if speed < self.cfg.stall_speed else 0
        if self.left > 0:
            self.left -= 1
            return "expert", self.trigger, False
        trigger = self._trigger(policy_steer, expert, risk, plans)
        if trigger is None:
            return "policy", None, False
        self.trigger, self.left = trigger, self.steps - 1
        self.segment += 1
        self.counts[trigger] += 1
        return "expert", trigger, True

    def _trigger(self, policy_steer: float, expert: Control, risk, plans) -> str | None:
        cfg = self.cfg
        if cfg.risk_trigger and risk():
            return "collision_risk"
        if cfg.steer_trigger and abs(policy_steer - expert.steer) > cfg.steer_threshold:
            return "steer"
        if plans is not None:
            mine, theirs = plans
            if cfg.plan_trigger and plan_lateral_gap(mine, theirs, cfg.plan_horizon) > cfg.plan_threshold:
                return "plan"
            if cfg.speed_trigger and abs(plan_speed(mine) - plan_speed(theirs)) > cfg.speed_threshold:
                return "speed"
        if cfg.stall_trigger and self.still >= self.stall_steps and expert.throttle > 0 and expert.brake <= 0:
            return "stall"
        return None


def discard_reason(infractions, start_time: float, end_time: float, speeds: list[float], cfg: TakeoverConfig) -> str:
    """Why a segment of the expert driving from ``start_time`` to ``end_time`` must be discarded
    ('' to keep it): an infraction of :data:`DISCARD_KINDS` inside it, or (optionally) stuck."""
    for inf in infractions:
        if inf.kind in DISCARD_KINDS and start_time - 1e-6 <= inf.time <= end_time + 1e-6:
            return inf.kind
    if not cfg.stuck_allowed and speeds and max(speeds) < cfg.stuck_speed:
        return "stuck"
    return ""
