"""The learner: DAgger on the aggregated data, then SimPO on the round's takeovers (paper §III-B).

A plain class (:mod:`learner.roles` may place it on a GPU as a Ray actor). Each round:

* **DAgger**: KL of both branches to the expert on demos ∪ every takeover round so far;
* **SimPO**: on the current round only, the expert's choice (the vocabulary entry nearest its
  plan; its bins) preferred over the current policy's argmax, recomputed at every step;
* **publish**: the next version's weights as ``(version, safetensors bytes)``.

Stages and branches are switches (the paper's Table V). Every step logs its losses and the
policy-version lag of the samples it trains on.
"""

from __future__ import annotations

import json
import math
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from learner.store import DaggerSources
from takead.config import LearnerConfig
from takead.io import atomic_path, write_json
from takead.losses import control_kl, simpo_loss, trajectory_kl
from takead.policy.checkpoint import Checkpoint, weights_blob
from takead.policy.dataset import SampleTensors, vocab_targets
from takead.policy.model import control_log_probs, trajectory_log_probs
from takead.policy.train import resolve_device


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
    def _lr(self, base: float, k: int, total: int) -> float:
        """Learning rate of step ``k`` of ``total`` in a stage (``lr_schedule``)."""
        if self.cfg.lr_schedule == "constant":
            return base
        return base * 0.5 * (1 + math.cos(math.pi * k / max(total, 1)))

    def _epochs(self, data: SampleTensors, epochs: int, lr: float, loss_fn, tag: str, progress=None) -> dict:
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
                for g in self.opt.param_groups:
                    g["lr"] = self._lr(lr, k, total)
                batch = data.batch(idx, self.device)
                loss, m = loss_fn(batch)
                m["lr"] = self.opt.param_groups[0]["lr"]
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

    def dagger_loss(self, batch) -> tuple[torch.Tensor, dict]:
        """KL of the enabled branches to the expert, for one batch."""
        cfg = self.cfg
        out = self.model(batch.obs, heads=False)  # the perception heads take no part in post-optimisation
        total, m = 0.0, {}
        if cfg.trajectory:
            target, nearest = vocab_targets(batch.plan, self.model.vocab, cfg.target_temperature)
            loss, mt = trajectory_kl(out.traj_logits, target, nearest, batch.weight)
            total, m = total + loss, {**m, **mt}
        if cfg.control:
            loss, mc = control_kl(out.ctrl_logits, batch.bins, batch.weight)
            total, m = total + loss, {**m, **mc}
        m["loss"] = float(total.item())
        return total, m

    def simpo_loss(self, batch) -> tuple[torch.Tensor, dict]:
        """The preference loss of the enabled branches, for one batch: y_w = the expert's choice
        (the entry nearest its plan; its bins), y_l = the current argmax."""
        cfg = self.cfg
        out = self.model(batch.obs, heads=False)  # the perception heads take no part in post-optimisation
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

    def dagger(self, data: SampleTensors, progress=None) -> dict:
        """Imitation (KL) of the enabled branches on the aggregated data."""
        return self._epochs(data, self.cfg.dagger_epochs, self.cfg.dagger_lr, self.dagger_loss, "dagger", progress)

    def simpo(self, data: SampleTensors, progress=None) -> dict:
        """Preference optimisation of the enabled branches on the current round's takeovers."""
        return self._epochs(data, self.cfg.simpo_epochs, self.cfg.simpo_lr, self.simpo_loss, "simpo", progress)

    def publish(self) -> tuple[int, bytes]:
        """The next version's weights, ``(version, safetensors bytes)``, for one ``ray.put``."""
        self.version += 1
        return self.version, weights_blob(self.model)  # tensors copied to the CPU, the model stays put

    # -- durable state (optimizer, RNG, step): safetensors + JSON, nothing pickled -------------------
    def save_state(self, directory: str | Path) -> None:
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        sd = self.opt.state_dict()
        tensors = {f"{i}.{k}": v.detach().cpu().contiguous() for i, st in sd["state"].items() for k, v in st.items()
                   if torch.is_tensor(v)}
        tensors["torch_rng"] = torch.get_rng_state()
        with atomic_path(d / "optimizer.safetensors") as tmp:
            save_file(tensors, str(tmp))
        doc = {"param_groups": sd["param_groups"], "step": self.step, "version": self.version,
               "numpy_rng": self.rng.bit_generator.state}
        write_json(d / "learner.json", doc, indent=None)

    def load_state(self, directory: str | Path) -> None:
        d = Path(directory)
        doc = json.loads((d / "learner.json").read_text())
        tensors = load_file(str(d / "optimizer.safetensors"))
        state: dict = {}
        for key, v in tensors.items():
            if key == "torch_rng":
                continue
            i, name = key.split(".", 1)
            state.setdefault(int(i), {})[name] = v.to(self.device)
        self.opt.load_state_dict({"state": state, "param_groups": doc["param_groups"]})
        torch.set_rng_state(tensors["torch_rng"])
        self.rng.bit_generator.state = doc["numpy_rng"]
        self.step, self.version = doc["step"], doc["version"]


def dagger_data(sources: DaggerSources, takeover_weight: float) -> SampleTensors:
    """Demos ∪ takeover shards as one training set; takeover samples weighted ``takeover_weight``."""
    from takead.policy.dataset import load_samples

    parts = [load_samples(*group, with_versions=True) for group in (sources.demos, sources.takeovers) if group]
    data = SampleTensors.concat(parts)
    if takeover_weight != 1.0 and sources.takeovers:
        n_demo = len(parts[0]) if sources.demos else 0
        w = torch.ones(len(data))
        w[n_demo:] = takeover_weight
        data.data["weight"] = w
    return data
