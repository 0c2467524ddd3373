"""Imitation pre-training in three stages (paper §III-A): perception, trajectory branch, control branch.

Each stage adds its loss to those of the stages before it (so later stages do not undo the
earlier heads through the shared encoder), trains every parameter with AdamW and a cosine
learning-rate schedule from ``lr`` to 0 over the stage, and ends with a validation pass on the
held-out routes: every loss, the heads' accuracies and the open-loop L2 of the top-1 plan.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from collections.abc import Callable
from functools import partial

import numpy as np
import torch
from torch.utils.tensorboard import SummaryWriter

from takead.config import ModelConfig, ObservationConfig, PretrainConfig
from takead.policy.checkpoint import Checkpoint, save_checkpoint
from takead.policy.dataset import Batch, SampleTensors, balance_weights, load_samples, vocab_targets
from takead.policy.losses import control_kl, detection_loss, prediction_loss, trajectory_kl
from takead.policy.model import DrivingModel, ModelOutput, trajectory_log_probs
from takead.policy.parallel import LocalGradients, ParallelGradients, gradients, layout
from takead.policy.vocab import Vocabulary
from takead.progress import ProgressFn

STAGES = ("perception", "trajectory", "control")






def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def stage_loss(model: DrivingModel, batch: Batch, stage: str, cfg: PretrainConfig,
               out: ModelOutput | None = None) -> tuple[torch.Tensor, dict]:
    """The loss of ``stage`` (its own head + ``aux_weight`` × the earlier ones) and its metrics;
    ``out``: the model's output for ``batch`` when the caller already has it."""
    out = model(batch.obs, split_queries=cfg.split_queries) if out is None else out
    level = STAGES.index(stage)
    det, m_det = detection_loss(out.det, batch.truth)
    pred, m_pred = prediction_loss(out.pred, out.pred_logits, batch.future, batch.future_valid)
    losses, metrics = [det + pred], {**m_det, **m_pred}
    if level >= 1:
        target, nearest = vocab_targets(batch.plan, model.vocab, cfg.target_temperature)
        traj, m = trajectory_kl(out.traj_logits, target, nearest, batch.weight)
        losses.append(traj)
        metrics.update(m)
    if level >= 2:
        ctrl, m = control_kl(out.ctrl_logits, batch.bins, batch.weight)
        losses.append(ctrl)
        metrics.update(m)
    loss = losses[-1] + cfg.aux_weight * sum(losses[:-1]) if level else losses[0]
    metrics["loss"] = float(loss.item())
    return loss, metrics


@torch.no_grad()
def validate(model: DrivingModel, data: SampleTensors, cfg: PretrainConfig, device: torch.device) -> dict[str, float]:
    """Every head's loss and accuracy plus the open-loop L2 of the top-1 plan (mean over the
    waypoints and at 1, 2, 3 s), averaged over ``data``."""
    model.eval()
    sums: dict[str, float] = defaultdict(float)
    n = 0
    for batch in data.batches(512, device, shuffle=False):
        out = model(batch.obs, split_queries=cfg.split_queries)  # one forward for every loss and the L2
        _, m = stage_loss(model, batch, "control", cfg, out)
        plan = model.vocab[trajectory_log_probs(out.traj_logits).argmax(-1)]
        err = (plan - batch.plan).norm(dim=-1)  # (B, P)
        m["l2/mean"] = err.mean().item()
        for j, t in ((1, "1s"), (3, "2s"), (5, "3s")):
            if j < err.shape[1]:
                m[f"l2/{t}"] = err[:, j].mean().item()
        b = len(batch.plan)
        for k, v in m.items():
            sums[k] += v * b
        n += b
    model.train()
    return {k: v / max(n, 1) for k, v in sums.items()}




def train_stage(model: DrivingModel, train: SampleTensors, stage: str, cfg: PretrainConfig, device: torch.device,
                rng: np.random.Generator, progress: ProgressFn | None = None, writer=None, global_step: int = 0,
                grads: LocalGradients | ParallelGradients | None = None) -> int:
    """One stage; returns the global step count after it. ``grads``: how each step's gradient is
    computed (:mod:`takead.policy.parallel`; None: in this process)."""
    grads = grads or LocalGradients(model)
    epochs = cfg.epochs(stage)
    steps = epochs * math.ceil(len(train) / cfg.batch_size)
    if steps == 0:
        return global_step
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 0.5 * (1 + math.cos(math.pi * min(s, steps) / steps)))
    model.train()
    step, t0, seen = 0, time.perf_counter(), 0
    for _ in range(epochs):
        for batch in train.batches(cfg.batch_size, device, rng=rng):
            opt.zero_grad(set_to_none=True)
            loss, metrics = grads.backward(batch.obs, partial(stage_loss, model, batch, stage, cfg), True,
                                           cfg.split_queries)
            if cfg.grad_clip:
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            sched.step()
            step += 1
            global_step += 1
            seen += len(batch.plan)
            metrics["lr"] = opt.param_groups[0]["lr"]
            metrics["samples_per_s"] = seen / max(time.perf_counter() - t0, 1e-9)
            if writer is not None and (step % 20 == 0 or step == steps):
                for k, v in metrics.items():
                    writer.add_scalar(f"train/{stage}/{k}", v, global_step)
            if progress:
                progress(stage, step, steps, metrics)
    return global_step


def fit_vocabulary(train: SampleTensors, k: int, seed: int) -> Vocabulary:
    return Vocabulary.fit(train.data["expert/plan"].numpy(), k, seed=seed)


def pretrain(data: SampleTensors, model_cfg: ModelConfig, cfg: PretrainConfig, progress: ProgressFn | None = None,
             writer=None, log: Callable[[str], None] = lambda s: None) -> tuple[DrivingModel, dict]:
    """Fit the vocabulary, build the model and run the three stages. Returns the model (on the
    CPU) and a report: sizes, per-stage validation metrics, wall times."""
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    device = resolve_device(cfg.device)
    processes, threads = layout(cfg.processes, cfg.threads or torch.get_num_threads(), device)
    torch.set_num_threads(threads)
    model_cfg = model_cfg.with_inputs(data.obs_shapes)  # the observation is the one source of the input sizes
    train, val = data.split(cfg.val_fraction, cfg.seed)
    if cfg.balance:
        train.data["weight"] = balance_weights(train.data["expert/bins"], cfg.balance)
    t0 = time.perf_counter()
    vocab = fit_vocabulary(train, model_cfg.vocab_size, cfg.seed)
    log(f"vocabulary: k = {vocab.size} from {len(train)} expert plans in {time.perf_counter() - t0:.1f} s")
    model = DrivingModel(model_cfg, torch.from_numpy(vocab.centers)).to(device)
    report = {"device": str(device), "train_samples": len(train), "val_samples": len(val),
              "train_routes": len(set(train.routes)), "val_routes": len(set(val.routes)),
              "parameters": sum(p.numel() for p in model.parameters()), "stages": {}}
    report.update(processes=processes, threads=threads)
    step = 0
    grads = gradients(model, processes)
    try:
        for stage in STAGES:
            t = time.perf_counter()
            step = train_stage(model, train, stage, cfg, device, rng, progress, writer, step, grads)
            wall = time.perf_counter() - t
            metrics = validate(model, val, cfg, device) if len(val) else {}
            if writer is not None:
                for k, v in metrics.items():
                    writer.add_scalar(f"val/{k}", v, step)
            report["stages"][stage] = {"epochs": cfg.epochs(stage), "seconds": round(wall, 1), "val": metrics}
            log(f"{stage}: {cfg.epochs(stage)} epoch(s) in {wall:.0f} s; val " +
                ", ".join(f"{k} {v:.3f}" for k, v in metrics.items() if k in ("loss", "traj/acc", "l2/mean", "ctrl/steer_acc",
                                                                               "det/pos_err_m", "pred/minade_m")))
    finally:
        grads.close()
    return model.cpu().eval(), report


def demo_observation(demo_dir: str, shapes: dict[str, tuple]) -> ObservationConfig:
    """The observation the demonstrations in ``demo_dir`` were recorded with (every shard's metadata
    must agree; shards without one, format 1, were recorded with the default), checked against the
    shapes their samples have: what the checkpoint records, and the one source of the model's input sizes."""
    import json

    from takead.config import from_dict
    from takead.data import DataError, file_metadata, mcap_files
    from takead.perception import observation_space

    seen = {file_metadata(f).get("perception") for f in mcap_files(demo_dir)}
    if len(seen - {None}) > 1:
        raise DataError(f"{demo_dir}: its shards were recorded with {len(seen - {None})} different observations; "
                        "pre-train on one observation's demonstrations")
    (text,) = (seen - {None}) or {None}
    observation = ObservationConfig() if text is None else from_dict(ObservationConfig, json.loads(text),
                                                                        f"{demo_dir} perception")
    expected = {k: tuple(v.shape) for k, v in observation_space(observation).spaces.items()}
    for k, shape in shapes.items():
        if k in expected and tuple(shape) != expected[k]:
            raise DataError(f"{demo_dir}: observation {k!r} has shape {tuple(shape)}, its recorded perception "
                            f"gives {expected[k]}")
    return observation


def pretrain_checkpoint(demo_dir: str, out: str, model_cfg: ModelConfig, cfg: PretrainConfig, policy: dict,
                        tensorboard: str | None = None, progress: ProgressFn | None = None,
                        log: Callable[[str], None] = lambda s: None, meta: dict | None = None) -> dict:
    """Pre-train on the demonstrations in ``demo_dir`` and write the round-0 checkpoint ``out``
    (``policy``: its driving config). The report, with ``meta`` and ``total_seconds`` (``meta``'s
    ``demo_seconds`` plus this call) added, is stored in the checkpoint and returned."""


    t0 = time.perf_counter()
    data = load_samples(demo_dir, train_only=True)
    observation = demo_observation(demo_dir, data.obs_shapes)
    log(f"{len(data)} samples from {len(set(data.routes))} routes in {demo_dir}")
    writer = SummaryWriter(tensorboard) if tensorboard else None
    try:
        model, report = pretrain(data, model_cfg, cfg, progress, writer, log=log)
    finally:
        if writer is not None:
            writer.close()
    report.update(meta or {})
    report["total_seconds"] = round(report.get("demo_seconds", 0.0) + time.perf_counter() - t0, 1)
    save_checkpoint(out, Checkpoint(model, observation, policy, 0, report))
    return report
