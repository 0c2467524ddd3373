"""The Ray roles of the system: who runs where and talks to whom. ``ray.remote`` is applied here
and nowhere else; every role is a plain class or function elsewhere, so each also runs in one
process (ARCHITECTURE.md).

* the driver (``takead run``, or a ``ray job submit`` entrypoint) owns the run directory; the
  replay store (one named actor, ``takead-store``) and the learner are pinned to the driver's node,
  so the store's disk is the learner's; the learner takes that node's GPU when it has one (submit
  the job with ``--entrypoint-resources '{"learner": 1}'`` to run the driver on the GPU node);
* rollout actors: ``rollout.num_cpus`` each (plus one unit of ``rollout.resource`` if set, so they
  land on rollout nodes), each with a :class:`BoundedSink` to the store (at most ``max_inflight``
  unacknowledged segments, then it waits: back-pressure, bounded memory);
* weights: ``(version, safetensors bytes)`` put once in the object store, the same reference
  handed to every actor.

Metrics are the ones in :mod:`takead.telemetry` (``ray.util.metrics``; Prometheus scrapes each
node's metrics agent).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict

import ray
from ray.autoscaler.sdk import request_resources
from ray.util import ActorPool
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from actors.rollout import RolloutWorker, Segment, slot_routes
from learner.pool import CONTROL_NAME, PoolControl
from learner.store import DaggerSources, ReplayStore
from takead.config import ExpertConfig, PolicyConfig, RolloutConfig, TakeoverConfig
from takead.data import SampleSchema
from takead.errors import InputError
from takead.policy.checkpoint import unpack_checkpoint
from takead.runtime import init_ray, local_instance
from takead.telemetry import metric
from takead.workers import PoolFactory, local_pool

NAMESPACE = "takead"
STORE_NAME = "takead-store"


def driver_node() -> str:
    return ray.get_runtime_context().get_node_id()


def node_resources(node_id: str) -> dict:
    """The resources one node of the cluster declares."""
    for n in ray.nodes():
        if n["NodeID"] == node_id:
            return n.get("Resources", {})
    return {}


def learner_options(device: str = "auto") -> tuple[dict, int]:
    """Ray options for learner work and its torch threads: on the driver's node (next to the store
    and the run directory), with one of its GPUs when it has one and ``device`` allows it. It
    reserves one CPU but, on the CPU, uses one thread per CPU of the node: nothing else runs then."""
    node = driver_node()
    res = node_resources(node)
    gpus = 1 if device != "cpu" and res.get("GPU", 0) >= 1 else 0
    threads = 1 if gpus else max(1, int(res.get("CPU", 1)))
    return {"num_cpus": 1, "num_gpus": gpus, "scheduling_strategy": NodeAffinitySchedulingStrategy(node, soft=False)}, threads


class StoreActor(ReplayStore):
    """The replay store with its metrics (a Ray actor)."""

    def __init__(self, root: str, schema_json: bytes, demos: str | None = None, shard_samples: int = 5000):
        super().__init__(root, SampleSchema.from_json(schema_json, "store schema"), demos, shard_samples)
        self.latest_version = 0
        self.m_stored = metric("takead_segments_stored")
        self.m_samples = metric("takead_samples_stored")
        self.m_discarded = metric("takead_segments_discarded")
        self.m_latency = metric("takead_store_write_seconds")
        self.m_lag = metric("takead_policy_version_lag")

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

    def __init__(self, store, packed: dict, actor: str, slot: int, round_: int, policy: dict, takeover: dict,
                 rollout: dict, expert: dict | None = None, threads: int = 1):
        import torch

        torch.set_num_threads(threads)
        from takead.config import from_dict

        ckpt = unpack_checkpoint(packed)
        self.cfg = from_dict(RolloutConfig, rollout, "rollout")
        self.sink = BoundedSink(store, self.cfg.max_inflight)
        self.worker = RolloutWorker(actor, ckpt, from_dict(PolicyConfig, policy, "policy"),
                                    from_dict(TakeoverConfig, takeover, "takeover"), self.cfg, round_,
                                    slot_routes(slot, round_, self.cfg), self.sink,
                                    from_dict(ExpertConfig, expert, "expert"))
        self.m_steps = metric("takead_env_steps")
        self.m_episodes = metric("takead_episodes")
        self.m_takeovers = metric("takead_takeovers")
        self.m_rate = metric("takead_env_steps_per_s")
        self.m_inflight = metric("takead_inflight_segments")
        self.m_version = metric("takead_policy_version")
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

    def retire(self) -> None:
        """Leaving the pool: everything sent is acknowledged, the rate gauge reads 0."""
        self.sink.drain()
        self.m_rate.set(0.0, {"actor": self.worker.stats.actor})
        self.m_inflight.set(0.0, {"actor": self.worker.stats.actor})

    def pid(self) -> int:
        import os

        return os.getpid()


def start_store(root: str, schema: SampleSchema, demos: str | None = None, shard_samples: int = 5000):
    """The named store actor on the driver's node; reused if it already runs."""
    store = ray.remote(StoreActor).options(
        name=STORE_NAME, namespace=NAMESPACE, get_if_exists=True, num_cpus=0, max_restarts=-1, max_task_retries=-1,
        scheduling_strategy=NodeAffinitySchedulingStrategy(driver_node(), soft=False),
    ).remote(root, schema.to_json(), demos, shard_samples)
    running = ray.get(store.location.remote())
    if running != str(root):
        raise RuntimeError(f"a store for {running} already runs in this Ray cluster; stop it or use that run directory")
    return store


def rollout_resources(rollout: RolloutConfig) -> dict:
    """One rollout actor's resource bundle (what the autoscaler is asked for per actor)."""
    bundle = {"CPU": rollout.num_cpus}
    if rollout.resource:
        bundle[rollout.resource] = 1
    return bundle


def start_rollout_actor(store, packed_ref, name: str, slot: int, round_: int, policy: PolicyConfig,
                        takeover: TakeoverConfig, rollout: RolloutConfig, expert: ExpertConfig | None = None):
    """One rollout actor. ``packed_ref`` is one object-store reference shared by all actors (never
    a copy per actor). A failed actor is replaced by the driver (a new slot)."""
    custom = rollout_resources(rollout)
    cpus = custom.pop("CPU")
    return ray.remote(RolloutActor).options(name=f"takead-rollout-r{round_}-{name}", namespace=NAMESPACE,
                                            num_cpus=cpus, resources=custom, max_restarts=0).remote(
        store, packed_ref, name, slot, round_, asdict(policy), asdict(takeover), asdict(rollout),
        asdict(expert or ExpertConfig()))


class LearnerActor:
    """The learner as one Ray process: reads the store's shards (same node), trains, checkpoints."""

    def __init__(self, packed: dict, cfg: dict, tensorboard: str | None = None, state_dir: str | None = None,
                 threads: int = 1):
        import torch

        from learner.learner import Learner
        from takead.config import LearnerConfig, from_dict

        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(True)  # with the fixed sample order and threads: bit-reproducible
        self.threads = threads
        writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(tensorboard)
        self.ckpt = unpack_checkpoint(packed)
        self.learner = Learner(self.ckpt, from_dict(LearnerConfig, cfg, "learner"), writer)
        if state_dir:
            self.learner.load_state(state_dir)
        self.m_loss, self.m_rate = metric("takead_learner_loss"), metric("takead_learner_samples_per_s")
        self.m_lag, self.m_version = metric("takead_learner_version_lag"), metric("takead_learner_version")
        self.m_version.set(self.learner.version)

    def _progress(self, stage: str, k: int, total: int, m: dict) -> None:
        if k % 10 == 0 or k == total:
            self.m_loss.set(m["loss"], {"stage": stage})
            if "version_lag" in m:
                self.m_lag.set(m["version_lag"], {"stage": stage})

    def train_round(self, dagger_sources: DaggerSources, simpo_sources: list[str]) -> dict:
        out = self.learner.train_round(dagger_sources, simpo_sources, self._progress)
        for stage, m in out.items():
            if "samples_per_s" in m:
                self.m_rate.set(m["samples_per_s"], {"stage": stage})
                m["threads"] = self.threads
        return out

    def checkpoint(self, directory: str, meta: dict) -> int:
        """Publish the next version and save it (weights + optimizer/RNG state) to ``directory``."""
        version = self.learner.checkpoint(directory, self.ckpt.observation, self.ckpt.policy, meta)
        self.m_version.set(version)
        return version


def start_learner(packed_ref, cfg, tensorboard: str | None = None, state_dir: str | None = None):
    """The learner actor, placed by :func:`learner_options` (the store's node; its GPU if any)."""
    opts, threads = learner_options(cfg.device)
    return ray.remote(LearnerActor).options(**opts).remote(packed_ref, asdict(cfg), tensorboard, state_dir,
                                                           cfg.threads or threads)


def _pretrain(demo_dir: str, ckpt_dir: str, tensorboard: str, model_cfg, pretrain_cfg, policy: dict,
              threads: int, meta: dict | None) -> dict:
    import torch

    from takead.policy.train import pretrain_checkpoint

    torch.set_num_threads(threads)
    return pretrain_checkpoint(demo_dir, ckpt_dir, model_cfg, pretrain_cfg, policy, tensorboard, log=print, meta=meta)


def pretrain_remote(demo_dir: str, ckpt_dir: str, tensorboard: str, model_cfg, pretrain_cfg, policy: dict,
                    meta: dict | None = None) -> dict:
    """Imitation pre-training as a Ray task placed like the learner (driver's node, its GPU if any);
    the checkpoint (with ``meta`` in its config) is written to ``ckpt_dir`` on that node."""
    opts, threads = learner_options(pretrain_cfg.device)
    task = ray.remote(_pretrain).options(max_retries=0, **opts)
    return ray.get(task.remote(demo_dir, ckpt_dir, tensorboard, model_cfg, pretrain_cfg, policy, threads, meta))


def start_control(actors: int, slots: int):
    """The named control actor on the driver's node; owned by the driver (it goes when the driver
    does), so a second collection in the same cluster is refused by name."""
    try:
        return ray.remote(PoolControl).options(
            name=CONTROL_NAME, namespace=NAMESPACE, num_cpus=0, max_restarts=0,
            scheduling_strategy=NodeAffinitySchedulingStrategy(driver_node(), soft=False)).remote(actors, slots)
    except ValueError as exc:
        raise RuntimeError(f"another collection already runs in this Ray cluster ({CONTROL_NAME} exists): {exc}") from None


def get_control():
    """The running collection's control actor (``ValueError`` naming the problem if none runs)."""
    from learner.roles import NAMESPACE

    try:
        return ray.get_actor(CONTROL_NAME, namespace=NAMESPACE)
    except ValueError:
        raise InputError(f"no {CONTROL_NAME} actor in this Ray cluster: is `takead run` or `takead collect` "
                         "running there?") from None


def request_rollout_resources(actors: int, bundle: dict) -> None:
    """Ask the autoscaler for ``actors`` rollout bundles (replaces any earlier request; 0 clears it)."""
    request_resources(bundles=[dict(bundle) for _ in range(actors)])


def scale(actors: int) -> int:
    """Resize the running collection's pool (``takead scale``); returns the previous target."""
    return ray.get(get_control().scale.remote(actors))


def live_figures() -> dict:
    """The running collection's figures, asked through the cluster (``takead status --address``):
    the control's target and status, and the store's figures (None if no store runs)."""
    doc = ray.get(get_control().figures.remote())
    try:
        doc["store"] = ray.get(ray.get_actor(STORE_NAME, namespace=NAMESPACE).figures.remote())
    except ValueError:
        doc["store"] = None
    return doc

# -- worker pools (evaluation routes, demonstrations) ----------------------------------------------
class RayPool:
    """A :class:`takead.workers.WorkerPool` of Ray actors, one CPU each (Ray's ``ActorPool``).

    On a local instance that an earlier stage started with fewer CPUs than the pool has workers
    (``init_ray`` keeps the first size), the workers share its CPUs: a worker that could never be
    placed would leave the pool waiting on it for ever. A joined cluster may grow, so there each
    worker asks for a whole CPU."""

    def __init__(self, worker_class: type, worker_args: Sequence[tuple]):
        init_ray(num_cpus=len(worker_args))
        cpus = 1.0
        if local_instance():
            cpus = min(1.0, ray.cluster_resources().get("CPU", 0.0) / len(worker_args))
        remote = ray.remote(num_cpus=cpus)(worker_class)
        self.actors = [remote.remote(*args) for args in worker_args]
        self.pool = ActorPool(self.actors)

    def submit(self, item) -> None:
        self.pool.submit(lambda actor, value: actor.run.remote(value), item)

    def has_next(self) -> bool:
        return self.pool.has_next()

    def get_next_unordered(self):
        return self.pool.get_next_unordered()

    def close(self) -> None:
        for a in self.actors:
            ray.kill(a)


def pools(workers: int) -> PoolFactory:
    """Ray actors for ``workers`` > 1, this process otherwise (what every ``--workers`` means)."""
    return RayPool if workers > 1 else local_pool
