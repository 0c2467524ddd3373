"""One round of collection: rollout workers drive until the store holds N samples of the round.

Its live figures are a :class:`takead.run.status.CollectStatus`, refreshed after every chunk (a few hundred env
steps) and written to ``RUN_DIR/collect-status.json`` (what ``takead status RUN_DIR`` prints).
:class:`LocalCollection` drives the workers in turn in this process;
:class:`takead.run.roles.ray_collection.RayCollection` drives Ray actors side by side, following the pool's control
(``takead scale``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from takead.actors.rollout import RolloutSpec, RolloutWorker, slot_routes
from takead.errors import InputError
from takead.policy.checkpoint import Checkpoint
from takead.run.status import CollectStatus, actor_figures, publish, refresh


class LocalCollection:
    """One round's collection in this process: ``actors`` workers (slots 0..actors-1, the routes
    Ray's first actors would drive) each drive one chunk in turn, their segments written straight
    to ``store``, until it holds ``samples`` samples of the round."""

    def __init__(self, ckpt: Checkpoint, round_: int, samples: int, run_dir: Path, spec: RolloutSpec, store,
                 actors: int, on_update: Callable[[CollectStatus], None] | None = None):
        if store is None:
            raise InputError("a collection needs the run's replay store open (Services.open_store)")
        self.ckpt, self.spec, self.store, self.actors = ckpt, spec, store, actors
        self.samples, self.run_dir, self.on_update = samples, run_dir, on_update
        before = store.figures().samples(round_)
        self.status = CollectStatus(round_, samples, before, stored=before, pool_target=actors)

    def publish(self) -> None:
        publish(self.run_dir, self.status, self.on_update)

    def run(self) -> CollectStatus:
        status, r = self.status, self.status.round
        if status.stored < self.samples:
            workers = [RolloutWorker(f"actor-{i}", self.ckpt, self.spec, r, slot_routes(i, r, self.spec.rollout),
                                     self.store.add) for i in range(self.actors)]
            try:
                while status.stored < self.samples:
                    for i, w in enumerate(workers):
                        status.actors[w.actor] = actor_figures(w.run(), i)
                        refresh(status, self.store.figures())
                        self.publish()
                        if status.stored >= self.samples:
                            break
            finally:
                for w in workers:
                    w.close()
            for a in status.actors.values():
                a["state"] = "retired"
            self.store.close()
        status.done, status.updated = True, time.time()
        self.publish()
        return status
