"""The privileged expert in shadow mode, with the takeover monitor beside it.

Every step the expert acts on the true state (keeping its own plan and state whoever drives) and
the monitor decides from the policy's decision and the expert's whether the expert takes over.
Rollout workers drive with it; ``render --takeovers`` replays a policy with it to mark where the
expert would have taken over.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from takead.actors.expert import PLAN_DT, Expert
from takead.actors.expert_output import ExpertOutput
from takead.actors.rules import RuleCheck
from takead.actors.takeover import TRIGGERS, TakeoverMonitor, firing
from takead.config import ExpertConfig, TakeoverConfig, from_dict
from takead.control import ACC_RANGE, STEER_RANGE
from takead.policy import load_learned
from takead.policy.agent import PolicyOutput


@dataclass(frozen=True)
class ShadowStep:
    driver: str  # "policy" | "expert"
    trigger: str | None
    started: bool  # a takeover starts this step
    expert: ExpertOutput


class ShadowExpert:
    """The expert and the takeover monitor of one episode."""

    def __init__(self, env, tracker, takeover: TakeoverConfig, expert: ExpertConfig | None = None):
        self.expert = Expert(expert)
        self.expert.reset(env, tracker)
        self.monitor = TakeoverMonitor(takeover, 1.0 / env.config["policy_frequency"])
        self.rules = RuleCheck(env, tracker, takeover.rule_horizon, takeover.route_margin)
        self._inputs: dict = {}

    def step(self, env, mine: PolicyOutput) -> ShadowStep:
        """The expert acts; the monitor compares it with the policy's output ``mine``."""
        e = self.expert.act(env)
        self.rules.update()
        intents = ((mine.plan, (float(mine.action[0]) * ACC_RANGE, float(mine.action[1]) * STEER_RANGE)),
                   (e.plan, (e.acceleration, e.angle)))
        # the costly inputs are computed when first asked, once a step (the monitor, then a coverage run)
        risk = cache(lambda: self.expert.collision_risk(("trajectory", mine.plan, PLAN_DT)))
        self._inputs = dict(
            policy_steer=mine.control.steer, expert=e.control, risk=risk, plans=(mine.plan, e.plan),
            rules=cache(lambda i: self.rules.broken(*intents[i])), branches=(mine.control_branch, mine.trajectory_control),
            entropy=mine.entropy)
        driver, trigger, started = self.monitor.decide(speed=float(env.vehicle.speed), **self._inputs)
        return ShadowStep(driver, trigger, started, e)

    def firing(self, triggers: tuple[str, ...] = TRIGGERS) -> tuple[str, ...]:
        """Every trigger of ``triggers`` that fires on the last :meth:`step`, each evaluated on its
        own whether or not the expert drives (what ``takead triggers`` measures)."""
        m = self.monitor
        return tuple(firing(m.cfg, triggers, stalled=m.still >= m.stall_steps, **self._inputs))


class ShadowedPolicy:
    """A learned policy that keeps driving while a :class:`ShadowExpert` runs beside it; records, per
    step, whether the expert would be driving and the trigger of each takeover start (what
    collection would have recorded) — also into the route's log (``takeover_events``). With
    ``coverage``, every trigger of :data:`~takead.actors.takeover.TRIGGERS` is also evaluated on its own at
    every step and the steps it fires on go to the log (``trigger_steps``), with the trajectory
    scores' entropy per step (``entropy``): what ``takead triggers`` reports."""

    def __init__(self, policy, takeover: TakeoverConfig | None = None, expert: ExpertConfig | None = None,
                 coverage: bool = False):
        self.policy, self.takeover, self.expert = policy, takeover or TakeoverConfig(), expert
        self.coverage = coverage
        self.name = getattr(policy, "name", "policy")
        self.observation = getattr(policy, "observation", None)  # what the wrapped policy sees
        self.active: list[bool] = []
        self.triggers: list[str | None] = []

    def reset(self, env, tracker=None) -> None:
        self.policy.reset(env, tracker)
        self.shadow = ShadowExpert(env, tracker, self.takeover, self.expert)
        self.step = 0

    def act(self, env, obs) -> np.ndarray:
        action = self.policy.act(env, obs)
        s = self.shadow.step(env, self.policy.last)
        self.active.append(s.driver == "expert")
        self.triggers.append(s.trigger if s.started else None)
        log = getattr(env, "route_log", None)
        if self.coverage and log is not None:
            for t in self.shadow.firing():
                log.trigger_steps.setdefault(t, []).append(self.step)
            log.entropy.append(round(float(self.policy.last.entropy), 3))
        if s.started and log is not None:
            ego = env.vehicle
            _, lateral = ego.lane.local_coordinates(ego.position) if ego.lane is not None else (0.0, 0.0)
            log.takeovers += 1
            log.takeover_events.append({"trigger": s.trigger, "step": self.step, "lateral": round(float(lateral), 3),
                                        "speed": round(float(ego.speed), 3)})
        self.step += 1
        return action

    def explain(self) -> dict | None:
        explain = getattr(self.policy, "explain", None)
        return explain() if explain is not None else None


def shadowed_checkpoint(spec: str, takeover: dict, expert: dict | None = None, coverage: bool = False) -> ShadowedPolicy:
    """The factory of a shadowed checkpoint policy (module level: Ray workers build it by name)."""
    return ShadowedPolicy(load_learned(spec), from_dict(TakeoverConfig, takeover, "takeover"),
                          from_dict(ExpertConfig, expert, "expert") if expert is not None else None, coverage)
