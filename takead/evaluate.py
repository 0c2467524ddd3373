"""Closed-loop evaluation: run a policy on routes and score them.

``run_route`` is a plain function: one route, one process. ``evaluate`` runs many through a
worker pool (:mod:`takead.workers`: this process, or Ray actors from ``learner.roles.pools``) and
returns the same results in the same order either way: every route is seeded by its own spec.
"""

from __future__ import annotations

import json
import traceback
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import load_env_creator
from highway_env.vehicle.behavior import IDMVehicle

from takead.config import ConfigError, ObservationConfig
from takead.errors import InputError
from takead.io import write_json
from takead.metrics import RouteLog, route_record, summarize
from takead.perception import SceneObservation, SceneObserver
from takead.policy import Policy, PolicySpec, checkpoint_policy, is_checkpoint
from takead.scenarios import RouteSpec, check_scenario, make_env
from takead.scenarios.base import ACTION_CONFIG
from takead.scenarios.monitor import InfractionMonitor
from takead.workers import PoolFactory, local_pool, run_all

# highway-env's intersection env changes IDM class constants for the whole process: snapshot
# them at import and restore before every route, so that results do not depend on what ran before.
_IDM_CONSTANTS = {k: getattr(IDMVehicle, k) for k in ("DISTANCE_WANTED", "COMFORT_ACC_MAX", "COMFORT_ACC_MIN",
                                                      "TIME_WANTED", "DELTA", "POLITENESS")}


def _restore_idm_constants() -> None:
    for k, v in _IDM_CONSTANTS.items():
        setattr(IDMVehicle, k, v)


@dataclass(frozen=True)
class ExternalSpec:
    """An episode of any registered highway-env env, for zero-shot (out-of-suite) evaluation."""

    env_id: str
    seed: int
    config: str = "{}"  # JSON, kept as text so that the spec stays hashable

    @property
    def scenario(self) -> str:
        return self.env_id


# -- external highway-env envs ------------------------------------------------------------------
def _env_class(env_id: str):
    if env_id not in gym.registry:
        known = sorted(k for k in gym.registry if "-v" in k and ("highway" in str(gym.registry[k].entry_point)))
        raise InputError(f"unknown env id {env_id!r}; highway-env ids: {', '.join(known)}")
    entry = gym.registry[env_id].entry_point
    cls = load_env_creator(entry) if isinstance(entry, str) else entry
    if not (isinstance(cls, type) and hasattr(cls, "default_config")):
        raise InputError(f"{env_id!r} is not a highway-env environment")
    return cls, dict(gym.registry[env_id].kwargs or {})


def external_config(env_id: str, config: dict) -> dict:
    """The config of ``env_id`` for continuous control at 5 Hz, with ``config`` on top (validated)."""
    cls, spec_kwargs = _env_class(env_id)
    defaults = cls.default_config()
    defaults.update(spec_kwargs.get("config", {}))
    unknown = sorted(set(config) - set(defaults))
    if unknown:
        raise ConfigError(f"--config: {env_id} has no key(s) {unknown}; its keys: {sorted(defaults)}")
    out = {"action": dict(ACTION_CONFIG), "policy_frequency": 5}
    sim = defaults.get("simulation_frequency", 15)
    out["simulation_frequency"] = sim if sim % 5 == 0 else 15
    out.update(config)
    pf, sf = out["policy_frequency"], out["simulation_frequency"]
    if not (isinstance(pf, (int, float)) and isinstance(sf, (int, float)) and 0 < pf <= sf and sf % pf == 0):
        raise ConfigError(f"--config: simulation_frequency ({sf}) must be a multiple of policy_frequency ({pf})")
    if out["action"].get("type") != "ContinuousAction":
        raise ConfigError("--config: action.type must be ContinuousAction (the policies drive with continuous control)")
    return out


def make_external_env(spec: ExternalSpec, perception: ObservationConfig, render_mode: str | None = None):
    """Any highway-env env under continuous control, observed with the scene observation.

    A subclass drops the env's own reward (merge and roundabout compute it from a discrete
    action) and its observation, which the scene observer replaces.
    """
    cls, _ = _env_class(spec.env_id)
    observer = SceneObserver(perception, np.random.default_rng(spec.seed))

    def define_spaces(self):
        from highway_env.envs.common.action import action_factory

        self.action_type = action_factory(self, self.config["action"])
        self.action_space = self.action_type.space()
        self.observation_type = SceneObservation(self, observer)
        self.observation_space = self.observation_type.space()

    sub = type(f"ZeroShot{cls.__name__}", (cls,), {
        "define_spaces": define_spaces,
        "_reward": lambda self, action: 0.0,
        "_rewards": lambda self, action: {},
        "_info": lambda self, obs, action=None: {"speed": self.vehicle.speed, "crashed": self.vehicle.crashed},
    })
    config = external_config(spec.env_id, json.loads(spec.config))
    return sub(config=config, render_mode=render_mode)


# -- one route ----------------------------------------------------------------------------------
RECENT_STEPS = 10  # the window of decisions summarised at an infraction (2 s at 5 Hz)


def _run(env, policy: Policy, monitor: InfractionMonitor, obs, external: bool, on_step=None,
         max_steps: int = 10_000) -> RouteLog:
    """The closed loop. Scenario envs update their own monitor in ``step``; external ones don't."""
    policy.reset(env, monitor.tracker)
    explain = getattr(policy, "explain", None)  # a policy that says what its last step decided
    log, seen, decision = monitor.log, 0, None
    recent: deque[bool] = deque(maxlen=RECENT_STEPS)  # did the branches disagree, in the last steps
    for _ in range(max_steps):
        obs, _, terminated, truncated, _ = env.step(policy.act(env, obs))
        decision = explain() if explain is not None else None
        if external:
            monitor.update()
        if on_step is not None:
            on_step(env)
        if decision is not None:
            recent.append(bool(decision.get("disagree")))
            for inf in log.infractions[seen:]:
                log.decisions.append({"at": inf.kind, "step": inf.step, **decision, "recent_disagree": sum(recent),
                                      "recent_steps": len(recent)})
        seen = len(log.infractions)
        if monitor.done:
            break
        if terminated or truncated:  # an external env ended the episode on its own terms
            crashed = env.vehicle.crashed
            log.ended = "collision" if crashed else "completed"
            if not crashed:
                log.completion = 100.0
            break
    if decision is not None:
        log.decisions.append({"at": f"end:{log.ended}", "step": max(len(log.ego_speed) - 1, 0), **decision,
                              "recent_disagree": sum(recent), "recent_steps": len(recent)})
    return log


def run_route(policy: Policy, spec: RouteSpec | ExternalSpec, perception: ObservationConfig | None = None,
              render: bool = False, frames: list | None = None) -> RouteLog:
    """Drive one route closed-loop and return its log. Errors become an ``error`` log (score 0)."""
    perception = perception or getattr(policy, "observation", None) or ObservationConfig()
    _restore_idm_constants()
    render_mode = "rgb_array" if render else None
    on_step = (lambda e: frames.append(e.render())) if frames is not None else None
    try:
        if isinstance(spec, RouteSpec):
            env = make_env(spec, render_mode=render_mode, perception=asdict(perception)).unwrapped
            obs, _ = env.reset(seed=spec.seed)
            if frames is not None:
                frames.append(env.render())
            return _run(env, policy, env.monitor, obs, external=False, on_step=on_step)
        env = make_external_env(spec, perception, render_mode)
        obs, _ = env.reset(seed=spec.seed)
        log = RouteLog(scenario=spec.env_id, seed=spec.seed, split="zero-shot", abilities=(),
                       route_length=0.0, commands=["LaneFollow"], dt=1.0 / env.config["policy_frequency"])
        duration = float(env.config.get("duration", 40))
        monitor = InfractionMonitor(env, log, None, duration)
        if frames is not None:
            frames.append(env.render())
        log = _run(env, policy, monitor, obs, external=True, on_step=on_step)
        log.route_length = log.distance
        return log
    except Exception as exc:  # a route that fails to run counts 0, and says why
        return RouteLog(scenario=spec.scenario, seed=spec.seed, split=getattr(spec, "split", "zero-shot"),
                        abilities=check_scenario(spec.scenario).abilities if isinstance(spec, RouteSpec) else (),
                        route_length=0.0, commands=[], dt=0.2, ended="error",
                        error=f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}")


# -- many routes --------------------------------------------------------------------------------
class RouteWorker:
    """Runs ``(index, route)`` items for one policy (built afresh for every route)."""

    def __init__(self, policy: PolicySpec, perception: ObservationConfig):
        self.policy, self.perception = policy, perception

    def run(self, item: tuple[int, RouteSpec | ExternalSpec]) -> tuple[int, RouteLog]:
        index, spec = item
        return index, run_route(self.policy.make(), spec, self.perception)


def evaluate(policy: PolicySpec, specs: list, workers: int = 1, pools: PoolFactory = local_pool,
             perception: ObservationConfig | None = None,
             progress: Callable[[int, int, RouteLog], None] | None = None) -> list[RouteLog]:
    """Run every spec on ``workers`` workers of ``pools``; results come back in the order of
    ``specs`` whatever the pool."""
    probe = policy.make()  # fail fast on a policy that cannot be built, before any worker starts
    # what the policy was trained to see (a checkpoint's own observation), else today's default
    perception = perception or getattr(probe, "observation", None) or ObservationConfig()
    logs: dict[int, RouteLog] = {}

    def done(result: tuple[int, RouteLog]) -> bool:
        logs[result[0]] = result[1]
        if progress:
            progress(len(logs), len(specs), result[1])
        return True

    run_all(pools(RouteWorker, [(policy, perception)] * workers), enumerate(specs), workers, done)
    return [logs[i] for i in range(len(specs))]


def report(policy: str, logs: Iterable[RouteLog], extra: dict | None = None) -> dict:
    """The JSON document of ``takead eval``."""
    logs = list(logs)
    out = {"policy": policy, **summarize(logs), "routes": [route_record(log) for log in logs]}
    out.update(extra or {})
    return out


def evaluate_to_file(policy: PolicySpec, specs: list, path, workers: int = 1, pools: PoolFactory = local_pool,
                     extra: dict | None = None) -> dict:
    """Evaluate and write the report (``takead eval``'s JSON) to ``path``, whole or not at all."""
    doc = report(policy.name, evaluate(policy, specs, workers, pools), extra)
    write_json(path, doc)
    return doc


ABLATIONS = (  # Table IV: (label, policy config overrides of a checkpoint)
    # the paper's four rows; "hybrid" is its Eq. (10): mean throttle, mean steer, max brake
    ("trajectory only", "mode=trajectory&creeping=false"),
    ("control only", "mode=control&creeping=false"),
    ("hybrid", "mode=hybrid&ensemble=mean&creeping=false"),
    ("hybrid + creeping", "mode=hybrid&ensemble=mean&creeping=true"),
    # the control-layer options measured on val (results/README.md, "Strong imitation"); the
    # defaults keep none of them but the bicycle steer
    ("hybrid + creeping, prefer-trajectory on disagreement", "mode=hybrid&ensemble=prefer-trajectory&creeping=true"),
    ("hybrid + creeping, prefer-control on disagreement", "mode=hybrid&ensemble=prefer-control&creeping=true"),
    ("hybrid + creeping, graded brake", "mode=hybrid&ensemble=mean&creeping=true&follower.brake_model=graded"),
    ("hybrid + creeping, v1 follower steer (lateral)",
     "mode=hybrid&ensemble=mean&creeping=true&follower.steer_model=lateral"),
)
PAPER_ABLATIONS = 4  # the first rows of ABLATIONS are the paper's Table IV


def ablate(checkpoint: str, specs: list, workers: int = 1, pools: PoolFactory = local_pool, split: str = "test",
           log: Callable[[str], None] = lambda s: None, paper_only: bool = False) -> list[dict]:
    """Table IV: the checkpoint with each :data:`ABLATIONS` variant of its driving config (only the
    paper's rows with ``paper_only``); one report per variant (without the per-route records)."""
    if not is_checkpoint(checkpoint):
        raise InputError(f"--policy {checkpoint!r} is not a checkpoint directory")
    rows = []
    for label, query in ABLATIONS[:PAPER_ABLATIONS] if paper_only else ABLATIONS:
        spec = checkpoint_policy(f"{checkpoint}?{query}")
        out = report(spec.name, evaluate(spec, specs, workers, pools), {"variant": label, "split": split})
        log(f"{label}: DS {out['ds']:.2f}, SR {out['sr']:.2f}")
        rows.append({k: v for k, v in out.items() if k != "routes"})
    return rows
