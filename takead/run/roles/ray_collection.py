"""One round's collection on Ray: a pool of rollout actors that follows the control's target,
replaces actors that die, and publishes the status after every chunk."""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from pathlib import Path

import ray

from takead.actors.rollout import RolloutSpec
from takead.errors import StopError, cause_line
from takead.policy.checkpoint import Checkpoint, pack_checkpoint
from takead.run.roles.control_actor import request_rollout_resources
from takead.run.roles.rollout_actor import rollout_resources, start_rollout_actor
from takead.run.status import CollectStatus, publish, refresh

FAILED_STARTS = 3

"""Rollout actors in a row that die before their first chunk (each replaced on a fresh slot) after
which a collection stops: a constructor that fails for a deterministic reason (bad weights, a bad
setting) fails every replacement too, and the round would never end."""


class CollectionError(StopError):
    """A collection that cannot go on (every rollout actor it starts dies before it drives)."""


class RayCollection:
    """One round's pool of rollout actors: it follows the control's target, keeps one chunk in
    flight per actor, and publishes the status after every chunk, until the store holds
    ``samples`` takeover samples of the round."""

    def __init__(self, ckpt: Checkpoint, round_: int, samples: int, run_dir: Path, spec: RolloutSpec, store, control,
                 on_update: Callable[[CollectStatus], None] | None):
        self.round, self.samples, self.run_dir, self.spec = round_, samples, run_dir, spec
        self.store, self.control, self.on_update = store, control, on_update
        ray.get(store.set_latest_version.remote(ckpt.version))
        before = ray.get(store.figures.remote()).samples(round_)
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
        self.control.report.remote(self.status.to_json())  # what `takead status --address` asks the cluster
        publish(self.run_dir, self.status, self.on_update)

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
                                      f"first chunk ({name} the last); the collection stops. Cause: {cause_line(exc)}") from None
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
