"""The expert's decisions to wait or go on traffic, traced over routes: how often it decides on
traffic outside the policy's view (the bound on what imitation can learn of them).

The expert is privileged. Two of its decisions look further than the policy's view box
(``ObservationConfig``: 80 m ahead, 40 m behind, 15 m to each side): **passing** an obstacle
through the oncoming lane (``Expert._can_pass``: the oncoming lane clear for the whole pass, often
150+ m) and **giving way** at junctions (``Expert._crossing_busy``: vehicles within 70 m). Its
``trace`` hook reports each as a :class:`~takead.actors.expert_output.Decision`; :func:`trace_routes` drives the
expert over routes and collects them, :func:`summary` counts them.
"""

from __future__ import annotations

from takead.actors.expert import Expert
from takead.actors.expert_output import Decision
from takead.config import ExpertConfig, ObservationConfig
from takead.scenarios import RouteSpec, make_env


def trace_routes(specs: list[RouteSpec], view: ObservationConfig | None = None,
                 cfg: ExpertConfig | None = None) -> list[Decision]:
    """The expert drives each route; every pass / give-way decision it makes, in order."""
    out: list[Decision] = []
    for spec in specs:
        env = make_env(spec, perception={}).unwrapped
        env.reset(seed=spec.seed)
        expert = Expert(cfg, trace=out.append, view=view)
        expert.reset(env, env.tracker)
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(expert.act(env).action)
            done = terminated or truncated
    return out


def summary(decisions: list[Decision]) -> dict[str, dict[str, int]]:
    """Per kind: decisions, waits, and waits the policy's view alone would not explain."""
    out: dict[str, dict[str, int]] = {}
    for d in decisions:
        s = out.setdefault(d.kind, {"decisions": 0, "waits": 0, "waits_not_in_view": 0})
        s["decisions"] += 1
        s["waits"] += not d.go
        s["waits_not_in_view"] += not d.go and not d.in_view
    return out
