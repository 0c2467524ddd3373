"""Policy inference latency and pre-training throughput, each against a bare PyTorch baseline.

    python -m benchmarks.policy [--preset default] [--repeats 5] [--threads 1]

Measured in one run on the same model (the preset's size, random weights, a vocabulary from
random plans) and the same observation shapes:

* inference, batch 1 and batch 16: our :class:`PolicyNet` (numpy observations in, NaN checks,
  stacking, distributions and top-1 choices out) vs a bare ``model(tensors)`` under
  ``inference_mode`` on tensors built beforehand;
* training: our stage-3 step (gathering a shuffled batch from :class:`SampleTensors`, every loss,
  clipping, AdamW, the cosine schedule) vs a bare forward/loss/backward/step loop over batches
  sliced beforehand from in-memory tensors (same loss).

Every figure is the median of ``--repeats`` timed runs, with their min–max.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
import torch

from takead.config import ObservationConfig, PolicyConfig, PretrainConfig
from takead.policy.agent import PolicyNet
from takead.policy.checkpoint import Checkpoint
from takead.policy.dataset import Batch, SampleTensors, synthetic_samples
from takead.policy.model import DrivingModel
from takead.policy.train import stage_loss, train_stage
from takead.presets import load_preset


def timed(fn, repeats: int) -> list[float]:
    fn()  # warm-up
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def bench_inference(model: DrivingModel, data: SampleTensors, batch: int, calls: int, repeats: int) -> dict:
    net = PolicyNet(Checkpoint(model, ObservationConfig()), PolicyConfig(threads=0, block=0))
    b = data.batch(np.arange(batch))
    obs_np = [{k: v[i].numpy() for k, v in b.obs.items()} for i in range(batch)]
    ours = timed(lambda: [net(obs_np) for _ in range(calls)], repeats)

    def bare():
        with torch.inference_mode():
            for _ in range(calls):
                model(b.obs)

    base = timed(bare, repeats)
    return {"ours_ms": [1000 * t / calls for t in ours], "bare_ms": [1000 * t / calls for t in base]}


def bench_training(model_cfg, data: SampleTensors, cfg: PretrainConfig, repeats: int) -> dict:
    from takead.policy.vocab import Vocabulary

    vocab = torch.from_numpy(Vocabulary.fit(data.data["expert/plan"].numpy(), model_cfg.vocab_size).centers)
    one_epoch = PretrainConfig(**{**cfg.__dict__, "perception_epochs": 0, "trajectory_epochs": 0, "control_epochs": 1})
    device = torch.device("cpu")
    ours, bare = [], []
    n_batches = math.ceil(len(data) / cfg.batch_size)
    slices: list[Batch] = [data.batch(np.arange(i, min(i + cfg.batch_size, len(data))))
                           for i in range(0, len(data), cfg.batch_size)]
    for r in range(repeats + 1):  # interleaved; the first pair warms up
        torch.manual_seed(r)
        model = DrivingModel(model_cfg, vocab)
        t0 = time.perf_counter()
        train_stage(model, data, "control", one_epoch, device, np.random.default_rng(r))
        t_ours = time.perf_counter() - t0
        torch.manual_seed(r)
        model = DrivingModel(model_cfg, vocab)
        opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        t0 = time.perf_counter()
        for batch in slices:
            loss, _ = stage_loss(model, batch, "control", cfg)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        t_bare = time.perf_counter() - t0
        if r:
            ours.append(len(data) / t_ours)
            bare.append(len(data) / t_bare)
    return {"ours": ours, "bare": bare, "batches": n_batches}


def _fmt(xs: list[float], digits: int = 2) -> tuple[str, str]:
    return f"{statistics.median(xs):.{digits}f}", f"{min(xs):.{digits}f}–{max(xs):.{digits}f}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="default")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--samples", type=int, default=4096, help="training samples per timed epoch")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch's default)")
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    preset = load_preset(args.preset)
    mcfg = preset.model
    data = synthetic_samples(max(args.samples, mcfg.vocab_size * 4), mcfg)
    torch.manual_seed(0)
    from takead.policy.vocab import Vocabulary

    model = DrivingModel(mcfg, torch.from_numpy(Vocabulary.fit(data.data["expert/plan"].numpy(), mcfg.vocab_size).centers)).eval()
    params = sum(q.numel() for q in model.parameters())
    print(f"preset {args.preset}: {params} parameters, vocabulary {mcfg.vocab_size}, torch threads {torch.get_num_threads()}")
    rows = []
    for batch in (1, 16):
        r = bench_inference(model, data, batch, calls=200 if batch == 1 else 50, repeats=args.repeats)
        ratio = [o / b for o, b in zip(r["ours_ms"], r["bare_ms"])]
        rows.append((f"inference b{batch} (ms/call)", *_fmt(r["ours_ms"], 3), *_fmt(r["bare_ms"], 3), *_fmt(ratio)))
    r = bench_training(mcfg, data, preset.pretrain, args.repeats)
    ratio = [o / b for o, b in zip(r["ours"], r["bare"])]
    rows.append((f"training b{preset.pretrain.batch_size} (samples/s)", *_fmt(r["ours"], 0), *_fmt(r["bare"], 0), *_fmt(ratio)))
    print("| what | ours median | ours min–max | bare median | bare min–max | ours ÷ bare (median, min–max) |")
    print("|---|---|---|---|---|---|")
    for name, om, omm, bm, bmm, rm, rmm in rows:
        print(f"| {name} | {om} | {omm} | {bm} | {bmm} | {rm} ({rmm}) |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
