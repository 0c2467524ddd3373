"""The rollout worker: the current policy drives training routes, the expert shadows it, takeover
segments go to a sink (the replay store). A plain class; :mod:`takead.run.roles` wraps it in Ray.

One worker runs ``envs`` envs side by side and batches the policy's forward pass across them.
Samples are of three kinds (``meta.kind``), every one labelled by the shadow expert at its state:
``takeover`` (the expert drove), ``pre`` (the policy drove, within ``takeover.pre_window`` s
before a trigger: its own mistake states; sent with that takeover's segment) and, with
``takeover.record_policy``, ``policy`` (every other step the policy drove; sent in segments of
kind ``policy``).
Every sample is stamped with the policy version that produced it; weights arrive as
``(version, safetensors bytes)`` and older versions are refused. Segments are encoded with the
sample schema before they leave (bytes, never pickled objects).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import torch
from safetensors.torch import load as load_safetensors

from takead.actors.live import LiveView
from takead.actors.recording import EpisodeRecorder, lanes_of, segment_scenes
from takead.actors.shadow import ShadowExpert
from takead.actors.takeover import discard_reason
from takead.config import ExpertConfig, PolicyConfig, RolloutConfig, TakeoverConfig
from takead.policy.agent import ControlState, Distributions, PolicyNet, PolicyOutput
from takead.policy.checkpoint import Checkpoint
from takead.scenarios import SCENARIOS, RouteSpec, check_scenarios, make_env

POLICY_SEGMENT = 25  # policy-kind samples per segment sent (5 s of driving at 5 Hz)


def _policy_fields(dist: Distributions, i: int, mine: PolicyOutput) -> dict[str, np.ndarray]:
    """The ``policy/*`` arrays of env ``i``'s step (built only for a step that is recorded)."""
    c = mine.control
    return {"traj_probs": dist.traj_probs[i], "throttle_probs": dist.throttle_probs[i],
            "brake_probs": dist.brake_probs[i], "steer_probs": dist.steer_probs[i],
            "traj_index": np.array([mine.traj_index]), "bins": np.array(mine.bins), "plan": mine.plan,
            "control": np.array([c.throttle, c.brake, c.steer])}


@dataclass(frozen=True)
class RolloutSpec:
    """Everything a rollout worker drives with beside its checkpoint, passed whole along the
    rollout path (loop → collection → actor → worker)."""

    rollout: RolloutConfig = field(default_factory=RolloutConfig)
    takeover: TakeoverConfig = field(default_factory=TakeoverConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)

    def __post_init__(self) -> None:
        check_scenarios(self.rollout.scenarios)  # here, in the driver: not in every actor it would start


@dataclass
class Segment:
    """One takeover: its samples encoded with the store's schema, plus what the store indexes."""

    actor: str
    round: int
    policy_version: int
    trigger: str
    scenario: str
    seed: int
    index: int  # segment number within its episode
    samples: list[bytes]
    discarded: str = ""  # why the segment was dropped (its samples are then not sent)
    kind: str = "takeover"  # or "policy": a batch of the policy's own steps (takeover.record_policy)
    scenes: list[bytes] = field(default_factory=list)  # one encoded Foxglove SceneUpdate per sample (rollout.scene)
    pre: int = 0
    """Of ``samples``, the policy's own steps before the trigger (kind ``pre``: labelled in hindsight)."""


@dataclass
class RolloutStats:
    """Cumulative figures of one actor (what the live view and the metrics show)."""

    actor: str
    env_steps: int = 0
    policy_steps: int = 0
    episodes: int = 0
    takeovers: dict[str, int] = field(default_factory=dict)
    segments: int = 0
    samples: int = 0
    """Samples of kept takeover segments (their ``pre`` samples included)."""
    policy_samples: int = 0
    """Samples of the policy's own steps sent (``takeover.record_policy``)."""
    discarded: dict[str, int] = field(default_factory=dict)
    policy_version: int = 0
    seconds: float = 0.0
    km: float = 0.0

    @property
    def steps_per_s(self) -> float:
        return self.env_steps / self.seconds if self.seconds > 0 else 0.0


def slot_routes(slot: int, round_: int, cfg: RolloutConfig) -> Iterator[RouteSpec]:
    """The training routes of one rollout slot (an actor's share of a round's routes, one of
    ``rollout.slots``), interleaved over scenario types.

    Every actor a round starts (first, scaled up, or replacing a failed one) gets a fresh slot, so
    routes are disjoint between actors, rounds and replacements, whatever the pool's size does."""
    if not 0 <= slot < cfg.slots:
        raise ValueError(f"rollout slot {slot} out of range: a round may start at most rollout.slots={cfg.slots} actors")
    check_scenarios(cfg.scenarios)
    names = list(cfg.scenarios or SCENARIOS)
    base = cfg.seed_base + round_ * cfg.round_stride
    j = slot
    while True:
        seed = base + j // len(names)
        if seed >= min(base + cfg.round_stride, 1_000_000):
            raise RuntimeError(f"rollout slot {slot} ran out of round {round_}'s training seeds: raise rollout.round_stride")
        yield RouteSpec(names[j % len(names)], seed, "train")
        j += cfg.slots


class _Episode:
    """One env of a worker and everything that follows the episode running on it."""

    def __init__(self, spec: RouteSpec, worker: RolloutWorker):
        w = worker
        self.spec = spec
        self.env = make_env(spec, perception=asdict(w.observation)).unwrapped
        self.obs, _ = self.env.reset(seed=spec.seed)
        self.shadow = ShadowExpert(self.env, self.env.tracker, w.takeover_cfg, w.expert_cfg)
        self.monitor = self.shadow.monitor
        self.control_state = ControlState(w.policy_cfg, 1.0 / self.env.config["policy_frequency"])
        meta = {"scenario": spec.scenario, "seed": spec.seed, "split": spec.split, "round": w.round,
                "actor": w.actor, "driver": "expert"}
        self.recorder = EpisodeRecorder(meta, scene=w.cfg.scene, lanes=False)
        self._lanes: list | None = None
        self.step = 0
        self.windows: dict[int, list] = {}  # segment -> [start time, end time, speeds]
        self.recorded: dict[int, int] = {}  # segment -> samples recorded
        self.ready: dict[int, list] = {}  # segment -> samples whose futures are complete
        dt = 1.0 / self.env.config["policy_frequency"]
        # the meta of the policy's latest recorded steps: claimed as ``pre`` by the next trigger
        self.pre: deque[dict] = deque(maxlen=int(round(w.takeover_cfg.pre_window / dt)))
        self.policy_ready: list = []  # policy-kind samples whose futures are complete
        self.policy_segments = 0

    def scenes(self, items: list) -> list[bytes]:
        """The Foxglove scenes of a segment's samples (none unless ``rollout.scene``)."""
        if not items or items[0][2] is None:
            return []
        if self._lanes is None:
            self._lanes = lanes_of(self.env)
        return segment_scenes(items, self._lanes)


class RolloutWorker:
    """Drives ``cfg.envs`` envs with the policy, the expert in shadow, and emits takeover segments."""

    def __init__(self, actor: str, ckpt: Checkpoint, spec: RolloutSpec, round_: int, routes: Iterator[RouteSpec],
                 sink: Callable[[Segment], None] | None = None):
        self.actor, self.round, self.cfg, self.expert_cfg = actor, round_, spec.rollout, spec.expert
        self.policy_cfg, self.takeover_cfg = spec.policy, spec.takeover
        policy_cfg, cfg = spec.policy, spec.rollout
        self.observation = ckpt.observation
        if policy_cfg.threads:  # actors run side by side: one torch thread each by default

            torch.set_num_threads(policy_cfg.threads)
        self.net = PolicyNet(ckpt, replace(policy_cfg, block=0))  # no padding: a collection is not replayed
        self.schema = ckpt.replay_schema()
        self.routes = routes
        self.sink = sink or (lambda seg: None)
        self.stats = RolloutStats(actor, policy_version=ckpt.version)
        self._km_done = 0.0
        self.episodes = [_Episode(next(self.routes), self) for _ in range(cfg.envs)]
        self.live = None
        if cfg.live_view and actor.endswith("-0"):  # the first actor's first env, live in Foxglove

            self.live = LiveView(cfg.live_view, cfg.live_view_host, name=f"takead {actor}")

    def close(self) -> None:
        """Stop the live view, if any (an actor's process ending stops it too)."""
        if self.live is not None:
            self.live.close()
            self.live = None

    # -- weights ----------------------------------------------------------------------------------
    def set_weights(self, version: int, blob: bytes) -> int:
        """Load ``(version, safetensors bytes)``; an older version than the one loaded is refused."""
        self.net.load_state(version, load_safetensors(blob))
        self.stats.policy_version = version
        return version

    # -- driving ------------------------------------------------------------------------------------
    def run(self, steps: int | None = None) -> RolloutStats:
        """Drive ``steps`` policy steps per env (default ``cfg.chunk_steps``); returns cumulative stats."""
        t0 = time.perf_counter()
        for _ in range(steps or self.cfg.chunk_steps):
            dist = self.net([s.obs for s in self.episodes])
            for i, ep in enumerate(self.episodes):
                self.step_env(ep, dist, i)
        self.stats.seconds += time.perf_counter() - t0
        self.stats.km = self._km_done + sum(s.env.route_log.distance for s in self.episodes) / 1000
        return self.stats

    def _records_policy_steps(self) -> bool:
        return self.takeover_cfg.pre_window > 0 or self.takeover_cfg.record_policy

    def step_env(self, ep: _Episode, dist: Distributions, i: int) -> None:
        """One step of the env ``ep`` given the policy's outputs ``dist`` (row ``i`` is this env's):
        the driver's control, the shadow expert and the takeover monitor, recording, the env step,
        shipping finished segments and, at the episode's end, a fresh episode in its place. RLlib's
        like-for-like peer (:class:`benchmarks.rllib.TakeoverEnv`) runs exactly this per step."""
        env, st = ep.env, self.stats
        mine: PolicyOutput = ep.control_state.control(ep.obs, dist, i)
        shadow = ep.shadow.step(env, mine)  # every step: the shadow expert keeps its own state
        trigger, started, expert = shadow.trigger, shadow.started, shadow.expert
        if shadow.driver == "expert":
            seg = ep.monitor.segment
            if started:
                env.route_log.takeovers += 1
                st.takeovers[trigger] = st.takeovers.get(trigger, 0) + 1
                ep.windows[seg] = [env.time, env.time, []]
                claimed = [m for m in ep.pre if m["kind"] == "policy"]  # the policy's steps just before
                for m in claimed:
                    m.update(kind="pre", segment=seg, trigger=trigger)
                ep.recorded[seg] = len(claimed)
                ep.pre.clear()
            ep.windows[seg][1] = env.time
            ep.windows[seg][2].append(float(env.vehicle.speed))
            ep.recorded[seg] = ep.recorded.get(seg, 0) + 1
            ep.recorder.record(env, ep.obs, env.observer.truth, expert, ep.step,
                                 {"trigger": trigger, "segment": seg, "policy_version": self.net.version,
                                  "kind": "takeover"}, _policy_fields(dist, i, mine))
            action = expert.action
        else:
            if self._records_policy_steps():  # labelled by the expert at the policy's own state
                ep.recorder.record(env, ep.obs, env.observer.truth, expert, ep.step,
                                     {"trigger": "", "segment": -1, "policy_version": self.net.version,
                                      "kind": "policy", "driver": "policy"}, _policy_fields(dist, i, mine))
                ep.pre.append(ep.recorder.samples[-1][1])
            else:
                ep.recorder.track(env)
            st.policy_steps += 1
            action = mine.action
        if self.live is not None and i == 0:
            probs = {k: getattr(dist, f"{k}_probs")[i] for k in ("traj", "throttle", "brake", "steer")}
            self.live.show(env, expert, mine, shadow.driver, trigger if shadow.driver == "expert" else "",
                           ep.spec.scenario, ep.step == 0, probs)
        ep.obs, _, terminated, truncated, _ = env.step(action)
        st.env_steps += 1
        ep.step += 1
        dt = 1.0 / env.config["policy_frequency"]
        if terminated or truncated:
            st.episodes += 1
            self._km_done += env.route_log.distance / 1000  # the monitor already measures the distance
            self._ship(ep, ep.recorder.finish(dt), dt, episode_over=True)
            self.episodes[self.episodes.index(ep)] = _Episode(next(self.routes), self)
        elif ep.recorder.samples:
            self._ship(ep, ep.recorder.pop_ready(dt), dt, episode_over=False)

    def _ship(self, ep: _Episode, samples: list, dt: float, episode_over: bool) -> None:
        """Send every segment whose samples are all complete (futures filled): check it against the
        infraction log, then send it kept (encoded) or as a discard record. The policy's own steps
        no trigger claimed go out in ``policy`` segments (``record_policy``) or are dropped."""
        st, log = self.stats, ep.env.route_log
        for arrays, meta, scene in samples:
            if meta["segment"] >= 0:
                ep.ready.setdefault(meta["segment"], []).append((arrays, meta, scene))
            elif self.takeover_cfg.record_policy:  # complete: no later trigger can claim it any more
                ep.policy_ready.append((arrays, meta, scene))
        for seg in sorted(ep.ready):
            items = ep.ready[seg]
            if not episode_over and (len(items) < ep.recorded[seg] or (seg == ep.monitor.segment and ep.monitor.active)):
                continue
            del ep.ready[seg]
            start, end, speeds = ep.windows[seg]
            reason = discard_reason(log.infractions, start, end + dt, speeds, self.takeover_cfg)
            meta = next(m for _, m, _ in items if m["kind"] == "takeover")
            if reason:
                st.discarded[reason] = st.discarded.get(reason, 0) + 1
                self.sink(Segment(self.actor, self.round, meta["policy_version"], meta["trigger"], ep.spec.scenario,
                                  ep.spec.seed, seg, [], discarded=reason))
                continue
            encoded = [self.schema.encode(a, m) for a, m, _ in items]
            st.segments += 1
            st.samples += len(encoded)
            self.sink(Segment(self.actor, self.round, meta["policy_version"], meta["trigger"], ep.spec.scenario,
                              ep.spec.seed, seg, encoded, scenes=ep.scenes(items),
                              pre=sum(m["kind"] == "pre" for _, m, _ in items)))
        if ep.policy_ready and (episode_over or len(ep.policy_ready) >= POLICY_SEGMENT):
            items, ep.policy_ready = ep.policy_ready, []
            st.policy_samples += len(items)
            self.sink(Segment(self.actor, self.round, items[0][1]["policy_version"], "policy", ep.spec.scenario,
                              ep.spec.seed, ep.policy_segments, [self.schema.encode(a, m) for a, m, _ in items],
                              kind="policy", scenes=ep.scenes(items)))
            ep.policy_segments += 1
