"""The round's learner as one Ray actor (started again when it dies) and imitation pre-training
as a Ray task, both placed by :func:`~takead.run.roles.placement.learner_options`."""

from __future__ import annotations

from collections.abc import Callable

import ray

from takead.config import LearnerConfig
from takead.learner.round_learner import PretrainJob, RoundLearner, pretrain
from takead.learner.round_losses import RoundLosses
from takead.learner.store_records import DaggerSources
from takead.policy.checkpoint import unpack_checkpoint
from takead.run.roles.metrics import LiveGauges, metric
from takead.run.roles.placement import learner_options


class LearnerActor(RoundLearner):
    """The round's learner as one Ray process, with its metrics: reads the store's shards (same
    node), trains, checkpoints."""

    def __init__(self, packed: dict, cfg: LearnerConfig, tensorboard: str | None, state_dir: str | None, threads: int):
        super().__init__(unpack_checkpoint(packed), cfg, threads, tensorboard, state_dir, self._progress)
        self.m_loss, self.m_rate = metric("takead_learner_loss"), metric("takead_learner_samples_per_s")
        self.m_lag, self.m_version = metric("takead_learner_version_lag"), metric("takead_learner_version")
        self.gauges = LiveGauges()  # the published version is state: kept exported while the learner lives
        self.gauges.set(self.m_version, self.learner.version)

    def _progress(self, stage: str, k: int, total: int, m: dict) -> None:
        if k % 10 == 0 or k == total:
            self.m_loss.set(m["loss"], {"stage": stage})
            if "version_lag" in m:
                self.m_lag.set(m["version_lag"], {"stage": stage})

    def train_round(self, dagger_sources: DaggerSources, simpo_sources: list[str]) -> RoundLosses:
        out = super().train_round(dagger_sources, simpo_sources)
        for stage, m in out.stages():
            if "samples_per_s" in m:
                self.m_rate.set(m["samples_per_s"], {"stage": stage})
        return out

    def checkpoint(self, directory: str, meta: dict) -> int:
        version = super().checkpoint(directory, meta)
        self.gauges.set(self.m_version, version)
        return version


LEARNER_RESTARTS = 2

"""How often a learner that died is started again, the calls it had answered made again on the new
one: learning is deterministic, so it reaches the same state (one that keeps dying fails the stage)."""


def start_learner(packed_ref, cfg: LearnerConfig, tensorboard: str | None = None, state_dir: str | None = None):
    """The learner actor, placed by :func:`learner_options` (the store's node; its GPU if any)."""
    opts, threads = learner_options(cfg.device)
    return ray.remote(LearnerActor).options(**opts).remote(packed_ref, cfg, tensorboard, state_dir, cfg.threads or threads)


def pretrain_remote(job: PretrainJob) -> dict:
    """Imitation pre-training as a Ray task placed like the learner (driver's node, its GPU if any);
    the checkpoint is written to ``job.out`` on that node."""
    opts, threads = learner_options(job.cfg.device)
    task = ray.remote(pretrain).options(max_retries=0, **opts)
    return ray.get(task.remote(job, threads))


class RelaunchingLearner:
    """A learner's handle whose methods answer synchronously; a learner that dies during a call is
    started again (up to :data:`LEARNER_RESTARTS` times) and every call of this handle is made again
    on it, in order (a retried round learns the same weights; a checkpoint asked after it saves
    them). Done here, not by Ray's actor restarts: those keep the constructor's object-store
    arguments alive only as long as their owner does, and warn so at every start."""

    def __init__(self, start: Callable[[], object]):
        self.start, self.handle, self.calls, self.restarts = start, start(), [], 0

    def __getattr__(self, name: str):
        def call(*args):
            self.calls.append((name, args))
            while True:
                try:
                    out = None
                    for n, a in self.calls[-1:] if not self._fresh else self.calls:
                        out = ray.get(getattr(self.handle, n).remote(*a))
                    self._fresh = False
                    return out
                except ray.exceptions.RayActorError:
                    if self.restarts >= LEARNER_RESTARTS:
                        raise
                    self.restarts += 1
                    self.handle, self._fresh = self.start(), True
        return call

    _fresh = False  # a new learner: the calls so far are made again first
