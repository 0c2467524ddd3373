"""Who talks to whom, on Ray. ``ray.remote`` is applied here and nowhere else.

* the replay store: one named actor (``takead-store``), placed on the driver's node (its disk is
  the learner's), exporting store metrics;
* rollout actors: one CPU each, each with a :class:`BoundedSink` to the store (at most
  ``max_inflight`` unacknowledged segments, then it waits: back-pressure, bounded memory);
* weights: ``(version, safetensors bytes)`` put once in the object store, the same reference
  handed to every actor.

Metrics go through ``ray.util.metrics`` (Prometheus via the Ray dashboard's exporter).
"""

from __future__ import annotations

from dataclasses import asdict

import ray
from ray.util import metrics

from actors.rollout import RolloutWorker, Segment, train_routes
from takead.config import RolloutConfig, TakeoverConfig
from learner.store import ReplayStore
from takead.data import SampleSchema
from takead.policy.agent import PolicyConfig
from takead.policy.checkpoint import unpack_checkpoint

NAMESPACE = "takead"
STORE_NAME = "takead-store"
_LATENCY_BOUNDARIES = [0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0]


class StoreActor(ReplayStore):
    """The replay store with its metrics (a Ray actor)."""

    def __init__(self, root: str, schema_json: bytes, demos: str | None = None, shard_samples: int = 5000):
        super().__init__(root, SampleSchema.from_json(schema_json, "store schema"), demos, shard_samples)
        self.latest_version = 0
        self.m_stored = metrics.Counter("takead_segments_stored", "takeover segments stored", tag_keys=("trigger",))
        self.m_samples = metrics.Counter("takead_samples_stored", "takeover samples stored", tag_keys=("trigger",))
        self.m_discarded = metrics.Counter("takead_segments_discarded", "segments discarded", tag_keys=("reason",))
        self.m_latency = metrics.Histogram("takead_store_write_seconds", "store write latency per segment",
                                           boundaries=_LATENCY_BOUNDARIES)
        self.m_lag = metrics.Gauge("takead_policy_version_lag", "latest policy version minus the data's",
                                   tag_keys=("actor",))

    def location(self) -> str:
        return self.uri or str(self.root)

    def set_latest_version(self, version: int) -> None:
        self.latest_version = version

    def add(self, seg: Segment) -> dict:
        ack = super().add(seg)
        if seg.discarded:
            self.m_discarded.inc(1, {"reason": seg.discarded})
        else:
            self.m_stored.inc(1, {"trigger": seg.trigger})
            self.m_samples.inc(len(seg.samples), {"trigger": seg.trigger})
        self.m_latency.observe(ack["seconds"])
        self.m_lag.set(self.latest_version - seg.policy_version, {"actor": seg.actor})
        return ack

    def figures(self) -> dict:
        lat = sorted(self.write_seconds)
        return {"stats": self.stats(), "write_p50_ms": 1000 * lat[len(lat) // 2] if lat else 0.0,
                "write_max_ms": 1000 * lat[-1] if lat else 0.0, "recovered": self.recovered}


class BoundedSink:
    """Send segments to the store with at most ``max_inflight`` awaiting acknowledgement."""

    def __init__(self, store, max_inflight: int):
        self.store, self.max_inflight = store, max_inflight
        self.inflight: list = []
        self.acked = 0
        self.waits = 0

    def __call__(self, seg: Segment) -> None:
        self.inflight.append(self.store.add.remote(seg))
        while len(self.inflight) >= self.max_inflight:
            ready, self.inflight = ray.wait(self.inflight, num_returns=1)
            ray.get(ready)  # a store failure surfaces here, in the actor that sent the segment
            self.acked += 1
            self.waits += 1

    def drain(self) -> None:
        ray.get(self.inflight)
        self.acked += len(self.inflight)
        self.inflight = []


class RolloutActor:
    """A :class:`RolloutWorker` with its sink and metrics (a Ray actor)."""

    def __init__(self, store, packed: dict, actor: str, index: int, n_actors: int, round_: int, policy: dict,
                 takeover: dict, rollout: dict, generation: int = 0, threads: int = 1):
        import torch

        torch.set_num_threads(threads)
        from takead.config import from_dict

        ckpt = unpack_checkpoint(packed)
        self.cfg = from_dict(RolloutConfig, rollout, "rollout")
        self.sink = BoundedSink(store, self.cfg.max_inflight)
        self.worker = RolloutWorker(actor, ckpt, from_dict(PolicyConfig, policy, "policy"),
                                    from_dict(TakeoverConfig, takeover, "takeover"), self.cfg, round_,
                                    train_routes(index, n_actors, round_, self.cfg, generation), self.sink)
        tags = ("actor",)
        self.m_steps = metrics.Counter("takead_env_steps", "env steps driven", tag_keys=tags)
        self.m_episodes = metrics.Counter("takead_episodes", "episodes finished", tag_keys=tags)
        self.m_takeovers = metrics.Counter("takead_takeovers", "takeovers", tag_keys=("actor", "trigger"))
        self.m_rate = metrics.Gauge("takead_env_steps_per_s", "env steps per second", tag_keys=tags)
        self.m_inflight = metrics.Gauge("takead_inflight_segments", "segments awaiting the store", tag_keys=tags)
        self.m_version = metrics.Gauge("takead_policy_version", "policy version driving", tag_keys=tags)
        self._last = asdict(self.worker.stats)

    def set_weights(self, version: int, blob: bytes) -> int:
        return self.worker.set_weights(version, blob)

    def run(self, steps: int | None = None) -> dict:
        st = self.worker.run(steps)
        cur, tag = asdict(st), {"actor": st.actor}
        self.m_steps.inc(max(cur["env_steps"] - self._last["env_steps"], 0), tag)
        if cur["episodes"] > self._last["episodes"]:
            self.m_episodes.inc(cur["episodes"] - self._last["episodes"], tag)
        for trig, n in cur["takeovers"].items():
            d = n - self._last["takeovers"].get(trig, 0)
            if d:
                self.m_takeovers.inc(d, {"actor": st.actor, "trigger": trig})
        self.m_rate.set(st.steps_per_s, tag)
        self.m_inflight.set(len(self.sink.inflight), tag)
        self.m_version.set(st.policy_version, tag)
        self._last = cur
        return {**cur, "steps_per_s": st.steps_per_s, "inflight": len(self.sink.inflight), "sink_waits": self.sink.waits}

    def drain(self) -> None:
        self.sink.drain()

    def pid(self) -> int:
        import os

        return os.getpid()


def start_store(root: str, schema: SampleSchema, demos: str | None = None, shard_samples: int = 5000):
    """The named store actor on this (the driver's) node; reused if it already runs."""
    node = ray.get_runtime_context().get_node_id()
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    store = ray.remote(StoreActor).options(
        name=STORE_NAME, namespace=NAMESPACE, get_if_exists=True, num_cpus=0, max_restarts=-1, max_task_retries=-1,
        scheduling_strategy=NodeAffinitySchedulingStrategy(node, soft=False),
    ).remote(root, schema.to_json(), demos, shard_samples)
    running = ray.get(store.location.remote())
    if running != str(root):
        raise RuntimeError(f"a store for {running} already runs in this Ray cluster; stop it or use that run directory")
    return store


def start_rollout_actor(store, packed_ref, index: int, n_actors: int, round_: int, policy: PolicyConfig,
                        takeover: TakeoverConfig, rollout: RolloutConfig, generation: int = 0):
    """One rollout actor (one CPU). ``packed_ref`` is one object-store reference shared by all
    actors (never a copy per actor). A failed actor is replaced by the driver (next generation)."""
    name = f"actor-{index}" + (f".{generation}" if generation else "")
    return ray.remote(RolloutActor).options(name=f"takead-rollout-r{round_}-{name}", namespace=NAMESPACE, num_cpus=1,
                                            max_restarts=0).remote(
        store, packed_ref, name, index, n_actors, round_, asdict(policy), asdict(takeover), asdict(rollout), generation)


class LearnerActor:
    """The learner as one Ray process: reads the store's shards (same node), trains, checkpoints."""

    def __init__(self, packed: dict, cfg: dict, tensorboard: str | None = None, state_dir: str | None = None):
        import torch

        from learner.learner import Learner
        from takead.config import LearnerConfig, from_dict

        torch.set_num_threads(max(1, int(ray.get_runtime_context().get_assigned_resources().get("CPU", 1))))
        writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(tensorboard)
        self.ckpt = unpack_checkpoint(packed)
        self.learner = Learner(self.ckpt, from_dict(LearnerConfig, cfg, "learner"), writer)
        if state_dir:
            self.learner.load_state(state_dir)

    def train_round(self, dagger_sources: list[str], simpo_sources: list[str]) -> dict:
        from takead.policy.dataset import load_samples

        out = {}
        cfg = self.learner.cfg
        if cfg.dagger and cfg.dagger_epochs:
            out["dagger"] = self.learner.dagger(dagger_data(dagger_sources, cfg.takeover_weight))
        if cfg.simpo and cfg.simpo_epochs and simpo_sources:
            out["simpo"] = self.learner.simpo(load_samples(*simpo_sources, with_versions=True))
        return out

    def checkpoint(self, directory: str, meta: dict) -> int:
        """Publish the next version and save it (weights + optimizer/RNG state) to ``directory``."""
        from takead.policy.checkpoint import Checkpoint, save_checkpoint

        version, _ = self.learner.publish()
        save_checkpoint(directory, Checkpoint(self.learner.model, self.ckpt.observation, self.ckpt.policy, version, meta))
        self.learner.save_state(directory)
        if self.learner.writer is not None:
            self.learner.writer.flush()
        return version


def dagger_data(sources: list[str], takeover_weight: float):
    """Demos ∪ takeover shards as one training set; takeover samples weighted ``takeover_weight``
    (shards of the store live under ``round-RRR/``; anything else is demonstrations)."""
    import torch

    from takead.policy.dataset import SampleTensors, load_samples

    takeovers = [s for s in sources if "round-" in s]
    demos = [s for s in sources if s not in takeovers]
    parts = [load_samples(*group, with_versions=True) for group in (demos, takeovers) if group]
    data = SampleTensors.concat(parts)
    if takeover_weight != 1.0 and takeovers:
        n_demo = len(parts[0]) if demos else 0
        w = torch.ones(len(data))
        w[n_demo:] = takeover_weight
        data.data["weight"] = w
    return data


def start_learner(packed_ref, cfg, tensorboard: str | None = None, state_dir: str | None = None):
    """The learner next to the store (the store's disk is the learner's), on a GPU when the
    cluster has one."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    gpus = 1 if ray.cluster_resources().get("GPU", 0) >= 1 else 0
    node = ray.get_runtime_context().get_node_id()
    return ray.remote(LearnerActor).options(
        num_cpus=1, num_gpus=gpus, scheduling_strategy=NodeAffinitySchedulingStrategy(node, soft=gpus > 0),
    ).remote(packed_ref, asdict(cfg), tensorboard, state_dir)
