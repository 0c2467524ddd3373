"""The takeover monitor: when the shadow expert takes the wheel, and for how long (paper §III-B).

Every step the policy drives, the monitor compares it with the expert running in shadow mode.
The paper's triggers: the expert forecasts that the policy's plan collides (``collision_risk``),
or the policy's steer differs from the expert's by more than ``steer_threshold`` (both in the
normalised steer unit of :mod:`takead.control`). Optional, not in the paper (the trigger study: results/analysis/triggers.md):

* disagreement with the expert — the policy's chosen plan leaves the expert's plan sideways by more
  than ``plan_threshold`` m within ``plan_horizon`` s (``plan``); the two plans ask for speeds more
  than ``speed_threshold`` m/s apart over their first second (``speed``);
* rules (:mod:`takead.actors.rules`) — the policy's plan breaks a rule the expert's plan keeps:
  ``red_light``, ``stop_sign``, ``speeding``, ``off_route``, ``emergency`` (not making way);
* uncertainty, the policy's own doubt (no expert needed): its two branches ask for different
  manoeuvres (``branches``), or its trajectory scores' entropy exceeds ``entropy_threshold`` nats
  (``entropy``);
* ``stall`` — the ego has stood still for ``stall_after`` s while the expert would drive off.

Once triggered the expert drives for a fixed ``duration``; those steps form one segment; then the
policy drives again. A segment is kept only if the expert itself did not collide, leave the road or
get stuck during it (the paper's manual inspection, automated from the infraction log).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np

from takead.config import TakeoverConfig
from takead.control import PLAN_DT, Control
from takead.policy.follower import branches_disagree

RULE_TRIGGERS = ("red_light", "stop_sign", "speeding", "off_route", "emergency")  # actors.rules.RULES
UNCERTAINTY_TRIGGERS = ("branches", "entropy")
TRIGGERS = ("collision_risk", "steer", "plan", "speed", *RULE_TRIGGERS, *UNCERTAINTY_TRIGGERS, "stall")
"""Every trigger, in the order the monitor checks them."""
__all__ = ["TakeoverConfig", "TakeoverMonitor", "discard_reason", "plan_lateral_gap", "plan_speed", "TRIGGERS",
           "enabled", "firing"]
DISCARD_KINDS = frozenset({"collision_vehicle", "collision_static", "off_road", "blocked", "route_deviation"})


def plan_lateral_gap(policy_plan: np.ndarray, expert_plan: np.ndarray, horizon: float) -> float:
    """The largest sideways distance [m] between two ego-frame plans' waypoints of the same time,
    up to ``horizon`` seconds."""
    k = max(1, int(round(horizon / PLAN_DT)))
    return float(np.max(np.abs(np.asarray(policy_plan)[:k, 1] - np.asarray(expert_plan)[:k, 1])))


def plan_speed(plan: np.ndarray) -> float:
    """The speed [m/s] an ego-frame plan asks for over its first second (what the follower tracks)."""
    return float(np.linalg.norm(np.asarray(plan)[1]) / (2 * PLAN_DT))


def flag(trigger: str) -> str:
    """The :class:`TakeoverConfig` field that switches ``trigger`` on."""
    return "risk_trigger" if trigger == "collision_risk" else f"{trigger}_trigger"


def enabled(cfg: TakeoverConfig) -> tuple[str, ...]:
    """The triggers ``cfg`` switches on, in the monitor's order."""
    return tuple(t for t in TRIGGERS if getattr(cfg, flag(t)))


def firing(cfg: TakeoverConfig, triggers: tuple[str, ...], policy_steer: float, expert: Control, risk: Callable[[], bool],
           stalled: bool, plans=None, rules: Callable[[int], frozenset[str]] | None = None,
           branches=None, entropy: float | None = None) -> Iterator[str]:
    """The triggers of ``triggers`` (in that order) that fire on this step, lazily: the costly ones
    (the risk forecast, the rule geometry) are computed only when reached. ``stalled``: the ego has
    stood still long enough for the stall trigger; ``plans``: (the policy's chosen plan, the
    expert's plan), ego frame; ``rules(i)``: the rules driver i breaks (0 the policy, 1 the expert:
    :meth:`takead.actors.rules.RuleCheck.broken` of its plan and executed control);
    ``branches``: (control branch, trajectory branch) controls; ``entropy``: of the trajectory scores [nats].
    A trigger whose input is missing stays silent."""
    broken: dict[int, frozenset[str]] = {}

    def breaks(i: int) -> frozenset[str]:  # the rules driver i breaks (0 policy, 1 expert), once each
        if i not in broken:
            broken[i] = rules(i)
        return broken[i]

    for t in triggers:
        if t == "collision_risk":
            hit = risk()
        elif t == "steer":
            hit = abs(policy_steer - expert.steer) > cfg.steer_threshold
        elif t == "plan":
            hit = plans is not None and plan_lateral_gap(*plans, cfg.plan_horizon) > cfg.plan_threshold
        elif t == "speed":
            hit = plans is not None and abs(plan_speed(plans[0]) - plan_speed(plans[1])) > cfg.speed_threshold
        elif t in RULE_TRIGGERS:
            hit = rules is not None and t in breaks(0) and t not in breaks(1)
        elif t == "branches":
            hit = branches is not None and branches_disagree(*branches, cfg.branches_apart)
        elif t == "entropy":
            hit = entropy is not None and entropy > cfg.entropy_threshold
        elif t == "stall":
            hit = stalled and expert.throttle > 0 and expert.brake <= 0
        else:
            raise ValueError(f"unknown trigger {t!r}; known: {', '.join(TRIGGERS)}")
        if hit:
            yield t


class TakeoverMonitor:
    """Per-env state machine: ``decide`` once per policy step says who drives this step."""

    def __init__(self, cfg: TakeoverConfig, dt: float):
        self.cfg = cfg
        self.steps = max(1, int(round(cfg.duration / dt)))
        self.hold_steps = max(self.steps, int(round(cfg.stop_hold_max / dt)))  # a held stop-sign takeover's cap
        self.stall_steps = max(1, int(round(cfg.stall_after / dt)))
        self.on = enabled(cfg)
        self.reset()

    def reset(self) -> None:
        self.left = 0
        self.trigger: str | None = None
        self.segment = -1  # index of the current/last segment in this episode
        self.counts = {t: 0 for t in TRIGGERS}
        self.still = 0  # consecutive steps the ego has stood still
        self.holding = False  # this takeover lasts until the ego has stopped and moved off (takeover.stop_hold)
        self.stopped = False  # ... and it has stopped

    @property
    def active(self) -> bool:
        return self.left > 0

    def decide(self, policy_steer: float, expert: Control, risk, speed: float = math.inf,
               plans: tuple[np.ndarray, np.ndarray] | None = None, rules=None, branches=None,
               entropy: float | None = None) -> tuple[str, str | None, bool]:
        """``(driver, trigger, started)`` for this step, given the shadow expert's ``Control``.
        ``risk`` is a zero-argument callable, asked only when the policy drives and the risk trigger
        is on (it costs a forecast query); ``speed`` (the ego's true speed) feeds the stall trigger;
        ``plans`` (the policy's chosen plan, the expert's plan; ego frame) feed the plan, speed and
        rule triggers, ``rules`` the rule triggers, ``branches`` and ``entropy`` the uncertainty
        triggers (:func:`firing`); each stays silent without its input."""
        self.still = self.still + 1 if speed < self.cfg.stall_speed else 0
        if self.left > 0:
            self.left -= 1
            if self.holding:
                if speed < self.cfg.stall_speed:
                    self.stopped = True
                elif self.stopped:  # moving off after the full stop: the segment's last step
                    self.left = 0
            return "expert", self.trigger, False
        trigger = next(firing(self.cfg, self.on, policy_steer, expert, risk, self.still >= self.stall_steps,
                              plans, rules, branches, entropy), None)
        if trigger is None:
            return "policy", None, False
        self.holding = trigger == "stop_sign" and self.cfg.stop_hold
        self.trigger, self.left, self.stopped = trigger, (self.hold_steps if self.holding else self.steps) - 1, False
        self.segment += 1
        self.counts[trigger] += 1
        return "expert", trigger, True


def discard_reason(infractions, start_time: float, end_time: float, speeds: list[float], cfg: TakeoverConfig) -> str:
    """Why a segment of the expert driving from ``start_time`` to ``end_time`` must be discarded
    ('' to keep it): an infraction of :data:`DISCARD_KINDS` inside it, or (optionally) stuck."""
    for inf in infractions:
        if inf.kind in DISCARD_KINDS and start_time - 1e-6 <= inf.time <= end_time + 1e-6:
            return inf.kind
    if not cfg.stuck_allowed and speeds and max(speeds) < cfg.stuck_speed:
        return "stuck"
    return ""
