"""The learner: DAgger on the aggregated data, then SimPO on the round's takeovers (paper §III-B).

A plain class (:mod:`learner.system` may place it on a GPU as a Ray actor). Each round:

* **DAgger**: KL of both branches to the expert on demos ∪ every takeover round so far;
* **SimPO**: on the current round only, the expert's choice (the vocabulary entry nearest its
  plan; its bins) preferred over the current policy's argmax, recomputed at every step;
* **publish**: the next version's weights as ``(version, safetensors bytes)``.

Stages and branches are switches (the paper's Table V). Every step logs its losses and the
policy-version lag of the samples it trains on.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
import torch

from takead.config import _check
from takead.losses import control_kl, simpo_loss, trajectory_kl
from takead.policy.checkpoint import Checkpoint, weights_blob
from takead.policy.dataset import SampleTensors, vocab_targets
from takead.policy.model import control_log_probs, trajectory_log_probs
from takead.policy.train import resolve_device


@dataclass(frozen=True)
class LearnerConfig:
    """Post-optimisation per round (paper defaults; the presets tune them)."""

    dagger: bool = True
    simpo: bool = True
    trajectory: bool = True
    """Post-optimise the trajectory branch."""
    control: bool = True
    """Post-optimise the control branch."""
    dagger_epochs: int = 1
    dagger_lr: float = 5e-5
    simpo_epochs: int = 10
    simpo_lr: float = 1e-6
    beta: float = 0.1
    gamma: float = 0.1
    batch_size: int = 64
    target_temperature: float = 1.0
    weight_decay: float = 0.0
    grad_clip: float = 1.0
    device: str = "auto"
    seed: int = 0

    def __post_init__(self) -> None:
        n = type(self).__name__
        for k in ("dagger", "simpo", "trajectory", "control"):
            _check(isinstance(getattr(self, k), bool), n, k, getattr(self, k), "must be true or false")
        _check(self.trajectory or self.control, n, "control", self.control, "at least one branch must be trained")
        for k in ("dagger_epochs", "simpo_epochs", "batch_size"):
            _check(isinstance(getattr(self, k), int) and getattr(self, k) >= 0, n, k, getattr(self, k), "must be >= 0")
        for k in ("dagger_lr", "simpo_lr", "beta", "target_temperature"):
            v = getattr(self, k)
            _check(isinstance(v, (int, float)) and math.isfinite(v) and v > 0, n, k, v, "must be > 0")
        for k in ("gamma", "weight_decay", "grad_clip"):
            v = getattr(self, k)
            _check(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0, n, k, v, "must be >= 0")


class Learner:
    def __init__(self, ckpt: Checkpoint, cfg: LearnerConfig, writer=None):
        self.cfg, self.writer = cfg, writer
        self.device = resolve_device(cfg.device)
        self.model = ckpt.model.to(self.device)
        self.version = ckpt.version
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=cfg.dagger_lr, weight_decay=cfg.weight_decay)
        self.rng = np.random.default_rng(cfg.seed)
        self.step = 0

    # -- one pass ------------------------------------------------------------------------------------
    def _epochs(self, data: SampleTensors, epochs: int, lr: float, loss_fn, tag: str, progress=None) -> dict:
        for g in self.opt.param_groups:
            g["lr"] = lr
        self.model.train()
        sums: dict[str, float] = defaultdict(float)
        n, t0 = 0, time.perf_counter()
        versions = data.data.get("meta/policy_version")
        total = epochs * math.ceil(len(data) / max(self.cfg.batch_size, 1))
        k = 0
        for _ in range(epochs):
            order = self.rng.permutation(len(data))
            for i in range(0, len(order), self.cfg.batch_size):
                idx = order[i:i + self.cfg.batch_size]
                batch = data.batch(idx, self.device)
                loss, m = loss_fn(batch)
                self.opt.zero_grad(set_to_none=True)
                if loss.requires_grad:
                    loss.backward()
                    if self.cfg.grad_clip:
                        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
                    self.opt.step()
                if versions is not None:
                    m["version_lag"] = float(self.version - versions[torch.as_tensor(idx)].float().mean())
                self.step += 1
                k += 1
                for key, v in m.items():
                    sums[key] += v * len(idx)
                n += len(idx)
                if self.writer is not None and self.step % 10 == 0:
                    for key, v in m.items():
                        self.writer.add_scalar(f"{tag}/{key}", v, self.step)
                if progress:
                    progress(tag, k, total, m)
        self.model.eval()
        out = {key: v / max(n, 1) for key, v in sums.items()}
        out["samples_per_s"] = n / max(time.perf_counter() - t0, 1e-9)
        out["samples"] = n
        return out

    def dagger(self, data: SampleTensors, progress=None) -> dict:
        """Imitation (KL) of the enabled branches on the aggregated data."""
        cfg = self.cfg

        def loss_fn(batch):
            out = self.model(batch.obs)
            total, m = 0.0, {}
            if cfg.trajectory:
                target, nearest = vocab_targets(batch.plan, self.model.vocab, cfg.target_temperature)
                loss, mt = trajectory_kl(out.traj_logits, target, nearest)
                total, m = total + loss, {**m, **mt}
            if cfg.control:
                loss, mc = control_kl(out.ctrl_logits, batch.bins)
                total, m = total + loss, {**m, **mc}
            m["loss"] = float(total.item())
            return total, m

        return self._epochs(data, cfg.dagger_epochs, cfg.dagger_lr, loss_fn, "dagger", progress)

    def simpo(self, data: SampleTensors, progress=None) -> dict:
        """Preference optimisation of the enabled branches on the current round's takeovers."""
        cfg = self.cfg

        def loss_fn(batch):
            out = self.model(batch.obs)
            total, m = out.traj_logits.sum() * 0.0, {}
            if cfg.trajectory:
                _, nearest = vocab_targets(batch.plan, self.model.vocab, 1.0)
                loss, mt = simpo_loss(trajectory_log_probs(out.traj_logits), nearest, cfg.beta, cfg.gamma)
                total = total + loss
                m.update({f"traj/{k}": v for k, v in mt.items()})
            if cfg.control:
                for name, lp, y in zip(("throttle", "brake", "steer"), control_log_probs(out.ctrl_logits),
                                       batch.bins.unbind(-1)):
                    loss, mc = simpo_loss(lp, y, cfg.beta, cfg.gamma)
                    total = total + loss
                    m.update({f"{name}/{k}": v for k, v in mc.items()})
            m["loss"] = float(total.item())
            return total, m

        return self._epochs(data, cfg.simpo_epochs, cfg.simpo_lr, loss_fn, "simpo", progress)

    def publish(self) -> tuple[int, bytes]:
        """The next version's weights, ``(version, safetensors bytes)``, for one ``ray.put``."""
        self.version += 1
        return self.version, weights_blob(self.model.cpu())
