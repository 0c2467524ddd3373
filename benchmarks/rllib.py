"""The peer: RLlib's own samplers (EnvRunners) on our training scenario mix, policy only.

Needs the optional ``bench`` dependency group (``pip install -e '.[bench]'``: ``ray[rllib]`` of our
Ray's version, which pins gymnasium 1.2.2). :func:`available` says whether it is installed; the
suite (``python -m benchmarks``) then reports the RLlib rows as missing instead of failing.

RLlib runs, on :class:`MixEnv` (a rollout actor's routes in the same order, the observation
flattened as RLlib's connectors need, the same continuous action), one of two sampling modules:
``mlp``, PPO's default torch module (an MLP policy and value net sized to our policy's parameter
count: ~30× less compute per observation than ours), or ``ours``, :class:`benchmarks.rllib_module.DrivingRLModule`, our
driving model itself (the checkpoint's weights, its inference path: branches without perception
heads, the trajectory and control distributions and their top-1 choices) — the same compute per
observation as our rollout actors, without their per-env control layer, shadow expert and recording.

The like-for-like peer (``takeover``) does all of a rollout actor's work inside RLlib: the module
(:class:`benchmarks.rllib_module.DecisionRLModule`) runs our inference (:class:`PolicyNet`, batched over the
EnvRunner's envs) and hands each env its row of the outputs packed into one vector
(:func:`benchmarks.rllib_decisions.pack_decisions`); the env (:class:`TakeoverEnv`) runs a rollout worker's own per-env step on it
(:meth:`RolloutWorker.step_env`: driver, shadow expert, takeover monitor with its risk query,
recording, segments sent to the store actor with the same bound on segments in flight).

Each EnvRunner times its own ``sample()`` call, as our actors time their own ``run()``: Ray's call
overhead is outside both figures.
"""

from __future__ import annotations

import math
import time

import gymnasium as gym
import numpy as np

from benchmarks.rllib_decisions import decision_size, unpack_decision
from takead.actors.rollout import RolloutSpec, RolloutWorker, slot_routes
from takead.config import RolloutConfig
from takead.policy.agent import policy_config
from takead.policy.checkpoint import load_checkpoint
from takead.scenarios import make_env


def available() -> str:
    """'' when RLlib is importable, else why not."""
    try:
        import ray.rllib  # noqa: F401
    except ImportError as e:  # the bench group is optional
        return f"ray[rllib] not installed ({e.name}): pip install -e '.[bench]'"
    return ""


_ROUTES: dict[tuple[int, int], object] = {}  # per process: (slot, round) -> its route sequence


class MixEnv(gym.Env):
    """One gymnasium env over a rollout slot's training routes (a fresh scenario env per episode).

    ``config``: ``slot`` (the rollout slot whose routes every EnvRunner drives, its sub-envs in turn), ``round``,
    ``perception`` (the observation config of our policy, as a dict)."""

    def __init__(self, config: dict | None = None):
        config = dict(config or {})
        # the sub-envs of one EnvRunner draw from one route sequence, as the envs of a rollout actor do
        key = (int(config.get("slot", 0)), int(config.get("round", 1)))
        if key not in _ROUTES:
            _ROUTES[key] = slot_routes(*key, RolloutConfig())
        self.perception = dict(config.get("perception", {}))
        self.routes = _ROUTES[key]
        self.env = None
        self._started = False  # the first reset drives the route made here; later ones the next route
        self._next()
        self.observation_space = gym.spaces.flatten_space(self.env.observation_space)
        self.action_space = self.env.action_space
        self._space = self.env.observation_space

    def _next(self):
        self.route = next(self.routes)
        if self.env is not None:
            self.env.close()
        self.env = make_env(self.route, perception=self.perception)

    def reset(self, *, seed=None, options=None):
        if self._started:
            self._next()
        self._started = True
        obs, info = self.env.reset(seed=self.route.seed)
        return gym.spaces.flatten(self._space, obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(action, dtype=np.float32))
        return gym.spaces.flatten(self._space, obs), float(reward), terminated, truncated, {}


_SINKS: dict[int, object] = {}  # per process: one sink to the store actor, as a rollout actor has one


def _store_sink(max_inflight: int):
    if max_inflight not in _SINKS:
        import ray

        from takead.run.roles.placement import NAMESPACE
        from takead.run.roles.rollout_actor import BoundedSink
        from takead.run.roles.store_actor import STORE_NAME

        _SINKS[max_inflight] = BoundedSink(ray.get_actor(STORE_NAME, namespace=NAMESPACE), max_inflight)
    return _SINKS[max_inflight]


class TakeoverEnv(gym.Env):
    """One env of the like-for-like peer: a rollout worker of one env whose policy outputs come in
    as the action (one :func:`benchmarks.rllib_decisions.pack_decisions` row, computed by the EnvRunner's module) and whose
    step is the rollout actor's own (:meth:`RolloutWorker.step_env`). Episodes follow a rollout
    slot's training routes, the sub-envs of one EnvRunner drawing from one sequence.

    ``config``: ``policy`` (checkpoint directory: the observation config, the policy config, the
    sample schema), ``slot``, ``round``, ``store`` (true: segments go to the running store actor
    through one bounded sink per process, as from a rollout actor; false: kept in ``segments``)."""

    def __init__(self, config: dict | None = None):
        config = dict(config or {})
        key = (int(config.get("slot", 0)), int(config.get("round", 1)))
        if key not in _ROUTES:
            _ROUTES[key] = slot_routes(*key, RolloutConfig())
        ckpt = load_checkpoint(config["policy"])
        rollout = RolloutConfig(envs=1)
        self.segments: list = []
        sink = _store_sink(rollout.max_inflight) if config.get("store") else self.segments.append
        self.worker = RolloutWorker(f"rllib-slot{key[0]}", ckpt, RolloutSpec(rollout, policy=policy_config(ckpt)),
                                    key[1], _ROUTES[key], sink)
        self.vocab, self.points = ckpt.model.vocab.shape[:2]
        self._space = self.worker.episodes[0].env.observation_space
        self.observation_space = gym.spaces.flatten_space(self._space)
        self.action_space = gym.spaces.Box(-np.inf, np.inf, (decision_size(self.vocab, self.points),), np.float32)

    @property
    def episode(self):
        return self.worker.episodes[0]

    def reset(self, *, seed=None, options=None):
        """The episode the worker drives now (it starts the next route itself when one ends)."""
        return gym.spaces.flatten(self._space, self.episode.obs), {}

    def step(self, action):
        ep = self.episode
        self.worker.step_env(ep, unpack_decision(action, self.vocab, self.points), 0)
        ended = self.episode is not ep
        return gym.spaces.flatten(self._space, self.episode.obs), 0.0, ended, False, {}


def hidden_for(params: int, obs_dim: int, act_dim: int) -> int:
    """The width ``h`` of PPO's default ``[h, h]`` MLP whose sampling module (what an EnvRunner runs:
    the encoder ``obs·h + h + h·h + h`` and the policy head ``h → 2·act``, no value net) has about
    ``params`` parameters."""
    a, b, c = 1.0, obs_dim + 2 + 2 * act_dim, 2 * act_dim - params
    return max(int(round((-b + math.sqrt(b * b - 4 * a * c)) / (2 * a))), 1)


def _timed_sample(runner, steps: int) -> tuple[int, float]:
    t0 = time.perf_counter()
    episodes = runner.sample(num_timesteps=steps)
    return sum(len(e) for e in episodes), time.perf_counter() - t0


class RLlibSampler:
    """PPO's EnvRunnerGroup of ``runners`` remote EnvRunners (``envs`` envs each, ``cpus`` reserved each),
    sampling with ``module``: ``mlp`` (PPO's default, ``params`` parameters), ``ours`` (our
    driving model, the checkpoint ``policy``) or ``takeover`` (our inference and our per-env step
    on :class:`TakeoverEnv`, segments to the running store actor: the same work as a rollout actor)."""

    def __init__(self, runners: int, params: int, perception: dict, slot: int = 0, cpus: float = 1.0,
                 envs: int = 1, module: str = "mlp", policy: str | None = None):
        import torch
        from ray.rllib.algorithms.ppo import PPOConfig
        from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
        from ray.rllib.core.rl_module.rl_module import RLModuleSpec

        from benchmarks.rllib_module import DecisionRLModule, DrivingRLModule

        if module not in ("mlp", "ours", "takeover") or (module != "mlp" and not policy):
            raise ValueError(f"RLlibSampler: module must be 'mlp', 'ours' or 'takeover' (the last two with "
                             f"policy=CKPT_DIR), got {module!r}")
        probe = MixEnv({"slot": slot, "perception": perception})
        h = hidden_for(params, probe.observation_space.shape[0], probe.action_space.shape[0])
        space = probe.env.observation_space
        probe.env.close()
        config = (PPOConfig()
                  .environment(MixEnv, env_config={"slot": slot, "perception": perception})
                  .framework("torch")
                  .env_runners(num_env_runners=runners, num_envs_per_env_runner=envs, num_cpus_per_env_runner=cpus,
                               rollout_fragment_length="auto")
                  .learners(num_learners=0)
                  .debugging(log_level="ERROR"))
        if module == "takeover":  # our env step on the packed outputs: no rescaling or clipping of the action
            config = config.environment(TakeoverEnv, env_config={"slot": slot, "policy": str(policy), "store": True},
                                        normalize_actions=False, clip_actions=False)
            config = config.rl_module(rl_module_spec=RLModuleSpec(
                module_class=DecisionRLModule, model_config={"policy": str(policy), "space": space}))
        elif module == "ours":
            config = config.rl_module(rl_module_spec=RLModuleSpec(
                module_class=DrivingRLModule, model_config={"policy": str(policy), "space": space}))
        else:
            config = config.rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[h, h], vf_share_layers=False))
        self.algo = config.build_algo()
        m = self.algo.get_module()
        self.params = sum(p.numel() for p in m.parameters()) if isinstance(m, torch.nn.Module) else 0
        self.hidden = h if module == "mlp" else 0
        self.runners, self.module = runners, module

    def rates(self, steps: int) -> list[float]:
        """Env steps/s of each EnvRunner, all sampling ``steps`` at once."""
        group = self.algo.env_runner_group
        group.foreach_env_runner(lambda r: _timed_sample(r, 20), local_env_runner=False)  # warm
        out = group.foreach_env_runner(lambda r: _timed_sample(r, steps), local_env_runner=False)
        return [n / s for n, s in out]

    def stop(self) -> None:
        self.algo.stop()
