"""Services that do no work: the round loop's logic (stages, resume, the round it chooses, what it
records) tested in well under a second, without the simulator or training (Acme's ``fakes.py``).

:class:`FakeServices` implements :class:`takead.run.services.Services` with small deterministic
records: demonstrations are a file, pre-training and every learner round write a tiny untrained
checkpoint of the next version, a collection adds ``samples`` to a store kept as one JSON file (so
what a crashed collection stored survives into the resumed run, as the real store's does), and an
evaluation scores each route from the checkpoint's version by :attr:`FakeServices.score`. Every
call is appended to :attr:`FakeServices.calls` (``(service, round or path)``) for tests to read.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from takead.actors.rollout import RolloutStats
from takead.config import DemoConfig, ExpertConfig, ModelConfig, ObservationConfig
from takead.evaluate import report
from takead.io import round_name, write_json
from takead.learner.round_learner import PretrainJob
from takead.learner.round_losses import RoundLosses
from takead.learner.store_records import DaggerSources, StoreFigures
from takead.metrics import EvaluationSummary, RouteLog
from takead.policy.checkpoint import Checkpoint, read_config, save_checkpoint
from takead.run.status import CollectStatus, actor_figures, publish
from takead.scenarios import SCENARIOS, RouteSpec
from takead.workers import PoolFactory, local_pool

TINY = ModelConfig(d_model=8, heads=2, encoder_layers=1, ffn=8, modes=2, vocab_size=4)
STORE_FILE = "fake-store.json"
CHUNKS = 4
"""A collection reaches its target in this many updates (``on_update`` sees it part-way)."""


def tiny_checkpoint(directory: str | Path, version: int, meta: dict | None = None) -> None:
    """An untrained checkpoint of :data:`TINY` size, version ``version``, written to ``directory``."""
    import torch

    from takead.policy.model import DrivingModel

    torch.manual_seed(version)
    vocab = torch.zeros(TINY.vocab_size, TINY.plan_points, 2)
    save_checkpoint(directory, Checkpoint(DrivingModel(TINY, vocab), ObservationConfig(), version=version,
                                          meta=meta or {}))


def default_score(version: int, spec: RouteSpec) -> float:
    """A route's score under :class:`FakeServices` by default: rising with the version, 0-100."""
    return float(min(100.0, 40.0 + 10.0 * version + spec.seed % 7))


class FakeStore:
    """The replay store's figures, kept in ``root/fake-store.json``: samples per round."""

    def __init__(self, root: str):
        self.path = Path(root) / STORE_FILE
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.samples: dict[int, int] = ({int(k): v for k, v in json.loads(self.path.read_text()).items()}
                                        if self.path.is_file() else {})

    def add(self, round_: int, n: int) -> None:
        self.samples[round_] = self.samples.get(round_, 0) + n
        write_json(self.path, self.samples)

    def figures(self) -> StoreFigures:
        return StoreFigures({r: {"samples": n, "segments": n // 10, "expert_labels": n,
                                 "labels": {"takeover": n, "pre": 0, "policy": 0}} for r, n in self.samples.items()})

    def dagger_sources(self, round_: int) -> DaggerSources:
        return DaggerSources([], [round_name(r) for r in sorted(self.samples) if r <= round_])

    def simpo_sources(self, round_: int) -> list[str]:
        return [round_name(round_)] if round_ in self.samples else []

    def adopt(self, source: str, round_: int) -> int:
        n = FakeStore(source).samples.get(round_, 0)
        self.add(round_, n)
        return n

    def close(self) -> None:
        pass


class FakeLearner:
    """One round's learner: reports the data it was given, checkpoints the next version."""

    def __init__(self, services: FakeServices, ckpt: Checkpoint, state_dir: str | None):
        self.services, self.ckpt, self.state_dir = services, ckpt, state_dir

    def train_round(self, dagger_sources: DaggerSources, simpo_sources: list[str]) -> RoundLosses:
        self.services.calls.append(("train_round", self.ckpt.version + 1))
        if self.services.fail_learning:
            raise RuntimeError("injected learner failure")
        return RoundLosses(dagger={"samples": float(len(dagger_sources.rollouts)), "loss": 1.0 / (self.ckpt.version + 2)},
                           simpo={"samples": float(len(simpo_sources)), "loss": 0.5})

    def checkpoint(self, directory: str, meta: dict) -> int:
        version = self.ckpt.version + 1
        tiny_checkpoint(directory, version, meta)
        write_json(Path(directory) / "learner.json", {"version": version, "state_from": self.state_dir})
        return version


class FakeServices:
    """Every service of the round loop, instant and deterministic (see the module's docstring).

    ``score(version, spec)``: a route's score for a checkpoint of that version (the run's round);
    ``fail_learning``: every learner round raises (a stage that fails)."""

    def __init__(self, score: Callable[[int, RouteSpec], float] = default_score, fail_learning: bool = False):
        self.score, self.fail_learning = score, fail_learning
        self.calls: list[tuple[str, object]] = []
        self.store: FakeStore | None = None

    def pools(self, workers: int) -> PoolFactory:
        return local_pool

    def demos(self, out: str, cfg: DemoConfig, workers: int, expert: ExpertConfig) -> None:
        self.calls.append(("demos", out))
        Path(out).mkdir(parents=True, exist_ok=True)
        write_json(Path(out) / "fake-demos.json", {"samples": cfg.samples})

    def pretrain(self, job: PretrainJob) -> None:
        self.calls.append(("pretrain", 0))
        tiny_checkpoint(job.out, 0, job.meta)

    def open_store(self, root: str, schema, demos: str | None, info: dict | None = None) -> FakeStore:
        if self.store is None:
            self.store = FakeStore(root)
        return self.store

    def collect(self, ckpt, round_, samples, run_dir, spec, on_update) -> CollectStatus:
        self.calls.append(("collect", round_))
        before = self.store.samples.get(round_, 0)
        status = CollectStatus(round_, samples, before, stored=before, pool_target=1)
        step = max(1, -(-samples // CHUNKS))
        while status.stored < samples:
            n = min(step, samples - status.stored)
            self.store.add(round_, n)
            status.stored += n
            status.actors["actor-0"] = actor_figures(RolloutStats(
                "actor-0", env_steps=10 * status.stored, episodes=1, takeovers={"collision_risk": status.stored // 10},
                samples=status.stored, policy_version=ckpt.version, seconds=1.0, km=status.stored / 100), 0)
            status.store = {"round": self.store.figures().round(round_)}
            publish(run_dir, status, on_update)
        status.done = True
        publish(run_dir, status, on_update)
        return status

    @contextmanager
    def learner(self, ckpt, cfg, tensorboard, state_dir) -> Iterator[FakeLearner]:
        yield FakeLearner(self, ckpt, state_dir)

    def evaluate(self, checkpoint: str, specs: list[RouteSpec], path: Path, workers: int, split: str) -> EvaluationSummary:
        version = read_config(checkpoint)["version"]
        self.calls.append(("evaluate", (version, specs[0].split if specs else None)))
        logs = []
        for spec in specs:
            rc = self.score(version, spec)
            logs.append(RouteLog(spec.scenario, spec.seed, spec.split, SCENARIOS[spec.scenario].abilities, 100.0, [],
                                 0.1, completion=rc, ended="completed" if rc >= 100 else "timeout", distance=rc))
        doc = report(f"fake-v{version}", logs, {"split": split})
        write_json(path, doc)
        return EvaluationSummary.from_report(doc)

    def close(self) -> None:
        self.calls.append(("close", None))
