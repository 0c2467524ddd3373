"""The round loop's services, behind small protocols, and their composition in one process.

:class:`takead.run.loop.RoundLoop` asks a :class:`Services` for everything that is not bookkeeping:
worker pools (evaluation, demonstrations), pre-training, the replay store, one round's
collection and one round's learner. Two compositions implement it:

* :class:`LocalServices` (here): the plain classes in this process — the store a
  :class:`~takead.learner.store.ReplayStore`, rollout workers driving in turn, the learner a
  :class:`RoundLearner`; ``takead run --local``, and the loop's tests;
* :class:`takead.run.roles.ray_services.RayServices`: the same classes as Ray actors and tasks (the only place that
  calls ``ray.get/put/remote/kill``).

Both give the same files: a round's checkpoint depends on the stored data, the config and the seed,
not on where the learner ran (the learner is deterministic:
``tests/test_collect.py::test_the_learner_in_this_process_and_on_ray_give_identical_weights``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from typing import Protocol

from takead.actors.demo import collect_demos
from takead.actors.rollout import RolloutSpec
from takead.config import DemoConfig, ExpertConfig, LearnerConfig
from takead.data import SampleSchema
from takead.evaluate import evaluate_to_file
from takead.learner.round_learner import PretrainJob, RoundLearner, learner_threads, pretrain
from takead.learner.round_losses import RoundLosses
from takead.learner.store import ReplayStore
from takead.learner.store_records import DaggerSources, StoreFigures
from takead.metrics import EvaluationSummary
from takead.policy import checkpoint_policy
from takead.policy.checkpoint import Checkpoint
from takead.run.collection import LocalCollection
from takead.run.status import CollectStatus
from takead.scenarios import RouteSpec
from takead.workers import PoolFactory, local_pool


class StoreService(Protocol):
    """The replay store as the loop uses it (:class:`takead.learner.store.ReplayStore`'s methods)."""

    def figures(self) -> StoreFigures: ...
    def dagger_sources(self, round_: int) -> DaggerSources: ...
    def simpo_sources(self, round_: int) -> list[str]: ...
    def adopt(self, source: str, round_: int) -> int: ...
    def close(self) -> None: ...


class LearnerService(Protocol):
    """One round's learner (:class:`RoundLearner`)."""

    def train_round(self, dagger_sources: DaggerSources, simpo_sources: list[str]) -> RoundLosses: ...
    def checkpoint(self, directory: str, meta: dict) -> int: ...


class Services(Protocol):
    def pools(self, workers: int) -> PoolFactory:
        """The pool factory for ``workers`` workers (evaluation routes, demonstrations)."""

    def demos(self, out: str, cfg: DemoConfig, workers: int, expert: ExpertConfig) -> None:
        """Expert demonstrations into ``out`` until it holds ``cfg.samples`` samples."""

    def evaluate(self, checkpoint: str, specs: list[RouteSpec], path: Path, workers: int, split: str) -> EvaluationSummary:
        """Drive ``checkpoint`` on ``specs`` (routes of ``split``); the report (``takead eval``'s JSON)
        is written to ``path``, its summary returned."""

    def pretrain(self, job: PretrainJob) -> None:
        """Imitation pre-training into the round-0 checkpoint ``job.out`` (its report is in that
        checkpoint's meta)."""

    def open_store(self, root: str, schema: SampleSchema, demos: str | None, info: dict | None = None) -> StoreService:
        """The run's replay store (started once, closed by :meth:`close`); ``info``: what made its
        data (perception, config), in every shard's metadata record."""

    def collect(self, ckpt: Checkpoint, round_: int, samples: int, run_dir: str, spec: RolloutSpec,
                on_update: Callable[[CollectStatus], None] | None) -> CollectStatus:
        """Drive ``ckpt`` until the open store holds ``samples`` samples of ``round_``."""

    def learner(self, ckpt: Checkpoint, cfg: LearnerConfig, tensorboard: str | None,
                state_dir: str | None) -> AbstractContextManager[LearnerService]:
        """A context holding one round's learner from ``ckpt`` (its state from ``state_dir``)."""

    def close(self) -> None:
        """Stop what the services started (the store, the pool's control)."""


class SimulatorWork:
    """Demonstrations and evaluations on the services' own worker pools (:meth:`pools`): the same
    in this process and on Ray."""

    def pools(self, workers: int) -> PoolFactory:
        raise NotImplementedError

    def demos(self, out: str, cfg: DemoConfig, workers: int, expert: ExpertConfig) -> None:
        collect_demos(out, cfg, workers, expert=expert, pools=self.pools(workers))

    def evaluate(self, checkpoint: str, specs: list[RouteSpec], path: Path, workers: int, split: str) -> EvaluationSummary:
        doc = evaluate_to_file(checkpoint_policy(checkpoint), specs, path, workers, self.pools(workers), {"split": split})
        return EvaluationSummary.from_report(doc)


class LocalServices(SimulatorWork):
    """Every service in this process: ``actors`` rollout workers drive in turn, one chunk each."""

    def __init__(self, actors: int = 1):
        self.actors = actors
        self.store: ReplayStore | None = None

    def pools(self, workers: int) -> PoolFactory:
        return local_pool

    def pretrain(self, job: PretrainJob) -> None:
        pretrain(job, os.cpu_count() or 1)

    def open_store(self, root: str, schema: SampleSchema, demos: str | None, info: dict | None = None) -> ReplayStore:
        if self.store is None:
            self.store = ReplayStore(root, schema, demos, info=info)
        return self.store

    def collect(self, ckpt, round_, samples, run_dir, spec, on_update) -> CollectStatus:
        return LocalCollection(ckpt, round_, samples, Path(run_dir), spec, self.store, self.actors, on_update).run()

    @contextmanager
    def learner(self, ckpt, cfg, tensorboard, state_dir) -> Iterator[RoundLearner]:
        learner = RoundLearner(ckpt, cfg, learner_threads(cfg), tensorboard, state_dir)
        try:
            yield learner
        finally:
            learner.close()

    def close(self) -> None:
        if self.store is not None:
            self.store.close()
