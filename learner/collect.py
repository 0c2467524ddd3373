"""One round of takeover collection: rollout actors drive until the store holds N samples.

The driver submits one ``run`` chunk per actor at a time (a few hundred env steps, never a Ray
call per step), refreshes the live figures after every chunk, and writes them to
``RUN_DIR/collect-status.json`` (what ``takead status RUN_DIR`` prints) and to the pool's control
actor (what ``takead status --address auto`` prints and Prometheus scrapes). The pool follows the
control's target (``takead scale --actors N``): missing actors are started, surplus ones retire
after their chunk; a failed actor is replaced.
"""

from __future__ import annotations

import itertools
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import ray

from actors.rollout import takeover_schema
from learner.roles import request_rollout_resources, rollout_resources, start_control, start_rollout_actor, start_store
from takead.config import ExpertConfig, PolicyConfig, RolloutConfig, TakeoverConfig
from takead.errors import InputError
from takead.io import write_json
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


def _refresh(status: CollectStatus, store, round_: int) -> None:
    figures = ray.get(store.figures.remote())
    status.store = {k: v for k, v in figures.items() if k != "stats"}
    status.store["round"] = figures["stats"].get(round_, {})
    status.stored = status.store["round"].get("samples", 0)
    status.updated = time.time()


class Collection:
    """One round's pool of rollout actors: it follows the control's target, keeps one chunk in
    flight per actor, and publishes the status after every chunk, until the store holds
    ``samples`` takeover samples of the round."""

    def __init__(self, ckpt: Checkpoint, round_: int, samples: int, run_dir: Path, rollout: RolloutConfig,
                 takeover: TakeoverConfig, policy: PolicyConfig, store, control,
                 on_update: Callable[[CollectStatus], None] | None, expert: ExpertConfig | None = None):
        self.round, self.samples, self.run_dir, self.expert = round_, samples, run_dir, expert
        self.rollout, self.takeover, self.policy = rollout, takeover, policy
        self.store, self.control, self.on_update = store, control, on_update
        ray.get(store.set_latest_version.remote(ckpt.version))
        before = ray.get(store.figures.remote())["stats"].get(round_, {}).get("samples", 0)
        self.status = CollectStatus(round_, samples, before, stored=before)
        self.packed = ray.put(pack_checkpoint(ckpt)) if before < samples else None
        self.bundle = rollout_resources(rollout)
        self.slots = itertools.count()  # every actor started gets a fresh slot (its own routes)
        self.generation: dict[int, int] = {}  # pool index -> actors started for it
        self.pool: dict = {}  # actor handle -> (index, name)
        self.reported: set = set()  # actors that returned a chunk
        self.pending: dict = {}  # chunk ref -> actor handle
        self.requested: int | None = None  # rollout bundles asked of the autoscaler

    def launch(self, i: int) -> None:
        g = self.generation[i] = self.generation.get(i, -1) + 1
        name = f"actor-{i}" + (f".{g}" if g else "")
        a = start_rollout_actor(self.store, self.packed, name, next(self.slots), self.round, self.policy, self.takeover,
                                self.rollout, self.expert)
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
                _refresh(status, self.store, self.round)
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
        except ray.exceptions.RayActorError:  # died (killed, OOM, node lost): replaced by resize()
            status.failures += 1
            self.remove(actor, "failed")
            self.resize()
            return
        self.reported.add(actor)
        status.actors[name] = {**stats, "state": "running", "index": i}
        _refresh(status, self.store, self.round)
        if status.stored < self.samples and i < self.resize():
            self.pending[actor.run.remote()] = actor
        else:  # surplus after a scale-down, or the round is complete: everything sent is acknowledged
            ray.get(actor.retire.remote())
            self.remove(actor, "retired")
        self.publish()


def collect(ckpt: Checkpoint, round_: int, samples: int, actors: int, run_dir: str, rollout: RolloutConfig,
            takeover: TakeoverConfig, policy: PolicyConfig, demos: str | None = None,
            on_update: Callable[[CollectStatus], None] | None = None, store=None, control=None,
            expert: ExpertConfig | None = None) -> CollectStatus:
    """Collect until the store holds ``samples`` takeover samples of ``round_`` (what an interrupted
    collection of the round already stored counts: a resumed round is not collected twice).

    ``actors`` is the pool's initial size; with ``control`` (a :class:`learner.pool.PoolControl`
    actor that outlives the round, as in ``takead run``) the size it holds wins. A store or control
    not given is started for this round and stopped after it."""
    if samples < 1 or actors < 1:
        raise InputError(f"samples and actors must be >= 1, got {samples}, {actors}")
    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    own_store, own_control = store is None, control is None
    store = store or start_store(str(run / "store"), takeover_schema(ckpt), demos)
    control = control or start_control(actors, rollout.slots)
    try:
        return Collection(ckpt, round_, samples, run, rollout, takeover, policy, store, control, on_update,
                          expert).run()
    finally:
        if own_store:  # a store of its own lives for this collection only (``takead run`` keeps one)
            ray.kill(store, no_restart=True)
        if own_control:
            request_rollout_resources(0, rollout_resources(rollout))
            ray.kill(control, no_restart=True)
