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
from takead.config import RolloutConfig, TakeoverConfig
from takead.errors import InputError
from takead.io import write_json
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
        return {"env_steps": steps, "env_steps_per_s": sum(x["steps_per_s"] for x in self.running()),
                "mean_env_steps_per_s": steps / elapsed, "actors_running": len(self.running()), "takeovers": takeovers,
                "discarded": discarded, "samples_per_s": rate, "km": km,
                "takeovers_per_km": sum(takeovers.values()) / km if km else 0.0,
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


def collect(ckpt: Checkpoint, round_: int, samples: int, actors: int, run_dir: str, rollout: RolloutConfig,
            takeover: TakeoverConfig, policy: PolicyConfig, demos: str | None = None,
            on_update: Callable[[CollectStatus], None] | None = None, store=None, control=None) -> CollectStatus:
    """Collect until the store holds ``samples`` takeover samples of ``round_`` (what an interrupted
    collection of the round already stored counts: a resumed round is not collected twice).

    ``actors`` is the pool's initial size; with ``control`` (a :class:`learner.pool.PoolControl`
    that outlives the round, as in ``takead run``) the size it holds wins."""
    if samples < 1 or actors < 1:
        raise InputError(f"samples and actors must be >= 1, got {samples}, {actors}")
    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    own_store, own_control = store is None, control is None
    store = store or start_store(str(run / "store"), takeover_schema(ckpt), demos)
    control = control or start_control(actors, rollout.slots)
    ray.get(store.set_latest_version.remote(ckpt.version))
    before = ray.get(store.figures.remote())["stats"].get(round_, {}).get("samples", 0)
    status = CollectStatus(round_, samples, before, stored=before)
    if status.stored >= samples:  # the round is complete already (a resumed run)
        status.done, status.updated = True, time.time()
        write_status(run, status)
        return status
    packed = ray.put(pack_checkpoint(ckpt))
    bundle = rollout_resources(rollout)
    slots = itertools.count()
    generation: dict[int, int] = {}
    pool: dict = {}  # actor handle -> (index, name)
    reported: set = set()  # actors that returned a chunk
    pending: dict = {}  # chunk ref -> actor handle
    requested = None

    def launch(i: int) -> None:
        g = generation[i] = generation.get(i, -1) + 1
        name = f"actor-{i}" + (f".{g}" if g else "")
        a = start_rollout_actor(store, packed, name, next(slots), round_, policy, takeover, rollout)
        pool[a] = (i, name)
        pending[a.run.remote()] = a

    def remove(actor, state: str) -> None:
        _, name = pool.pop(actor)
        reported.discard(actor)
        if name in status.actors:
            status.actors[name]["state"] = state
        ray.kill(actor, no_restart=True)

    def resize() -> int:
        """Meet the control's target (returned): start missing indices; drop surplus actors that never reported."""
        nonlocal requested
        target = status.pool_target = ray.get(control.target_actors.remote())
        if target != requested:
            request_rollout_resources(target, bundle)
            requested = target
        live = {i for i, _ in pool.values()}
        for i in range(target):
            if i not in live and status.stored < samples:
                launch(i)
        for a, (i, _) in list(pool.items()):
            if a not in reported and (i >= target or status.stored >= samples):
                for ref in [r for r, x in pending.items() if x is a]:
                    del pending[ref]
                remove(a, "retired")
        status.pending = sum(a not in reported for a in pool)
        return target

    def publish() -> None:
        write_status(run, status)
        control.report.remote(status.to_json())
        if on_update:
            on_update(status)

    try:
        resize()
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            if not ready:  # nobody finished a chunk this second: follow the target anyway
                resize()
                continue
            actor = pending.pop(ready[0])
            i, name = pool[actor]
            try:
                stats = ray.get(ready[0])
            except ray.exceptions.RayActorError:  # died (killed, OOM, node lost): replaced by resize()
                status.failures += 1
                remove(actor, "failed")
                resize()
                continue
            reported.add(actor)
            status.actors[name] = {**stats, "state": "running", "index": i}
            _refresh(status, store, round_)
            if status.stored < samples and i < resize():
                pending[actor.run.remote()] = actor
            else:  # surplus after a scale-down, or the round is complete: everything sent is acknowledged
                ray.get(actor.retire.remote())
                remove(actor, "retired")
            publish()
        _refresh(status, store, round_)
        ray.get(store.close.remote())
    finally:
        for a in list(pool):
            ray.kill(a, no_restart=True)
        if own_store:  # a store of its own lives for this collection only (``takead run`` keeps one)
            ray.kill(store, no_restart=True)
        if own_control:
            request_rollout_resources(0, bundle)
    status.done, status.updated, status.pending = True, time.time(), 0
    publish()
    if own_control:
        ray.kill(control, no_restart=True)
    return status
