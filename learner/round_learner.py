"""One round's learner as every round sets it up, and imitation pre-training: what the run
system's services start (in this process, or as Ray actors and tasks)."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import torch
from torch.utils.tensorboard import SummaryWriter

from takead.config import LearnerConfig, ModelConfig, PretrainConfig
from takead.learner.learning import Learner
from takead.learner.round_losses import RoundLosses
from takead.learner.store_records import DaggerSources
from takead.policy.checkpoint import Checkpoint
from takead.policy.parallel import layout
from takead.policy.train import pretrain_checkpoint, resolve_device
from takead.progress import progress_lines


def learner_threads(cfg: LearnerConfig) -> int:
    """Torch threads of a learner in this process: ``cfg.threads``, else one per CPU."""
    return cfg.threads or os.cpu_count() or 1


class RoundLearner:
    """A :class:`~takead.learner.learning.Learner` set up as every round's is: ``threads`` torch threads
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

    def train_round(self, dagger_sources: DaggerSources, simpo_sources: list[str]) -> RoundLosses:
        return self.learner.train_round(dagger_sources, simpo_sources, self.progress).ran(self.threads, self.processes)

    def checkpoint(self, directory: str, meta: dict) -> int:
        """Publish the next version and save it (weights + optimiser/RNG state) to ``directory``."""
        return self.learner.checkpoint(directory, self.ckpt.observation, self.ckpt.policy, meta)

    def close(self) -> None:
        self.learner.close()
        if self.writer is not None:
            self.writer.close()


@dataclass(frozen=True)
class PretrainJob:
    """One imitation pre-training: what it learns from, what it writes, how (the round-0 checkpoint)."""

    demos: str
    """The demonstration directory."""
    out: str
    """The checkpoint directory it writes."""
    model: ModelConfig
    cfg: PretrainConfig
    policy: dict
    """The checkpoint's driving config (:class:`takead.config.PolicyConfig`'s fields)."""
    tensorboard: str | None = None
    meta: dict | None = None
    """Stored in the checkpoint's config beside the report (provenance)."""


def pretrain(job: PretrainJob, threads: int) -> dict:
    """Imitation pre-training with ``threads`` torch threads; the report (also in the checkpoint)."""
    torch.set_num_threads(threads)
    log = partial(print, file=sys.stderr, flush=True)  # progress on stderr, as every stage's (results: stdout)
    return pretrain_checkpoint(job.demos, job.out, job.model, job.cfg, job.policy, job.tensorboard, progress_lines(log),
                               log=log, meta=job.meta)
