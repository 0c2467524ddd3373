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
from takead.config import ExpertConfig, TakeoverConfig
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
            float(env.vehicle.speed))
        return ShadowStep(driver, trigger, started, e)


class ShadowedPolicy:
    """A learned policy that keeps driving while a :class:`ShadowExpert` runs beside it; records, per
    step, whether the expert would be driving and the trigger of each takeover start (what
    collection would have recorded)."""

    def __init__(self, policy, takeover: TakeoverConfig | None = None):
        self.policy, self.takeover = policy, takeover or TakeoverConfig()
        self.name = getattr(policy, "name", "policy")
        self.observation = getattr(policy, "observation", None)  # what the wrapped policy sees
        self.active: list[bool] = []
        self.triggers: list[str | None] = []

    def reset(self, env, tracker=None) -> None:
        self.policy.reset(env, tracker)
        self.shadow = ShadowExpert(env, tracker, self.takeover)

    def act(self, env, obs) -> np.ndarray:
        action = self.policy.act(env, obs)
        s = self.shadow.step(env, self.policy.last)
        self.active.append(s.driver == "expert")
        self.triggers.append(s.trigger if s.started else None)
        return action
