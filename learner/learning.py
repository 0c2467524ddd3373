"""The learner: DAgger on the aggregated data, then SimPO on the round's takeovers (paper §III-B).

A plain class (:mod:`takead.run.roles` may place it on a GPU as a Ray actor). Each round:

* **DAgger**: KL of both branches to the expert on demos ∪ every takeover round so far (optionally
  bin-balanced as in pre-training, with per-kind weights and a fixed rollout share per batch);
* **SimPO**: on the current round only, the expert's choice (the vocabulary entry nearest its
  plan; its bins) preferred over the current policy's argmax, recomputed at every step (optionally
  with its own optimiser state, averaged over the disagreeing samples only); the agreement with
  the expert and the mean margin are measured before and after;
* **publish**: the next version's weights as ``(version, safetensors bytes)``.

Stages and branches are switches (the paper's Table V). Every step logs its losses and the
policy-version lag of the samples it trains on.
"""

from __future__ import annotations

import json
import math
import time
from collections import defaultdict
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from takead.config import LearnerConfig
from takead.io import atomic_path, write_json
from takead.learner.round_losses import RoundLosses
from takead.learner.store_records import DaggerSources
from takead.policy.checkpoint import Checkpoint, save_checkpoint, weights_blob
from takead.policy.dataset import KINDS, SampleTensors, balance_weights, load_samples, vocab_targets
from takead.policy.losses import control_kl, simpo_loss, trajectory_kl
from takead.policy.model import ModelOutput, control_log_probs, trajectory_log_probs
from takead.policy.parallel import gradients
from takead.policy.train import resolve_device


@dataclass(frozen=True)
class Passes:
    """How one stage of learning passes over its samples."""

    epochs: int
    lr: float
    share: float = 0.0
    """Share of every batch drawn from the rollout samples (0: batches of the plain union)."""
    demo_share: float = 1.0
    """Share of the demos each epoch passes over (a fresh random subset; 1 = all)."""
    rollout_cap: int = 0
    """At most this many rollout samples an epoch (a fresh random subset; 0 = all)."""


class Learner:
    """``processes`` > 1: every step's gradient over that many local processes on the CPU
    (:mod:`takead.policy.parallel`; the caller sets this one's torch threads); :meth:`close` stops them."""

    def __init__(self, ckpt: Checkpoint, cfg: LearnerConfig, writer=None, processes: int = 1):
        self.cfg, self.writer = cfg, writer
        self.device = resolve_device(cfg.device)
        self.model = ckpt.model.to(self.device)
        self.grads = gradients(self.model, processes)
        self.version = ckpt.version
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=cfg.dagger_lr, weight_decay=cfg.weight_decay)
        self.simpo_opt = self.opt if cfg.simpo_optimizer == "shared" else \
            torch.optim.AdamW(self.model.parameters(), lr=cfg.simpo_lr, weight_decay=cfg.weight_decay)
        self.rng = np.random.default_rng(cfg.seed)
        self.step = 0
        self.start = {k: v.detach().clone() for k, v in self.model.state_dict().items()} if cfg.blend < 1 else None

    def blend_with_start(self) -> dict:
        """``learner.blend`` < 1: the weights become ``blend`` × trained + (1 − ``blend``) × the round's
        start (floating-point tensors; the rest stay as trained). Returns the size of the step."""
        if self.start is None:
            return {}
        a, moved = self.cfg.blend, 0.0
        with torch.no_grad():
            for k, v in self.model.state_dict().items():
                if v.is_floating_point():
                    step = v - self.start[k]
                    moved += float(step.pow(2).sum())
                    v.copy_(self.start[k] + a * step)
        return {"blend": a, "step_norm": math.sqrt(moved)}  # of the trained step; blend × it is kept

    # -- one pass ------------------------------------------------------------------------------------
    def _lr(self, base: float, k: int, total: int) -> float:
        """Learning rate of step ``k`` of ``total`` in a stage (``lr_schedule``)."""
        if self.cfg.lr_schedule == "constant":
            return base
        return base * 0.5 * (1 + math.cos(math.pi * k / max(total, 1)))

    def _orders(self, data: SampleTensors, passes: Passes) -> list[np.ndarray]:
        """Every batch's sample indices, epoch after epoch (:func:`mixed_batches` with a rollout share);
        each epoch over a fresh random ``demo_share`` of the demos (1 = all of them) and a fresh random
        ``rollout_cap`` of the rollout samples (0 = all of them)."""
        epochs, share, demo_share, rollout_cap = passes.epochs, passes.share, passes.demo_share, passes.rollout_cap
        bs = max(self.cfg.batch_size, 1)
        kinds = data.data.get("meta/kind")
        rollout = None if kinds is None else (kinds != KINDS.index("demo")).numpy()
        capped = rollout is not None and 0 < rollout_cap < int(rollout.sum())
        if rollout is None or (demo_share >= 1 and share <= 0 and not capped):
            return [b for _ in range(epochs) for b in _chunks(self.rng.permutation(len(data)), bs)]
        demo_idx, roll_idx = np.flatnonzero(~rollout), np.flatnonzero(rollout)
        out = []
        for _ in range(epochs):
            demos, rolls = demo_idx, roll_idx
            if demo_share < 1 and len(demo_idx):
                demos = self.rng.permutation(demo_idx)[:max(1, int(round(demo_share * len(demo_idx))))]
            if capped:
                rolls = self.rng.permutation(roll_idx)[:rollout_cap]
            if share > 0 and len(demos) and len(rolls):
                out += mixed_batches(demos, rolls, bs, share, self.rng)
            else:
                out += _chunks(self.rng.permutation(np.concatenate([demos, rolls])), bs)
        return out

    def _epochs(self, data: SampleTensors, passes: Passes, loss_fn, tag: str, progress=None,
                opt: torch.optim.Optimizer | None = None) -> dict:
        opt = opt or self.opt
        self.model.train()
        sums: dict[str, float] = defaultdict(float)
        n, t0 = 0, time.perf_counter()
        versions = data.data.get("meta/policy_version")
        kinds = data.data.get("meta/kind")
        batches, lr = self._orders(data, passes), passes.lr
        total = len(batches)
        for k, idx in enumerate(batches):
            for g in opt.param_groups:
                g["lr"] = self._lr(lr, k, total)
            batch = data.batch(idx, self.device)
            opt.zero_grad(set_to_none=True)
            loss, m = self.grads.backward(batch.obs, partial(loss_fn, batch), False, self.cfg.split_queries)
            m["lr"] = opt.param_groups[0]["lr"]
            if loss.requires_grad:
                if self.cfg.grad_clip:
                    torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
                opt.step()
            if versions is not None:
                m["version_lag"] = float(self.version - versions[torch.as_tensor(idx)].float().mean())
            if kinds is not None:
                m["rollout_share"] = float((kinds[torch.as_tensor(idx)] != KINDS.index("demo")).float().mean())
            self.step += 1
            for key, v in m.items():
                sums[key] += v * len(idx)
            n += len(idx)
            if self.writer is not None and self.step % 10 == 0:
                for key, v in m.items():
                    self.writer.add_scalar(f"{tag}/{key}", v, self.step)
            if progress:
                progress(tag, k + 1, total, m)
        self.model.eval()
        out = {key: v / max(n, 1) for key, v in sums.items()}
        out["samples_per_s"] = n / max(time.perf_counter() - t0, 1e-9)
        out["samples"] = n
        return out

    def _forward(self, batch) -> ModelOutput:
        # the perception heads take no part in post-optimisation
        return self.model(batch.obs, heads=False, split_queries=self.cfg.split_queries)

    def dagger_loss(self, batch, out: ModelOutput | None = None) -> tuple[torch.Tensor, dict]:
        """KL of the enabled branches to the expert, for one batch (``out``: the model's output
        for it, when the caller has it)."""
        cfg = self.cfg
        out = self._forward(batch) if out is None else out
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

    def simpo_loss(self, batch, out: ModelOutput | None = None) -> tuple[torch.Tensor, dict]:
        """The preference loss of the enabled branches, for one batch: y_w = the expert's choice
        (the entry nearest its plan; its bins), y_l = the current argmax or, with
        ``simpo_rejected=recorded``, the policy's choice when the sample was collected."""
        cfg = self.cfg
        out = self._forward(batch) if out is None else out
        total, m = out.traj_logits.sum() * 0.0, {}
        for name, lp, y, rejected in self._heads(out, batch):
            loss, mh = simpo_loss(lp, y, cfg.beta, cfg.gamma, self._pairs(lp, y, rejected), rejected, cfg.simpo_anchor,
                                  cfg.simpo_preference)
            total = total + loss
            m.update({f"{name}/{k}": v for k, v in mh.items()})
        m["loss"] = float(total.item())
        return total, m

    def _heads(self, out, batch) -> list[tuple[str, torch.Tensor, torch.Tensor, torch.Tensor | None]]:
        """Per enabled head: its name, log-probabilities, the expert's choice y_w, and the recorded
        y_l (None: the current argmax)."""
        recorded = batch.policy_choice if self.cfg.simpo_rejected == "recorded" else None
        if self.cfg.simpo_rejected == "recorded" and recorded is None:
            raise ValueError("learner.simpo_rejected=recorded needs the policy's recorded choices (policy/choice)")
        heads = []
        if self.cfg.trajectory:
            heads.append(("traj", trajectory_log_probs(out.traj_logits), vocab_targets(batch.plan, self.model.vocab, 1.0)[1],
                          None if recorded is None else recorded[:, 0]))
        if self.cfg.control:
            for k, (name, lp, y) in enumerate(zip(("throttle", "brake", "steer"), control_log_probs(out.ctrl_logits),
                                                  batch.bins.unbind(-1))):
                heads.append((name, lp, y, None if recorded is None else recorded[:, 1 + k]))
        return heads

    def _pairs(self, log_probs: torch.Tensor, preferred: torch.Tensor, rejected: torch.Tensor | None = None
               ) -> torch.Tensor | None:
        """SimPO's per-sample weights: ``disagree`` keeps only the samples whose y_l is not y_w (a
        batch of agreeing samples then weighs 0 overall: no step)."""
        if self.cfg.simpo_pairs == "all":
            return None
        y_l = log_probs.detach().argmax(-1) if rejected is None else rejected
        w = (y_l != preferred).float()
        return w if w.sum() > 0 else w + 1e-12  # all agree: the loss is 0 anyway; avoid 0/0

    @torch.no_grad()
    def preference_metrics(self, data: SampleTensors) -> dict:
        """On ``data``, per enabled head: how often the policy's argmax is the expert's choice
        (``agree``), the mean SimPO margin β·(log π(y_w) − log π(y_l)) against the SimPO stage's y_l
        (``margin``, the argmax's ≤ 0), and the mean log-probability of y_w (``logp_w``)."""
        self.model.eval()
        sums: dict[str, float] = defaultdict(float)
        for i in range(0, len(data), 256):
            batch = data.batch(np.arange(i, min(i + 256, len(data))), self.device)
            out = self._forward(batch)
            for name, lp, y, rejected in self._heads(out, batch):
                _, m = simpo_loss(lp, y, self.cfg.beta, self.cfg.gamma, rejected=rejected)
                sums[f"{name}/agree"] += m["argmax_agree"] * len(y)
                sums[f"{name}/margin"] += m["margin"] * len(y)
                sums[f"{name}/logp_w"] += float(lp.gather(-1, y[:, None]).sum())
        return {k: v / max(len(data), 1) for k, v in sums.items()}

    def dagger(self, data: SampleTensors, progress=None) -> dict:
        """Imitation (KL) of the enabled branches on the aggregated data."""
        cfg = self.cfg
        passes = Passes(cfg.dagger_epochs, cfg.dagger_lr, cfg.takeover_share, cfg.demo_share, cfg.rollout_cap)
        return self._epochs(data, passes, self.dagger_loss, "dagger", progress)

    def simpo(self, data: SampleTensors, progress=None) -> dict:
        """Preference optimisation of the enabled branches on the current round's samples (only the
        takeover segments' with ``simpo_data=takeover``), with the agreement and margin on them
        before and after (``before/…``, ``after/…``)."""
        if self.cfg.simpo_data == "takeover":
            data = takeover_samples(data)
        if not len(data):
            return {"samples": 0}
        before = self.preference_metrics(data)
        out = self._epochs(data, Passes(self.cfg.simpo_epochs, self.cfg.simpo_lr), self.simpo_loss, "simpo", progress,
                           opt=self.simpo_opt)
        after = self.preference_metrics(data)
        out["pairs"] = len(data)  # (``samples``: every one each epoch saw)
        out.update({f"before/{k}": v for k, v in before.items()})
        out.update({f"after/{k}": v for k, v in after.items()})
        return out

    def train_round(self, dagger_sources: DaggerSources, simpo_sources: list[str], progress=None) -> RoundLosses:
        """One round of learning: DAgger on ``dagger_sources``, then SimPO on ``simpo_sources`` (the
        round's shards), then the blend, each as the config switches them; their metrics by stage."""
        cfg, out = self.cfg, {}
        pairs = load_samples(*simpo_sources, with_versions=True, policy_choice=True, canonical=True,
                             train_only=True) if simpo_sources else None
        if cfg.dagger and cfg.dagger_epochs:
            # the round's own takeover samples, before → after: what this round taught (no RNG, no update)
            taken = takeover_samples(pairs) if pairs is not None else None
            if taken is not None and not ("policy/choice" in taken.data or cfg.simpo_rejected == "argmax"):
                taken = None  # agreement against a recorded y_l needs the recorded choices
            before = self.preference_metrics(taken) if taken is not None and len(taken) else {}
            out["dagger"] = self.dagger(dagger_data(dagger_sources, cfg), progress)
            if before:
                out["dagger"].update({f"before/{k}": v for k, v in before.items()})
                out["dagger"].update({f"after/{k}": v for k, v in self.preference_metrics(taken).items()})
        if cfg.simpo and cfg.simpo_epochs and pairs is not None:
            out["simpo"] = self.simpo(pairs, progress)
        if cfg.blend < 1:
            out["blend"] = self.blend_with_start()
        return RoundLosses(**out)

    def close(self) -> None:
        """Stop the gradient processes (none with ``processes`` = 1)."""
        self.grads.close()

    def __enter__(self) -> Learner:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def publish(self) -> tuple[int, bytes]:
        """The next version's weights, ``(version, safetensors bytes)``, for one ``ray.put``."""
        self.version += 1
        return self.version, weights_blob(self.model)  # tensors copied to the CPU, the model stays put

    def checkpoint(self, directory: str | Path, observation, policy: dict, meta: dict) -> int:
        """Publish the next version and save it to ``directory``: the checkpoint (weights, the
        observation and driving config it runs with, ``meta``) and the learner's state beside it."""

        version, _ = self.publish()
        save_checkpoint(directory, Checkpoint(self.model, observation, policy, version, meta))
        self.save_state(directory)
        if self.writer is not None:
            self.writer.flush()
        return version

    # -- durable state (optimizer, RNG, step): safetensors + JSON, nothing pickled -------------------
    def save_state(self, directory: str | Path) -> None:
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        doc = {"step": self.step, "version": self.version, "numpy_rng": self.rng.bit_generator.state}
        for name, opt in self._optimizers().items():
            sd = opt.state_dict()
            tensors = {f"{i}.{k}": v.detach().cpu().contiguous() for i, st in sd["state"].items() for k, v in st.items()
                       if torch.is_tensor(v)}
            if name == "optimizer":
                tensors["torch_rng"] = torch.get_rng_state()
            with atomic_path(d / f"{name}.safetensors") as tmp:
                save_file(tensors, str(tmp))
            doc["param_groups" if name == "optimizer" else f"{name}_param_groups"] = sd["param_groups"]
        write_json(d / "learner.json", doc, indent=None)

    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """The optimiser states to save, by file stem (SimPO's only when it has its own)."""
        return {"optimizer": self.opt, **({"simpo_optimizer": self.simpo_opt} if self.simpo_opt is not self.opt else {})}

    def load_state(self, directory: str | Path) -> None:
        d = Path(directory)
        doc = json.loads((d / "learner.json").read_text())
        for name, opt in self._optimizers().items():
            path = d / f"{name}.safetensors"
            if name != "optimizer" and not path.is_file():
                continue  # a state saved with a shared SimPO optimiser: this one starts fresh
            tensors = load_file(str(path))
            state: dict = {}
            for key, v in tensors.items():
                if key == "torch_rng":
                    continue
                i, field = key.split(".", 1)
                state.setdefault(int(i), {})[field] = v.to(self.device)
            groups = doc["param_groups" if name == "optimizer" else f"{name}_param_groups"]
            opt.load_state_dict({"state": state, "param_groups": groups})
            if name == "optimizer":
                torch.set_rng_state(tensors["torch_rng"])
        self.rng.bit_generator.state = doc["numpy_rng"]
        self.step, self.version = doc["step"], doc["version"]


def _chunks(order: np.ndarray, batch_size: int) -> list[np.ndarray]:
    return [order[i:i + batch_size] for i in range(0, len(order), batch_size)]


def mixed_batches(demo_idx: np.ndarray, rollout_idx: np.ndarray, batch_size: int, share: float,
                  rng: np.random.Generator) -> list[np.ndarray]:
    """One epoch of batches, each ``round(share · batch_size)`` (at least 1) rollout samples and the
    rest demos: every demo once (shuffled), the rollout samples cycled in reshuffled passes."""
    k = min(max(1, int(round(share * batch_size))), batch_size - 1)
    demos = rng.permutation(demo_idx)
    n = int(np.ceil(len(demos) / (batch_size - k)))
    need = n * k
    passes = [rng.permutation(rollout_idx) for _ in range(int(np.ceil(need / len(rollout_idx))))]
    rollout = np.concatenate(passes)[:need]
    return [np.concatenate([demos[i * (batch_size - k):(i + 1) * (batch_size - k)], rollout[i * k:(i + 1) * k]])
            for i in range(n)]


def takeover_samples(data: SampleTensors) -> SampleTensors:
    """The samples of ``data`` the expert drove in a takeover (no pre-trigger relabels, no policy steps)."""
    return data.subset(np.flatnonzero((data.data["meta/kind"] == KINDS.index("takeover")).numpy()))


def dagger_data(sources: DaggerSources, cfg: LearnerConfig) -> SampleTensors:
    """Demos ∪ takeover shards as one training set, each sample weighted by its kind
    (``takeover_weight``, ``pre_weight``, ``policy_weight``; demos 1) times its bin-balance weight
    (``balance``, as pre-training's)."""
    parts = []
    if sources.demos:
        demos = load_samples(*sources.demos, with_versions=True, train_only=True)
        demos.data["meta/kind"].zero_()  # a demonstration directory holds demos, whatever its samples' meta say
        parts.append(demos)
    if sources.rollouts:  # in a fixed order, whatever order the actors' segments reached the store in
        parts.append(load_samples(*sources.rollouts, with_versions=True, canonical=True, train_only=True))
    data = SampleTensors.concat(parts)
    per_kind = torch.tensor([1.0, cfg.takeover_weight, cfg.pre_weight, cfg.policy_weight])
    w = per_kind[data.data["meta/kind"]]
    if cfg.balance:
        w = w * balance_weights(data.data["expert/bins"], cfg.balance)
    if not torch.all(w == 1.0):
        data.data["weight"] = w
    return data
