"""Samples as training tensors: read MCAP shards once, keep them in memory, batch on a device.

The trajectory targets are computed per batch on the device (distances of the expert plan to
every vocabulary entry), so nothing of size ``N × K`` is stored.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from takead.config import ModelConfig
from takead.control import N_BRAKE, N_STEER, N_THROTTLE
from takead.data import DataError, SampleBatch, read_dir, read_samples
from takead.data.schema import OBS_KEYS
from takead.scenarios import split_of_seed

FIELDS = [*(f"obs/{k}" for k in OBS_KEYS), "expert/plan", "expert/bins", "truth/agents", "truth/future",
          "truth/future_valid"]
KINDS = ("demo", "takeover", "pre", "policy")
"""What a sample is (``meta/kind`` holds the index): an expert demonstration; a rollout step the
expert drove (a takeover); the policy's own step just before a trigger; any other policy step.
Every label is the expert's at the sample's state."""


def sample_kind(meta: dict) -> int:
    """The :data:`KINDS` index of a sample from its metadata (shards written before samples had a
    ``kind``: a rollout sample with a trigger is a takeover, anything else a demo)."""
    kind = meta.get("kind") or ("takeover" if meta.get("trigger") else "demo")
    if kind not in KINDS:
        raise DataError(f"sample of {meta.get('scenario')}#{meta.get('seed')} step {meta.get('step')}: "
                        f"unknown kind {kind!r} (one of {', '.join(KINDS)})")
    return KINDS.index(kind)


POLICY_CHOICE = ("policy/traj_index", "policy/bins")
"""What the policy chose at a rollout sample's state when it was collected (its top-1 vocabulary
entry, its control bins): a possible dispreferred action y_l, never an expert label."""


@dataclass
class Batch:
    obs: dict[str, Tensor]
    plan: Tensor  # (B, P, 2) expert plan, ego frame
    bins: Tensor  # (B, 3) expert bins
    truth: Tensor  # (B, N, 10) noise-free agents
    future: Tensor  # (B, N, P, 2)
    future_valid: Tensor  # (B, N, P)
    weight: Tensor | None = None  # (B,) per-sample loss weight
    policy_choice: Tensor | None = None  # (B, 4) the policy's recorded choice: trajectory index, 3 bins


@dataclass
class SampleTensors:
    """Every field of :data:`FIELDS` as a CPU tensor, plus the route of each sample."""

    data: dict[str, Tensor]
    routes: list[tuple[str, int]]  # (scenario, seed) per sample

    def __len__(self) -> int:
        return len(self.routes)

    @property
    def obs_shapes(self) -> dict[str, tuple]:
        return {k: tuple(self.data[f"obs/{k}"].shape[1:]) for k in OBS_KEYS}

    @staticmethod
    def concat(parts: list[SampleTensors]) -> SampleTensors:
        """One set of the samples of ``parts`` (the fields they all have)."""
        keys = set.intersection(*(set(p.data) for p in parts))
        return SampleTensors({k: torch.cat([p.data[k] for p in parts]) for k in keys},
                             [r for p in parts for r in p.routes])

    def subset(self, index: np.ndarray) -> SampleTensors:
        idx = torch.as_tensor(index, dtype=torch.long)
        return SampleTensors({k: v[idx] for k, v in self.data.items()}, [self.routes[i] for i in index])

    def split(self, val_fraction: float, seed: int = 0) -> tuple[SampleTensors, SampleTensors]:
        """Train/validation split by route (no route contributes to both)."""
        routes = sorted(set(self.routes))
        rng = np.random.default_rng(seed)
        n_val = int(round(val_fraction * len(routes)))
        if val_fraction > 0 and len(routes) >= 2:
            n_val = min(max(n_val, 1), len(routes) - 1)
        val = {routes[i] for i in rng.choice(len(routes), n_val, replace=False)} if n_val else set()
        is_val = np.array([r in val for r in self.routes])
        return self.subset(np.flatnonzero(~is_val)), self.subset(np.flatnonzero(is_val))

    def batch(self, index: np.ndarray, device: torch.device | str = "cpu") -> Batch:
        idx = torch.as_tensor(index, dtype=torch.long)
        g = {k: v[idx].to(device, non_blocking=True) for k, v in self.data.items()}
        return Batch({k: g[f"obs/{k}"] for k in OBS_KEYS}, g["expert/plan"], g["expert/bins"], g["truth/agents"],
                     g["truth/future"], g["truth/future_valid"], g.get("weight"), g.get("policy/choice"))

    def batches(self, batch_size: int, device: torch.device | str = "cpu", shuffle: bool = True,
                rng: np.random.Generator | None = None) -> Iterator[Batch]:
        order = (rng or np.random.default_rng()).permutation(len(self)) if shuffle else np.arange(len(self))
        for i in range(0, len(order), batch_size):
            yield self.batch(order[i:i + batch_size], device)


def _check_finite(arrays: dict[str, np.ndarray], meta: list[dict], where: str) -> None:
    for k, v in arrays.items():
        if v.dtype.kind == "f" and not np.isfinite(v).all():
            i = int(np.flatnonzero(~np.isfinite(v.reshape(len(v), -1)).all(axis=1))[0])
            m = meta[i]
            raise DataError(f"{where}: field {k!r} has NaN/inf in sample {i} "
                            f"(scenario {m.get('scenario')}, seed {m.get('seed')}, step {m.get('step')})")


def _check_train(batch: SampleBatch, where: str) -> None:
    for path, split in batch.splits.items():
        if split != "train":
            raise DataError(f"{path}: a file of {split}-split routes (its sample channel says so): training learns "
                            "from train routes only (record demos with --split train into their own directory)")
    for m in batch.meta:
        seed = int(m.get("seed", 0))
        if split_of_seed(seed) != "train":
            raise DataError(f"{where}: a sample of {m.get('scenario', '?')} route {seed}, a {split_of_seed(seed)} route: "
                            "training learns from train routes only (record demos with --split train into their "
                            "own directory)")


def load_samples(*sources: str | Path, max_samples: int = 0, with_versions: bool = False,
                 policy_choice: bool = False, canonical: bool = False, train_only: bool = False) -> SampleTensors:
    """Samples of MCAP files and/or directories of shards (NaN/inf refused, by file and sample);
    ``with_versions`` keeps each sample's policy version (``meta/policy_version``, demos 0) and its
    kind (``meta/kind``, a :data:`KINDS` index); ``policy_choice`` keeps what the policy chose at
    each rollout sample's state (:data:`POLICY_CHOICE` as ``policy/choice``, (N, 4)).

    ``canonical`` orders the samples by route and step (scenario, seed, step, kind) instead of as
    stored: rollout segments reach the store in whatever order the actors finish them, and learning
    from the same samples must not depend on it.

    ``train_only`` (every training call): a sample of a val or test route (its seed says which) is
    refused, naming the file: the held-out splits cannot leak into training."""
    fields = FIELDS + list(POLICY_CHOICE) if policy_choice else FIELDS
    data: dict[str, list[np.ndarray]] = {k: [] for k in fields}
    routes: list[tuple[str, int]] = []
    versions: list[int] = []
    kinds: list[int] = []
    keys: list[tuple] = []
    for src in sources:
        batch = read_dir(src, fields) if Path(src).is_dir() else read_samples(src, fields)
        _check_finite(batch.arrays, batch.meta, str(src))
        if train_only:
            _check_train(batch, str(src))
        for k in fields:
            data[k].append(batch.arrays[k])
        routes += [(m.get("scenario", "?"), int(m.get("seed", -1))) for m in batch.meta]
        versions += [int(m.get("policy_version", 0)) for m in batch.meta]
        if with_versions:
            kinds += [sample_kind(m) for m in batch.meta]
        if canonical:
            keys += [(m.get("scenario", "?"), int(m.get("seed", -1)), int(m.get("step", -1)), str(m.get("kind", "")))
                     for m in batch.meta]
    if not routes:
        raise DataError(f"no samples in {[str(s) for s in sources]}")
    out = {k: torch.from_numpy(np.concatenate(v)) for k, v in data.items() if k not in POLICY_CHOICE}
    out["expert/bins"] = out["expert/bins"].long()
    out["truth/future_valid"] = out["truth/future_valid"].float()
    if policy_choice:
        out["policy/choice"] = torch.from_numpy(np.concatenate(
            [np.concatenate(data["policy/traj_index"]), np.concatenate(data["policy/bins"])], axis=1)).long()
    if with_versions:
        out["meta/policy_version"] = torch.tensor(versions, dtype=torch.long)
        out["meta/kind"] = torch.tensor(kinds, dtype=torch.long)
    tensors = SampleTensors(out, routes)
    if canonical:
        tensors = tensors.subset(np.array(sorted(range(len(keys)), key=keys.__getitem__), dtype=np.int64))
    if max_samples and len(tensors) > max_samples:
        tensors = tensors.subset(np.arange(max_samples))
    return tensors


def balance_weights(bins: Tensor, power: float) -> Tensor:
    """Per-sample weights ``freq(expert bin triple) ** −power``, normalised to mean 1: rare
    manoeuvres (braking, steering) count more than cruising straight (0 = all ones)."""
    key = (bins[:, 0] * 100 + bins[:, 1] * 10 + bins[:, 2]).long()
    _, inverse, counts = torch.unique(key, return_inverse=True, return_counts=True)
    w = counts[inverse].double() ** -power
    return (w / w.mean()).float()


def vocab_targets(plan: Tensor, vocab: Tensor, temperature: float) -> tuple[Tensor, Tensor]:
    """``softmax(−d²/τ)`` over the vocabulary and the nearest entry, for a batch of plans (the
    torch twin of :meth:`takead.policy.vocab.Vocabulary.targets`)."""
    d = (plan[:, None] - vocab[None]).norm(dim=-1).mean(-1)  # (B, K)
    return torch.softmax(-(d**2) / temperature, dim=-1), d.argmin(-1)


def synthetic_samples(n: int, cfg: ModelConfig, seed: int = 0) -> SampleTensors:
    """Random samples of the shapes ``cfg`` takes (about half the agent slots and most lanes valid):
    for tests and benchmarks of training and inference that need no simulator."""

    g = torch.Generator().manual_seed(seed)
    agents = torch.randn(n, cfg.n_agents, cfg.agent_features, generator=g) * 10
    agents[..., -1] = (torch.rand(n, cfg.n_agents, generator=g) > 0.5).float()
    attrs = torch.rand(n, cfg.n_lanes, cfg.lane_features, generator=g)
    attrs[..., 0] = (attrs[..., 0] > 0.2).float()
    cmd = torch.zeros(n, cfg.commands)
    cmd[torch.arange(n), torch.randint(0, cfg.commands, (n,), generator=g)] = 1
    plan = torch.cumsum(torch.rand(n, cfg.plan_points, 2, generator=g) * torch.tensor([8.0, 0.5]), dim=1)
    data = {
        "obs/agents": agents, "obs/lanes": torch.randn(n, cfg.n_lanes, cfg.lane_points, 2, generator=g) * 15,
        "obs/lane_attrs": attrs, "obs/ego": torch.rand(n, cfg.ego_features, generator=g) * 20, "obs/command": cmd,
        "expert/plan": plan,
        "expert/bins": torch.stack([torch.randint(0, k, (n,), generator=g) for k in (N_THROTTLE, N_BRAKE, N_STEER)], -1),
        "truth/agents": agents.clone(),
        "truth/future": torch.randn(n, cfg.n_agents, cfg.plan_points, 2, generator=g) * 10,
        "truth/future_valid": (torch.rand(n, cfg.n_agents, cfg.plan_points, generator=g) > 0.3).float(),
    }
    return SampleTensors(data, [("synthetic", i // 100) for i in range(n)])
