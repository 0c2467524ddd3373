"""The privileged expert in shadow mode, with the takeover monitor beside it.

Every step the expert acts on the true state (keeping its own plan and state whoever drives) and
the monitor decides from the policy's decision and the expert's whether the expert takes over.
Rollout workers drive with it; ``render --takeovers`` replays a policy with it to mark where the
expert would have taken over.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from actors.expert import PLAN_DT, Expert, ExpertOutput
from actors.takeover import TakeoverMonitor
from takead.config import ExpertConfig, TakeoverConfig, from_dict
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

    def step(self, env, mine: PolicyOutput) -> ShadowStep:
        """The expert acts; the monitor compares it with the policy's output ``mine``."""
        e = self.expert.act(env)
        driver, trigger, started = self.monitor.decide(
            mine.control.steer, e.control, lambda: self.expert.collision_risk(("trajectory", mine.plan, PLAN_DT)),
            float(env.vehicle.speed), (mine.plan, e.plan))
        return ShadowStep(driver, trigger, started, e)


class ShadowedPolicy:
    """A learned policy that keeps driving while a :class:`ShadowExpert` runs beside it; records, per
    step, whether the expert would be driving and the trigger of each takeover start (what
    collection would have recorded) — also into the route's log (``takeover_events``), which is how
    ``takead triggers`` reports what each trigger catches."""

    def __init__(self, policy, takeover: TakeoverConfig | None = None, expert: ExpertConfig | None = None):
        self.policy, self.takeover, self.expert = policy, takeover or TakeoverConfig(), expert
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


def shadowed_checkpoint(spec: str, takeover: dict, expert: dict | None = None) -> ShadowedPolicy:
    """The factory of a shadowed checkpoint policy (module level: Ray workers build it by name)."""
    return ShadowedPolicy(load_learned(spec), from_dict(TakeoverConfig, takeover, "takeover"),
                          from_dict(ExpertConfig, expert, "expert") if expert is not None else None)
