"""One round of collection: rollout workers drive until the store holds N samples of the round.

Its live figures are a :class:`CollectStatus`, refreshed after every chunk (a few hundred env
steps) and written to ``RUN_DIR/collect-status.json`` (what ``takead status RUN_DIR`` prints).
:class:`LocalCollection` drives the workers in turn in this process;
:class:`learner.roles.Collection` drives Ray actors side by side, following the pool's control
(``takead scale``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from actors.rollout import RolloutSpec, RolloutStats, RolloutWorker, slot_routes
from takead.errors import InputError
from takead.io import write_json
from takead.policy.checkpoint import Checkpoint

STATUS = "collect-status.json"


@dataclass
class CollectStatus:
    round: int
    target: int
    stored_at_start: int
    stored: int = 0
    actors: dict[str, dict] = field(default_factory=dict)
    store: dict = field(default_factory=dict)
    started: float = field(default_factory=time.time)
    updated: float = 0.0
    done: bool = False
    failures: int = 0  # rollout actors that died and were replaced
    pool_target: int = 0  # rollout actors asked for
    pending: int = 0  # started but not yet reporting (being scheduled, or building envs)

    @property
    def new(self) -> int:
        return self.stored - self.stored_at_start

    def running(self) -> list[dict]:
        return [x for x in self.actors.values() if x.get("state", "running") == "running"]

    def totals(self) -> dict:
        a = list(self.actors.values())
        steps = sum(x["env_steps"] for x in a)
        takeovers: dict[str, int] = {}
        discarded: dict[str, int] = {}
        for x in a:
            for k, v in x["takeovers"].items():
                takeovers[k] = takeovers.get(k, 0) + v
            for k, v in x["discarded"].items():
                discarded[k] = discarded.get(k, 0) + v
        elapsed = max((self.updated or time.time()) - self.started, 1e-9)
        rate = self.new / elapsed
        km = sum(x["km"] for x in a)
        labels = self.store.get("round", {}).get("expert_labels", 0)  # the round's, wherever they sit
        return {"env_steps": steps, "env_steps_per_s": sum(x["steps_per_s"] for x in self.running()),
                "mean_env_steps_per_s": steps / elapsed, "actors_running": len(self.running()), "takeovers": takeovers,
                "discarded": discarded, "samples_per_s": rate, "km": km,
                "takeovers_per_km": sum(takeovers.values()) / km if km else 0.0,
                "expert_labels": labels, "expert_labels_per_km": labels / km if km else 0.0,
                "eta_s": max(self.target - self.stored, 0) / rate if rate > 0 else None}

    def to_json(self) -> dict:
        return {"round": self.round, "target": self.target, "stored": self.stored, "new": self.new,
                "pool": {"target": self.pool_target, "running": len(self.running()), "pending": self.pending},
                "actors": self.actors, "store": self.store, "totals": self.totals(), "started": self.started,
                "updated": self.updated, "done": self.done, "failures": self.failures}


def write_status(run_dir: str | Path, status: CollectStatus) -> None:
    write_json(Path(run_dir) / STATUS, status.to_json())


def read_status(run_dir: str | Path) -> dict:
    path = Path(run_dir) / STATUS
    if not path.is_file():
        raise InputError(f"{run_dir}: no {STATUS} (no collection has run there)")
    return json.loads(path.read_text())


def refresh(status: CollectStatus, figures: dict) -> None:
    """Take the store's ``figures`` (:meth:`learner.store.ReplayStore.figures`) into ``status``."""
    status.store = {k: v for k, v in figures.items() if k != "stats"}
    status.store["round"] = figures["stats"].get(status.round, {})
    status.stored = status.store["round"].get("samples", 0)
    status.updated = time.time()


def actor_figures(stats: RolloutStats, index: int, inflight: int = 0, sink_waits: int = 0) -> dict:
    """One actor's line of :attr:`CollectStatus.actors` after a chunk."""
    return {**asdict(stats), "steps_per_s": stats.steps_per_s, "inflight": inflight, "sink_waits": sink_waits,
            "state": "running", "index": index}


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
        before = store.figures()["stats"].get(round_, {}).get("samples", 0)
        self.status = CollectStatus(round_, samples, before, stored=before, pool_target=actors)

    def publish(self) -> None:
        write_status(self.run_dir, self.status)
        if self.on_update:
            self.on_update(self.status)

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
