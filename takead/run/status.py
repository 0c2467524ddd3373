"""A collection round's figures as they change: :class:`CollectStatus` (what ``takead status``,
the dashboard and the round loop read), kept in ``RUN/collect-status.json``. Nothing here imports
the simulator or torch: reading a run's status is cheap."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from takead.errors import InputError
from takead.io import write_json
from takead.learner.store_records import StoreFigures
from takead.run.directory import RunDir

if TYPE_CHECKING:  # only the annotation: the status is read where no actor runs
    from takead.actors.rollout import RolloutStats

STATUS = RunDir.STATUS  # the run directory names its files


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


def publish(run_dir: str | Path, status: CollectStatus, on_update: Callable[[CollectStatus], None] | None) -> None:
    """A collection's status after a chunk: written for ``takead status``, then handed to the
    caller's callback (a progress bar; a test's injected failure)."""
    write_status(run_dir, status)
    if on_update:
        on_update(status)


def read_status(run_dir: str | Path) -> dict:
    path = Path(run_dir) / STATUS
    if not path.is_file():
        raise InputError(f"{run_dir}: no {STATUS} (no collection has run there)")
    return json.loads(path.read_text())


def refresh(status: CollectStatus, figures: StoreFigures) -> None:
    """Take the store's ``figures`` into ``status`` (its round's stats, the write latency)."""
    status.store = {"write_p50_ms": figures.write_p50_ms, "write_max_ms": figures.write_max_ms,
                    "recovered": figures.recovered, "round": figures.round(status.round)}
    status.stored = figures.samples(status.round)
    status.updated = time.time()


def actor_figures(stats: RolloutStats, index: int, inflight: int = 0, sink_waits: int = 0) -> dict:
    """One actor's line of :attr:`CollectStatus.actors` after a chunk."""
    return {**asdict(stats), "steps_per_s": stats.steps_per_s, "inflight": inflight, "sink_waits": sink_waits,
            "state": "running", "index": index}


@dataclass(frozen=True)
class CollectionRecord:
    """What one round's collection gathered (its ``collect.json``), as the round's results record it."""

    takeover_samples: int
    """Samples the store holds of the round."""
    takeovers: dict[str, int]
    """Takeovers started, by trigger."""
    takeovers_per_km: float
    """Of the collection's own routes (they differ each round: the probe routes compare rounds)."""
    discarded: dict[str, int]
    env_steps_per_s: float | None
    km: float | None
    expert_labels: int
    """Every label the round's learning used, wherever it sits (takeover, pre-trigger, policy)."""
    labels: dict | None
    """``expert_labels`` by kind (None for a collection from before the store counted them)."""

    @classmethod
    def from_json(cls, doc: dict) -> CollectionRecord:
        """From a ``collect.json`` (:meth:`CollectStatus.to_json`); one written before a field
        existed reads it as unknown (None) or, for the labels, as what the store held then."""
        totals, stored = doc["totals"], (doc.get("store") or {}).get("round", {})
        return cls(doc["stored"], totals["takeovers"], totals["takeovers_per_km"], totals["discarded"],
                   totals.get("mean_env_steps_per_s"), totals.get("km"),
                   stored.get("expert_labels", doc["stored"] + stored.get("policy_samples", 0)), stored.get("labels"))

    def round_fields(self) -> dict:
        """The fields of the round's results record (``progress.json``) this collection gives."""
        return {"takeover_samples": self.takeover_samples, "takeovers": self.takeovers,
                "collection_takeovers_per_km": self.takeovers_per_km, "discarded": self.discarded,
                "collection_env_steps_per_s": self.env_steps_per_s, "collection_km": self.km,
                "expert_labels": self.expert_labels, "labels": self.labels}
