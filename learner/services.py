"""The round loop's services, behind small protocols, and their composition in one process.

:class:`learner.loop.RoundLoop` asks a :class:`Services` for everything that is not bookkeeping:
worker pools (evaluation, demonstrations), pre-training, the replay store, one round's
collection and one round's learner. Two compositions implement it:

* :class:`LocalServices` (here): the plain classes in this process — the store a
  :class:`~learner.store.ReplayStore`, rollout workers driving in turn, the learner a
  :class:`RoundLearner`; ``takead run --local``, and the loop's tests;
* :class:`learner.roles.RayServices`: the same classes as Ray actors and tasks (the only place that
  calls ``ray.get/put/remote/kill``).

Both give the same files: a round's checkpoint depends on the stored data, the config and the seed,
not on where the learner ran (the learner is deterministic:
``tests/test_collect.py::test_the_learner_in_this_process_and_on_ray_give_identical_weights``).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from functools import partial
from pathlib import Path
from typing import Protocol

import torch
from torch.utils.tensorboard import SummaryWriter

from actors.rollout import RolloutSpec
from learner.collect import LocalCollection
from learner.learner import Learner
from learner.status import CollectStatus
from learner.store import DaggerSources, ReplayStore
from takead.config import LearnerConfig, ModelConfig, PretrainConfig
from takead.data import SampleSchema
from takead.policy.checkpoint import Checkpoint
from takead.policy.parallel import layout
from takead.policy.train import pretrain_checkpoint, resolve_device
from takead.progress import progress_lines
from takead.workers import PoolFactory, local_pool


class Store(Protocol):
    """The replay store as the loop uses it (:class:`learner.store.ReplayStore`'s methods)."""

    def figures(self) -> dict: ...
    def dagger_sources(self, round_: int) -> DaggerSources: ...
    def simpo_sources(self, round_: int) -> list[str]: ...
    def adopt(self, source: str, round_: int) -> int: ...
    def close(self) -> None: ...


class Trainer(Protocol):
    """One round's learner (:class:`RoundLearner`)."""

    def train_round(self, dagger_sources: DaggerSources, simpo_sources: list[str]) -> dict: ...
    def checkpoint(self, directory: str, meta: dict) -> int: ...


class Services(Protocol):
    def pools(self, workers: int) -> PoolFactory:
        """The pool factory for ``workers`` workers (evaluation routes, demonstrations)."""

    def pretrain(self, demo_dir: str, ckpt_dir: str, tensorboard: str, model: ModelConfig, cfg: PretrainConfig,
                 policy: dict, meta: dict) -> dict:
        """Imitation pre-training into the round-0 checkpoint ``ckpt_dir``; its report."""

    def open_store(self, root: str, schema: SampleSchema, demos: str | None, info: dict | None = None) -> Store:
        """The run's replay store (started once, closed by :meth:`close`); ``info``: what made its
        data (perception, config), in every shard's metadata record."""

    def collect(self, ckpt: Checkpoint, round_: int, samples: int, run_dir: str, spec: RolloutSpec,
                on_update: Callable[[CollectStatus], None] | None) -> CollectStatus:
        """Drive ``ckpt`` until the open store holds ``samples`` samples of ``round_``."""

    def learner(self, ckpt: Checkpoint, cfg: LearnerConfig, tensorboard: str | None,
                state_dir: str | None) -> AbstractContextManager[Trainer]:
        """A context holding one round's learner from ``ckpt`` (its state from ``state_dir``)."""

    def close(self) -> None:
        """Stop what the services started (the store, the pool's control)."""


def learner_threads(cfg: LearnerConfig) -> int:
    """Torch threads of a learner in this process: ``cfg.threads``, else one per CPU."""
    return cfg.threads or os.cpu_count() or 1


class RoundLearner:
    """A :class:`~learner.learner.Learner` set up as every round's is: ``threads`` torch threads
    (or that many processes of one thread each: ``learner.processes``),
    deterministic algorithms (with the fixed sample order: bit-reproducible), TensorBoard if asked,
    the optimiser/RNG state of ``state_dir`` if given; it checkpoints with ``ckpt``'s observation
    and driving configs."""

    def __init__(self, ckpt: Checkpoint, cfg: LearnerConfig, threads: int, tensorboard: str | None = None,
                 state_dir: str | None = None, progress: Callable | None = None):
        self.processes, self.threads = layout(cfg.processes, threads, resolve_device(cfg.device))
        torch.set_num_threads(self.threads)
        torch.use_deterministic_algorithms(True)
        self.ckpt, self.progress = ckpt, progress
        self.writer = None
        if tensorboard:
            self.writer = SummaryWriter(tensorboard)
        self.learner = Learner(ckpt, cfg, self.writer, self.processes)
        if state_dir:
            self.learner.load_state(state_dir)

    def train_round(self, dagger_sources: DaggerSources, simpo_sources: list[str]) -> dict:
        out = self.learner.train_round(dagger_sources, simpo_sources, self.progress)
        for m in out.values():
            if "samples_per_s" in m:
                m["threads"], m["processes"] = self.threads, self.processes
        return out

    def checkpoint(self, directory: str, meta: dict) -> int:
        """Publish the next version and save it (weights + optimiser/RNG state) to ``directory``."""
        return self.learner.checkpoint(directory, self.ckpt.observation, self.ckpt.policy, meta)

    def close(self) -> None:
        self.learner.close()
        if self.writer is not None:
            self.writer.close()


def pretrain(demo_dir: str, ckpt_dir: str, tensorboard: str, model: ModelConfig, cfg: PretrainConfig, policy: dict,
             threads: int, meta: dict | None) -> dict:
    """Imitation pre-training with ``threads`` torch threads (the round-0 checkpoint ``ckpt_dir``)."""

    torch.set_num_threads(threads)
    log = partial(print, file=sys.stderr, flush=True)  # progress on stderr, as every stage's (results: stdout)
    return pretrain_checkpoint(demo_dir, ckpt_dir, model, cfg, policy, tensorboard, progress_lines(log), log=log,
                               meta=meta)


class LocalServices:
    """Every service in this process: ``actors`` rollout workers drive in turn, one chunk each."""

    def __init__(self, actors: int = 1):
        self.actors = actors
        self.store: ReplayStore | None = None

    def pools(self, workers: int) -> PoolFactory:
        return local_pool

    def pretrain(self, demo_dir, ckpt_dir, tensorboard, model, cfg, policy, meta) -> dict:
        return pretrain(demo_dir, ckpt_dir, tensorboard, model, cfg, policy, os.cpu_count() or 1, meta)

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
