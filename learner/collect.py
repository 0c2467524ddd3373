"""One round of takeover collection: rollout actors drive until the store holds N new samples.

The driver submits one ``run`` chunk per actor at a time (a few hundred env steps, never a Ray
call per step), refreshes the live figures after every chunk, and writes them to
``RUN_DIR/collect-status.json`` (what ``takead status RUN_DIR`` prints).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import ray

from actors.rollout import takeover_schema
from takead.config import RolloutConfig, TakeoverConfig
from learner.system import start_rollout_actor, start_store
from takead.policy.agent import PolicyConfig
from takead.policy.checkpoint import Checkpoint, pack_checkpoint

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

    @property
    def new(self) -> int:
        return self.stored - self.stored_at_start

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
        return {"env_steps": steps, "env_steps_per_s": sum(x["steps_per_s"] for x in a), "takeovers": takeovers,
                "discarded": discarded, "samples_per_s": rate, "km": km,
                "takeovers_per_km": sum(takeovers.values()) / km if km else 0.0,
                "eta_s": max(self.target - self.stored, 0) / rate if rate > 0 else None}

    def to_json(self) -> dict:
        return {"round": self.round, "target": self.target, "stored": self.stored, "new": self.new,
                "actors": self.actors, "store": self.store, "totals": self.totals(), "started": self.started,
                "updated": self.updated, "done": self.done, "failures": self.failures}


def write_status(run_dir: str | Path, status: CollectStatus) -> None:
    path = Path(run_dir) / STATUS
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(status.to_json(), indent=1))
    os.replace(tmp, path)


def read_status(run_dir: str | Path) -> dict:
    path = Path(run_dir) / STATUS
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir}: no {STATUS} (no collection has run there)")
    return json.loads(path.read_text())


def _refresh(status: CollectStatus, store, round_: int) -> None:
    figures = ray.get(store.figures.remote())
    status.store = {k: v for k, v in figures.items() if k != "stats"}
    status.store["round"] = figures["stats"].get(round_, {})
    status.stored = status.store["round"].get("samples", 0)
    status.updated = time.time()


def collect(ckpt: Checkpoint, round_: int, samples: int, actors: int, run_dir: str, rollout: RolloutConfig,
            takeover: TakeoverConfig, policy: PolicyConfig, demos: str | None = None,
            on_update: Callable[[CollectStatus], None] | None = None, store=None) -> CollectStatus:
    """Collect until the store holds ``samples`` takeover samples of ``round_`` (what an interrupted
    collection of the round already stored counts: a resumed round is not collected twice)."""
    if samples < 1 or actors < 1:
        raise ValueError(f"samples and actors must be >= 1, got {samples}, {actors}")
    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    own_store = store is None
    store = store or start_store(str(run / "store"), takeover_schema(ckpt), demos)
    ray.get(store.set_latest_version.remote(ckpt.version))
    before = ray.get(store.figures.remote())["stats"].get(round_, {}).get("samples", 0)
    status = CollectStatus(round_, samples, before, stored=before)
    if status.stored >= samples:  # the round is complete already (a resumed run)
        status.done, status.updated = True, time.time()
        write_status(run, status)
        return status
    packed = ray.put(pack_checkpoint(ckpt))
    gen = [0] * actors

    def launch(i: int):
        return start_rollout_actor(store, packed, i, actors, round_, policy, takeover, rollout, gen[i])

    pool = {launch(i): i for i in range(actors)}
    pending = {a.run.remote(): a for a in pool}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            actor = pending.pop(ready[0])
            i = pool[actor]
            try:
                stats = ray.get(ready[0])
            except ray.exceptions.RayActorError:  # died (killed, OOM, node lost): replace it, next generation
                del pool[actor]
                status.failures += 1
                gen[i] += 1
                if status.stored < samples:
                    actor = launch(i)
                    pool[actor] = i
                    pending[actor.run.remote()] = actor
                continue
            status.actors[stats["actor"]] = stats
            _refresh(status, store, round_)
            if status.stored < samples:
                pending[actor.run.remote()] = actor
            write_status(run, status)
            if on_update:
                on_update(status)
        ray.get([a.drain.remote() for a in pool])
        _refresh(status, store, round_)
        ray.get(store.close.remote())
    finally:
        for a in pool:
            ray.kill(a)
        if own_store:  # a store of its own lives for this collection only (``takead run`` keeps one)
            ray.kill(store, no_restart=True)
    status.done, status.updated = True, time.time()
    write_status(run, status)
    if on_update:
        on_update(status)
    return status
