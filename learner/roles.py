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

import itertools
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path

import ray
import torch
from ray.autoscaler.sdk import request_resources
from ray.util import ActorPool
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from actors.rollout import RolloutSpec, RolloutWorker, Segment, rollout_schema, slot_routes
from learner.pool import CONTROL_NAME, CONTROL_STATE, PoolControl
from learner.services import RoundLearner, pretrain
from learner.status import CollectStatus, refresh, write_status
from learner.store import DaggerSources, ReplayStore
from takead.config import LearnerConfig, RolloutConfig
from takead.data import SampleSchema
from takead.errors import InputError, StopError
from takead.policy.checkpoint import Checkpoint, pack_checkpoint, unpack_checkpoint
from takead.runtime import init_ray, local_instance
from takead.telemetry import LiveGauges, metric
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

    def __init__(self, root: str, schema_json: bytes, demos: str | None = None, shard_samples: int = 5000,
                 info: dict | None = None):
        super().__init__(root, SampleSchema.from_json(schema_json, "store schema"), demos, shard_samples, info=info)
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

    def __init__(self, store, packed: dict, actor: str, slot: int, round_: int, spec: RolloutSpec):
        torch.set_num_threads(1)  # actors run side by side (``policy.threads`` may say otherwise)
        self.sink = BoundedSink(store, spec.rollout.max_inflight)
        self.worker = RolloutWorker(actor, unpack_checkpoint(packed), spec, round_,
                                    slot_routes(slot, round_, spec.rollout), self.sink)
        self.m_steps = metric("takead_env_steps")
        self.m_episodes = metric("takead_episodes")
        self.m_takeovers = metric("takead_takeovers")
        self.m_rate = metric("takead_env_steps_per_s")
        self.m_inflight = metric("takead_inflight_segments")
        self.m_version = metric("takead_policy_version")
        self.gauges = LiveGauges()  # per-chunk state: kept exported between chunks (and after, while the actor lives)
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
        self.gauges.set(self.m_rate, st.steps_per_s, tag)
        self.gauges.set(self.m_inflight, len(self.sink.inflight), tag)
        self.gauges.set(self.m_version, st.policy_version, tag)
        self._last = cur
        return {**cur, "steps_per_s": st.steps_per_s, "inflight": len(self.sink.inflight), "sink_waits": self.sink.waits}

    def drain(self) -> None:
        self.sink.drain()

    def retire(self) -> None:
        """Leaving the pool: everything sent is acknowledged, the rate gauge reads 0."""
        self.sink.drain()
        self.gauges.set(self.m_rate, 0.0, {"actor": self.worker.stats.actor})
        self.gauges.set(self.m_inflight, 0.0, {"actor": self.worker.stats.actor})


def start_store(root: str, schema: SampleSchema, demos: str | None = None, shard_samples: int = 5000,
                info: dict | None = None):
    """The named store actor on the driver's node; reused if it already runs."""
    store = ray.remote(StoreActor).options(
        name=STORE_NAME, namespace=NAMESPACE, get_if_exists=True, num_cpus=0, max_restarts=-1, max_task_retries=-1,
        scheduling_strategy=NodeAffinitySchedulingStrategy(driver_node(), soft=False),
    ).remote(root, schema.to_json(), demos, shard_samples, info)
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


def start_rollout_actor(store, packed_ref, name: str, slot: int, round_: int, spec: RolloutSpec):
    """One rollout actor. ``packed_ref`` is one object-store reference shared by all actors (never
    a copy per actor). A failed actor is replaced by the driver (a new slot)."""
    custom = rollout_resources(spec.rollout)
    cpus = custom.pop("CPU")
    return ray.remote(RolloutActor).options(name=f"takead-rollout-r{round_}-{name}", namespace=NAMESPACE,
                                            num_cpus=cpus, resources=custom, max_restarts=0).remote(
        store, packed_ref, name, slot, round_, spec)


class LearnerActor(RoundLearner):
    """The round's learner as one Ray process, with its metrics: reads the store's shards (same
    node), trains, checkpoints."""

    def __init__(self, packed: dict, cfg: LearnerConfig, tensorboard: str | None, state_dir: str | None, threads: int):
        super().__init__(unpack_checkpoint(packed), cfg, threads, tensorboard, state_dir, self._progress)
        self.m_loss, self.m_rate = metric("takead_learner_loss"), metric("takead_learner_samples_per_s")
        self.m_lag, self.m_version = metric("takead_learner_version_lag"), metric("takead_learner_version")
        self.gauges = LiveGauges()  # the published version is state: kept exported while the learner lives
        self.gauges.set(self.m_version, self.learner.version)

    def _progress(self, stage: str, k: int, total: int, m: dict) -> None:
        if k % 10 == 0 or k == total:
            self.m_loss.set(m["loss"], {"stage": stage})
            if "version_lag" in m:
                self.m_lag.set(m["version_lag"], {"stage": stage})

    def train_round(self, dagger_sources: DaggerSources, simpo_sources: list[str]) -> dict:
        out = super().train_round(dagger_sources, simpo_sources)
        for stage, m in out.items():
            if "samples_per_s" in m:
                self.m_rate.set(m["samples_per_s"], {"stage": stage})
        return out

    def checkpoint(self, directory: str, meta: dict) -> int:
        version = super().checkpoint(directory, meta)
        self.gauges.set(self.m_version, version)
        return version


LEARNER_RESTARTS = 2
"""How often a learner that died is started again, the calls it had answered made again on the new
one: learning is deterministic, so it reaches the same state (one that keeps dying fails the stage)."""


def start_learner(packed_ref, cfg: LearnerConfig, tensorboard: str | None = None, state_dir: str | None = None):
    """The learner actor, placed by :func:`learner_options` (the store's node; its GPU if any)."""
    opts, threads = learner_options(cfg.device)
    return ray.remote(LearnerActor).options(**opts).remote(packed_ref, cfg, tensorboard, state_dir, cfg.threads or threads)


def pretrain_remote(demo_dir: str, ckpt_dir: str, tensorboard: str, model_cfg, pretrain_cfg, policy: dict,
                    meta: dict | None = None) -> dict:
    """Imitation pre-training as a Ray task placed like the learner (driver's node, its GPU if any);
    the checkpoint (with ``meta`` in its config) is written to ``ckpt_dir`` on that node."""
    opts, threads = learner_options(pretrain_cfg.device)
    task = ray.remote(pretrain).options(max_retries=0, **opts)
    return ray.get(task.remote(demo_dir, ckpt_dir, tensorboard, model_cfg, pretrain_cfg, policy, threads, meta))


def start_control(actors: int, slots: int, state: str | None = None):
    """The named control actor on the driver's node; owned by the driver (it goes when the driver
    does), so a second collection in the same cluster is refused by name. Killed, Ray starts it
    again (its calls wait and are retried) on ``state``: the target ``takead scale`` last set."""
    try:
        return ray.remote(PoolControl).options(
            name=CONTROL_NAME, namespace=NAMESPACE, num_cpus=0, max_restarts=-1, max_task_retries=-1,
            scheduling_strategy=NodeAffinitySchedulingStrategy(driver_node(), soft=False)).remote(actors, slots, state)
    except ValueError as exc:
        raise RuntimeError(f"another collection already runs in this Ray cluster ({CONTROL_NAME} exists): {exc}") from None


def get_control():
    """The running collection's control actor (``ValueError`` naming the problem if none runs)."""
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

# -- one round's collection on Ray ------------------------------------------------------------------
FAILED_STARTS = 3
"""Rollout actors in a row that die before their first chunk (each replaced on a fresh slot) after
which a collection stops: a constructor that fails for a deterministic reason (bad weights, a bad
setting) fails every replacement too, and the round would never end."""


class CollectionError(StopError):
    """A collection that cannot go on (every rollout actor it starts dies before it drives)."""


def _cause(exc: BaseException) -> str:
    """The last line of the error an actor died of (its creation task's exception, as Ray reports it)."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    named = [line for line in lines if ("Error" in line or "Exception" in line) and ":" in line]
    return (named or lines or [type(exc).__name__])[-1][:500]


class Collection:
    """One round's pool of rollout actors: it follows the control's target, keeps one chunk in
    flight per actor, and publishes the status after every chunk, until the store holds
    ``samples`` takeover samples of the round."""

    def __init__(self, ckpt: Checkpoint, round_: int, samples: int, run_dir: Path, spec: RolloutSpec, store, control,
                 on_update: Callable[[CollectStatus], None] | None):
        self.round, self.samples, self.run_dir, self.spec = round_, samples, run_dir, spec
        self.store, self.control, self.on_update = store, control, on_update
        ray.get(store.set_latest_version.remote(ckpt.version))
        before = ray.get(store.figures.remote())["stats"].get(round_, {}).get("samples", 0)
        self.status = CollectStatus(round_, samples, before, stored=before)
        self.packed = ray.put(pack_checkpoint(ckpt)) if before < samples else None
        self.bundle = rollout_resources(spec.rollout)
        self.slots = itertools.count()  # every actor started gets a fresh slot (its own routes)
        self.generation: dict[int, int] = {}  # pool index -> actors started for it
        self.pool: dict = {}  # actor handle -> (index, name)
        self.reported: set = set()  # actors that returned a chunk
        self.pending: dict = {}  # chunk ref -> actor handle
        self.requested: int | None = None  # rollout bundles asked of the autoscaler
        self.failed_starts = 0  # actors in a row that died before their first chunk

    def launch(self, i: int) -> None:
        g = self.generation[i] = self.generation.get(i, -1) + 1
        name = f"actor-{i}" + (f".{g}" if g else "")
        a = start_rollout_actor(self.store, self.packed, name, next(self.slots), self.round, self.spec)
        self.pool[a] = (i, name)
        self.pending[a.run.remote()] = a

    def remove(self, actor, state: str) -> None:
        _, name = self.pool.pop(actor)
        self.reported.discard(actor)
        if name in self.status.actors:
            self.status.actors[name]["state"] = state
        ray.kill(actor, no_restart=True)

    def resize(self) -> int:
        """Meet the control's target (returned): start missing indices; drop surplus actors that never reported."""
        status = self.status
        target = status.pool_target = ray.get(self.control.target_actors.remote())
        if target != self.requested:
            request_rollout_resources(target, self.bundle)
            self.requested = target
        live = {i for i, _ in self.pool.values()}
        for i in range(target):
            if i not in live and status.stored < self.samples:
                self.launch(i)
        for a, (i, _) in list(self.pool.items()):
            if a not in self.reported and (i >= target or status.stored >= self.samples):
                for ref in [r for r, x in self.pending.items() if x is a]:
                    del self.pending[ref]
                self.remove(a, "retired")
        status.pending = sum(a not in self.reported for a in self.pool)
        return target

    def publish(self) -> None:
        write_status(self.run_dir, self.status)
        self.control.report.remote(self.status.to_json())
        if self.on_update:
            self.on_update(self.status)

    def run(self) -> CollectStatus:
        status = self.status
        if status.stored < self.samples:
            try:
                self.resize()
                while self.pending:
                    self.step()
                refresh(status, ray.get(self.store.figures.remote()))
                ray.get(self.store.close.remote())
            finally:
                for a in list(self.pool):
                    ray.kill(a, no_restart=True)
        status.done, status.updated, status.pending = True, time.time(), 0
        self.publish()
        return status

    def step(self) -> None:
        """Wait (at most a second) for one chunk; refresh the figures and give the actor its next one."""
        status = self.status
        ready, _ = ray.wait(list(self.pending), num_returns=1, timeout=1.0)
        if not ready:  # nobody finished a chunk this second: follow the target anyway
            self.resize()
            return
        actor = self.pending.pop(ready[0])
        i, name = self.pool[actor]
        try:
            stats = ray.get(ready[0])
        except ray.exceptions.RayActorError as exc:  # died (killed, OOM, node lost): replaced by resize()
            status.failures += 1
            started = actor in self.reported
            self.remove(actor, "failed")
            self.failed_starts = 0 if started else self.failed_starts + 1
            if self.failed_starts >= FAILED_STARTS:
                self.publish()
                raise CollectionError(f"round {self.round}: {FAILED_STARTS} rollout actors in a row died before their "
                                      f"first chunk ({name} the last); the collection stops. Cause: {_cause(exc)}") from None
            self.resize()
            return
        self.failed_starts = 0
        self.reported.add(actor)
        status.actors[name] = {**stats, "state": "running", "index": i}
        refresh(status, ray.get(self.store.figures.remote()))
        if status.stored < self.samples and i < self.resize():
            self.pending[actor.run.remote()] = actor
        else:  # surplus after a scale-down, or the round is complete: everything sent is acknowledged
            ray.get(actor.retire.remote())
            self.remove(actor, "retired")
        self.publish()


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


# -- the round loop's services on Ray --------------------------------------------------------------
class Remote:
    """A Ray actor handle whose methods answer synchronously (what the services' protocols say)."""

    def __init__(self, handle):
        self.handle = handle

    def __getattr__(self, name: str):
        method = getattr(self.handle, name)
        return lambda *args: ray.get(method.remote(*args))


class Relaunched:
    """A learner's handle whose methods answer synchronously; a learner that dies during a call is
    started again (up to :data:`LEARNER_RESTARTS` times) and every call of this handle is made again
    on it, in order (a retried round learns the same weights; a checkpoint asked after it saves
    them). Done here, not by Ray's actor restarts: those keep the constructor's object-store
    arguments alive only as long as their owner does, and warn so at every start."""

    def __init__(self, start: Callable[[], object]):
        self.start, self.handle, self.calls, self.restarts = start, start(), [], 0

    def __getattr__(self, name: str):
        def call(*args):
            self.calls.append((name, args))
            while True:
                try:
                    out = None
                    for n, a in self.calls[-1:] if not self._fresh else self.calls:
                        out = ray.get(getattr(self.handle, n).remote(*a))
                    self._fresh = False
                    return out
                except ray.exceptions.RayActorError:
                    if self.restarts >= LEARNER_RESTARTS:
                        raise
                    self.restarts += 1
                    self.handle, self._fresh = self.start(), True
        return call

    _fresh = False  # a new learner: the calls so far are made again first


class RayServices:
    """The round loop's services (:class:`learner.services.Services`) as Ray actors and tasks on a
    local instance of ``cpus`` CPUs or the cluster ``RAY_ADDRESS`` names: the named store and pool
    control on the driver's node, ``actors`` rollout actors (the control's target, ``takead
    scale``), the learner and pre-training beside the store, worker pools of Ray actors."""

    def __init__(self, cpus: int, actors: int, slots: int):
        init_ray(num_cpus=cpus)
        self.actors, self.slots = actors, slots
        self.store = self.control = None
        self.bundle: dict = {}

    def pools(self, workers: int) -> PoolFactory:
        return pools(workers)

    def pretrain(self, demo_dir, ckpt_dir, tensorboard, model, cfg, policy, meta) -> dict:
        return pretrain_remote(demo_dir, ckpt_dir, tensorboard, model, cfg, policy, meta)

    def open_store(self, root: str, schema: SampleSchema, demos: str | None, info: dict | None = None) -> Remote:
        if self.store is None:
            self.store = start_store(root, schema, demos, info=info)
        return Remote(self.store)

    def collect(self, ckpt, round_, samples, run_dir, spec, on_update) -> CollectStatus:
        if self.control is None:
            # `takead scale` resizes the pool; its target survives the control's restart (control.json)
            self.control = start_control(self.actors, self.slots, str(Path(run_dir) / CONTROL_STATE))
        self.bundle = rollout_resources(spec.rollout)
        return Collection(ckpt, round_, samples, Path(run_dir), spec, self.store, self.control, on_update).run()

    @contextmanager
    def learner(self, ckpt, cfg, tensorboard, state_dir) -> Iterator[Relaunched]:
        packed = ray.put(pack_checkpoint(ckpt))  # held here: a learner started again reads it too
        learner = Relaunched(lambda: start_learner(packed, cfg, tensorboard, state_dir))
        try:
            yield learner
            ray.get(learner.handle.close.remote())  # its gradient processes stop (killed with it otherwise: they see it go)
        finally:
            ray.kill(learner.handle)

    def close(self) -> None:
        if self.control is not None:
            request_rollout_resources(0, self.bundle)
            try:
                ray.get(self.control.target_actors.remote(), timeout=30)  # after the reports sent before it
            except Exception:  # noqa: BLE001 - closing after a failure: the control may be gone with it
                pass
            ray.kill(self.control, no_restart=True)
            self.control = None
        if self.store is not None:
            ray.kill(self.store)
            self.store = None


def collect(ckpt: Checkpoint, round_: int, samples: int, actors: int, run_dir: str, spec: RolloutSpec,
            demos: str | None = None, on_update: Callable[[CollectStatus], None] | None = None) -> CollectStatus:
    """One collection round on Ray with a store and pool control of its own (``takead collect``):
    until ``run_dir/store`` holds ``samples`` samples of ``round_`` (what an interrupted collection
    there already stored counts)."""
    if samples < 1 or actors < 1:
        raise InputError(f"samples and actors must be >= 1, got {samples}, {actors}")
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    services = RayServices(actors, actors, spec.rollout.slots)
    try:
        services.open_store(str(Path(run_dir) / "store"), rollout_schema(ckpt), demos,
                            {"perception": asdict(ckpt.observation), "rollout": asdict(spec.rollout),
                             "takeover": asdict(spec.takeover)})
        return services.collect(ckpt, round_, samples, run_dir, spec, on_update)
    finally:
        services.close()
