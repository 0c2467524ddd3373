"""Closed-loop evaluation: run a policy on routes and score them.

``run_route`` is a plain function: one route, one process. ``run_routes`` drives several side by
side, one step of each at a time, so that a learned policy runs one batched forward pass per step
for all of them. ``evaluate`` runs many through a worker pool (:mod:`takead.workers`: this process,
or Ray actors from ``takead.run.roles.ray_pool.pools``) and returns the same results in the same order whatever
the pool and the batch: every route is seeded by its own spec and shares no state with another.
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
from highway_env.envs.common.action import action_factory
from highway_env.vehicle.behavior import IDMVehicle

from takead.config import ConfigError, ObservationConfig
from takead.errors import InputError
from takead.io import write_json
from takead.metrics import RouteLog, route_record, summarize
from takead.perception import SceneObservation, SceneObserver
from takead.policy import Policy, PolicySpec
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


def _kind(x) -> str | None:
    """A config value's kind, as a message names it (None: any, e.g. a default of None)."""
    for types, name in ((bool, "true or false"), ((int, float), "a number"), (str, "a string"),
                        ((list, tuple), "a list"), (dict, "a mapping")):
        if isinstance(x, types):
            return name
    return None


def _json_type_error(value, default) -> str | None:
    """Why ``value`` cannot stand where the env's ``default`` is (None if it can): booleans, numbers,
    strings, lists and mappings keep their kind."""
    want = _kind(default)
    return None if want is None or _kind(value) == want else f"must be {want}"


def external_config(env_id: str, config: dict) -> dict:
    """The config of ``env_id`` for continuous control at 5 Hz, with ``config`` on top (validated)."""
    cls, spec_kwargs = _env_class(env_id)
    defaults = cls.default_config()
    defaults.update(spec_kwargs.get("config", {}))
    unknown = sorted(set(config) - set(defaults))
    if unknown:
        raise ConfigError(f"--config: {env_id} has no key(s) {unknown}; its keys: {sorted(defaults)}")
    for key, value in config.items():  # the type of the env's own default, where it has one
        if (why := _json_type_error(value, defaults[key])) is not None:
            raise ConfigError(f"--config: {env_id} {key} = {value!r}: {why} (its default: {defaults[key]!r})")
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
    action) and its observation, which the scene observer replaces. Each ``reset(seed=...)`` re-seeds
    the observer's noise from that seed: highway-env's constructor runs an unseeded reset that
    observes a random scene, which would otherwise leave the noise stream at a random point.
    """
    cls, _ = _env_class(spec.env_id)
    observer = SceneObserver(perception, np.random.default_rng(spec.seed))

    def reset(self, *, seed=None, options=None):
        if seed is not None:  # an unseeded reset continues the stream, as the env's own generator does
            observer.rng = np.random.default_rng(seed)
        return cls.reset(self, seed=seed, options=options)

    def define_spaces(self):
        self.action_type = action_factory(self, self.config["action"])
        self.action_space = self.action_type.space()
        self.observation_type = SceneObservation(self, observer)
        self.observation_space = self.observation_type.space()

    sub = type(f"ZeroShot{cls.__name__}", (cls,), {
        "reset": reset,
        "define_spaces": define_spaces,
        "_reward": lambda self, action: 0.0,
        "_rewards": lambda self, action: {},
        "_info": lambda self, obs, action=None: {"speed": self.vehicle.speed, "crashed": self.vehicle.crashed},
    })
    config = external_config(spec.env_id, json.loads(spec.config))
    return sub(config=config, render_mode=render_mode)


# -- one route ----------------------------------------------------------------------------------
RECENT_STEPS = 10  # the window of decisions summarised at an infraction (2 s at 5 Hz)
EVAL_BATCH = 8
"""Routes one evaluation worker drives side by side with a learned policy (one batched forward
per step); every route's log is the one it gets alone (``tests/test_evaluate.py``)."""


class _Loop:
    """One route in flight: the closed loop, one policy step at a time, so that several routes can
    step together. Scenario envs update their own monitor in ``step``; external ones don't."""

    def __init__(self, env, policy: Policy, monitor: InfractionMonitor, obs, external: bool, on_step=None,
                 max_steps: int = 10_000):
        policy.reset(env, monitor.tracker)
        self.env, self.policy, self.monitor, self.obs = env, policy, monitor, obs
        self.external, self.on_step, self.max_steps = external, on_step, max_steps
        self.explain = getattr(policy, "explain", None)  # a policy that says what its last step decided
        self.log, self.seen, self.decision, self.steps = monitor.log, 0, None, 0
        self.recent: deque[bool] = deque(maxlen=RECENT_STEPS)  # did the branches disagree, in the last steps
        self.done = max_steps <= 0

    def step(self, action: np.ndarray) -> bool:
        """Apply the policy's action; True once the route is over (its log is then complete)."""
        env, log = self.env, self.log
        self.obs, _, terminated, truncated, _ = env.step(action)
        self.steps += 1
        decision = self.decision = self.explain() if self.explain is not None else None
        if self.external:
            self.monitor.update()
        if self.on_step is not None:
            self.on_step(env)
        if decision is not None:
            self.recent.append(bool(decision.get("disagree")))
            for inf in log.infractions[self.seen:]:
                log.decisions.append({"at": inf.kind, "step": inf.step, **decision, "recent_disagree": sum(self.recent),
                                      "recent_steps": len(self.recent)})
        self.seen = len(log.infractions)
        if self.monitor.done:
            self.done = True
        elif terminated or truncated:  # an external env ended the episode on its own terms
            crashed = env.vehicle.crashed
            log.ended = "collision" if crashed else "completed"
            if not crashed:
                log.completion = 100.0
            self.done = True
        elif self.steps >= self.max_steps:
            self.done = True
        if self.done:
            if decision is not None:
                log.decisions.append({"at": f"end:{log.ended}", "step": max(len(log.ego_speed) - 1, 0), **decision,
                                      "recent_disagree": sum(self.recent), "recent_steps": len(self.recent)})
            if self.external:
                log.route_length = log.distance
        return self.done


def _start(policy: Policy, spec: RouteSpec | ExternalSpec, perception: ObservationConfig | None = None,
           render: bool = False, frames: list | None = None) -> _Loop:
    """Build and reset the route's env; the loop, ready for the policy's first step."""
    perception = perception or getattr(policy, "observation", None) or ObservationConfig()
    _restore_idm_constants()
    render_mode = "rgb_array" if render else None
    on_step = (lambda e: frames.append(e.render())) if frames is not None else None
    if isinstance(spec, RouteSpec):
        env = make_env(spec, render_mode=render_mode, perception=asdict(perception)).unwrapped
        obs, _ = env.reset(seed=spec.seed)
        if frames is not None:
            frames.append(env.render())
        return _Loop(env, policy, env.monitor, obs, external=False, on_step=on_step)
    env = make_external_env(spec, perception, render_mode)
    obs, _ = env.reset(seed=spec.seed)
    log = RouteLog(scenario=spec.env_id, seed=spec.seed, split="zero-shot", abilities=(),
                   route_length=0.0, commands=["LaneFollow"], dt=1.0 / env.config["policy_frequency"])
    duration = float(env.config.get("duration", 40))
    monitor = InfractionMonitor(env, log, None, duration)
    if frames is not None:
        frames.append(env.render())
    return _Loop(env, policy, monitor, obs, external=True, on_step=on_step)


def _error_log(spec: RouteSpec | ExternalSpec, exc: Exception) -> RouteLog:
    """A route that fails to run counts 0, and says why (call inside the ``except``)."""
    return RouteLog(scenario=spec.scenario, seed=spec.seed, split=getattr(spec, "split", "zero-shot"),
                    abilities=check_scenario(spec.scenario).abilities if isinstance(spec, RouteSpec) else (),
                    route_length=0.0, commands=[], dt=0.2, ended="error",
                    error=f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}")


def run_route(policy: Policy, spec: RouteSpec | ExternalSpec, perception: ObservationConfig | None = None,
              render: bool = False, frames: list | None = None) -> RouteLog:
    """Drive one route closed-loop and return its log. Errors become an ``error`` log (score 0)."""
    try:
        loop = _start(policy, spec, perception, render, frames)
        while not loop.done:
            loop.step(policy.act(loop.env, loop.obs))
        return loop.log
    except Exception as exc:
        return _error_log(spec, exc)


def run_routes(policies: list[Policy], specs: list[RouteSpec], perception: ObservationConfig | None = None,
               slots: int = EVAL_BATCH) -> list[RouteLog]:
    """Drive the routes side by side, up to ``slots`` at once (the next starts as one ends), one
    policy step of each at a time, and return their logs in order: each the one :func:`run_route`
    gives it (routes share no state). ``policies[i]`` drives ``specs[i]``; policies with an
    ``act_batch`` that share one network (:meth:`takead.policy.agent.LearnedPolicy.fork`) step all
    routes in flight with one batched forward pass."""
    if len(policies) != len(specs):
        raise ValueError(f"run_routes: {len(policies)} policies for {len(specs)} routes")
    logs: list[RouteLog | None] = [None] * len(specs)
    waiting, loops = iter(range(len(specs))), {}
    batched = getattr(type(policies[0]), "act_batch", None) if policies else None
    while True:
        while len(loops) < slots and (i := next(waiting, None)) is not None:
            try:
                loops[i] = _start(policies[i], specs[i], perception)
            except Exception as exc:
                logs[i] = _error_log(specs[i], exc)
        if not loops:
            return logs  # every route ended: failed to start, failed in a step, or done
        actions = None
        if batched is not None:
            try:
                actions = batched([loop.policy for loop in loops.values()], [loop.obs for loop in loops.values()])
            except Exception:  # e.g. one route's NaN observation: step them one by one, so that it fails alone
                actions = None
        for k, (i, loop) in enumerate(list(loops.items())):
            try:
                loop.step(actions[k] if actions is not None else loop.policy.act(loop.env, loop.obs))
            except Exception as exc:
                logs[i], loop.done = _error_log(specs[i], exc), True
            else:
                if loop.done:
                    logs[i] = loop.log
            if loop.done:
                del loops[i]


# -- many routes --------------------------------------------------------------------------------
class RouteWorker:
    """Runs chunks of routes for one policy. An item is ``(batch, [(index, route), ...])``: a
    learned policy drives the chunk's routes side by side, ``batch`` at a time (:func:`run_routes`),
    any other policy (or ``batch`` 1) one route after the other (:func:`run_route`); every route
    gets a fresh policy (a fork shares the network)."""

    def __init__(self, policy: PolicySpec, perception: ObservationConfig):
        self.policy, self.perception = policy, perception

    def run(self, item: tuple[int, list[tuple[int, RouteSpec | ExternalSpec]]]) -> list[tuple[int, RouteLog]]:
        batch, items = item
        first = self.policy.make()
        fork = getattr(first, "fork", None)
        twins = [first, *(fork() for _ in items[1:])] if fork is not None and batch > 1 and len(items) > 1 else []
        if twins and all(t is not None for t in twins) and all(isinstance(s, RouteSpec) for _, s in items):
            logs = run_routes(twins, [s for _, s in items], self.perception, batch)
        else:
            logs = [run_route(first if k == 0 else self.policy.make(), s, self.perception) for k, (_, s) in enumerate(items)]
        return [(i, log) for (i, _), log in zip(items, logs)]


def evaluate(policy: PolicySpec, specs: list, workers: int = 1, pools: PoolFactory = local_pool,
             perception: ObservationConfig | None = None,
             progress: Callable[[int, int, RouteLog], None] | None = None, batch: int = EVAL_BATCH) -> list[RouteLog]:
    """Run every spec on ``workers`` workers of ``pools``, each driving ``batch`` routes side by
    side with a learned policy (1: one after the other); results come back in the order of
    ``specs`` whatever the pool and the batch."""
    if not (isinstance(batch, int) and batch >= 1):
        raise ValueError(f"evaluate: batch must be a whole number >= 1, got {batch!r}")
    probe = policy.make()  # fail fast on a policy that cannot be built, before any worker starts
    # what the policy was trained to see (a checkpoint's own observation), else today's default
    perception = perception or getattr(probe, "observation", None) or ObservationConfig()
    logs: dict[int, RouteLog] = {}

    def done(results: list[tuple[int, RouteLog]]) -> bool:
        for index, log in results:
            logs[index] = log
            if progress:
                progress(len(logs), len(specs), log)
        return True

    # items of ~half a worker's share (so that a worker done early takes more), at least one batch
    size = 1 if batch == 1 else max(batch, -(-len(specs) // (2 * workers)))
    items = list(enumerate(specs))
    chunks = [(batch, items[k:k + size]) for k in range(0, len(items), size)]
    run_all(pools(RouteWorker, [(policy, perception)] * workers), chunks, workers, done)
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
