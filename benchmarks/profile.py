"""Where a DAgger training step's time goes, and how close its arithmetic gets to the CPU's.

    python -m benchmarks.profile [--preset default] [--steps 30] [--threads 1 2] [--policy results/checkpoints/il]
                                 [--rollout-steps 300] [--out benchmarks/PROFILE.md]

One :class:`takead.learner.learning.Learner` on synthetic samples of the preset's shapes (the model a round
trains), ``--steps`` DAgger steps under ``torch.profiler`` after a warm-up. Every step is cut into
the parts the learner runs one after the other — batch assembly, the forward pass (each part of the
model timed by hooks on its modules), the losses, backward, gradient clipping and the optimiser —
and the profiler's FLOP count of the matrix products gives the achieved GFLOP/s, set against the
peak of one dense ``float32`` matmul measured in the same run with the same threads. Then where a
rollout actor's env step goes (:func:`benchmarks.collect.breakdown`: the simulator, the policy, the
shadow expert, its risk query, the driver, the rest) with ``--policy``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
from torch.profiler import ProfilerActivity, profile, record_function

from benchmarks.collect import breakdown
from takead.config import LearnerConfig, ObservationConfig
from takead.learner.learning import Learner
from takead.policy.checkpoint import Checkpoint
from takead.policy.dataset import synthetic_samples, vocab_targets
from takead.policy.losses import control_kl, trajectory_kl
from takead.policy.model import DrivingModel
from takead.policy.vocab import Vocabulary
from takead.presets import load_preset

PARTS = {  # the model's modules by the part of the forward pass they belong to
    "encoder: input MLPs": ("ego_in", "agent_in", "lane_in"),
    "encoder: transformer": ("encoder", "enc_norm"),
    "trajectory: queries": ("traj_pos", "traj_cmd"),
    "trajectory: fuse (K queries x scene)": ("traj_fuse",),
    "control: queries + fuse": ("ctrl_cmd", "ctrl_fuse"),
}


def matmul_peak(threads: int, n: int = 1024, repeats: int = 20) -> float:
    """GFLOP/s of a dense n×n float32 matmul with ``threads`` torch threads (the best of ``repeats``)."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2 * n ** 3 / best / 1e9


def _hooks(model: DrivingModel) -> list:
    """Forward hooks that put each part's modules inside a profiler range named after the part."""
    handles, open_ = [], {}
    for part, names in PARTS.items():
        for name in names:
            mod = getattr(model, name)

            def pre(_m, _i, key=(part, name)):
                open_[key] = record_function(f"fwd/{key[0]}")
                open_[key].__enter__()

            def post(_m, _i, _o, key=(part, name)):
                open_.pop(key).__exit__(None, None, None)

            handles += [mod.register_forward_pre_hook(pre), mod.register_forward_hook(post)]
    return handles


def profile_dagger(preset_name: str, steps: int, threads: int, samples: int = 4096) -> dict:
    torch.set_num_threads(threads)
    preset = load_preset(preset_name)
    mcfg = preset.model
    data = synthetic_samples(samples, mcfg)
    vocab = torch.from_numpy(Vocabulary.fit(data.data["expert/plan"].numpy(), mcfg.vocab_size).centers)
    torch.manual_seed(0)
    cfg = LearnerConfig(**{**preset.learner.__dict__, "device": "cpu"})
    learner = Learner(Checkpoint(DrivingModel(mcfg, vocab), ObservationConfig()), cfg)
    model, opt = learner.model, learner.opt
    model.train()
    rng = np.random.default_rng(0)

    def step() -> None:
        with record_function("batch assembly"):
            batch = data.batch(rng.choice(len(data), cfg.batch_size, replace=False), learner.device)
        with record_function("forward"):
            out = model(batch.obs, heads=False, split_queries=cfg.split_queries)
        with record_function("losses"):
            target, nearest = vocab_targets(batch.plan, model.vocab, cfg.target_temperature)
            loss = trajectory_kl(out.traj_logits, target, nearest, batch.weight)[0] + \
                control_kl(out.ctrl_logits, batch.bins, batch.weight)[0]
        with record_function("backward"):
            opt.zero_grad(set_to_none=True)
            loss.backward()
        with record_function("gradient clipping"):
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        with record_function("optimizer"):
            opt.step()

    for _ in range(5):  # warm-up
        step()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    plain = time.perf_counter() - t0
    handles = _hooks(model)
    with profile(activities=[ProfilerActivity.CPU], with_flops=True) as prof:
        for _ in range(steps):
            step()
    for h in handles:
        h.remove()
    times, flops = defaultdict(float), 0.0
    for e in prof.key_averages():
        if e.key in ("batch assembly", "forward", "losses", "backward", "gradient clipping", "optimizer") \
                or e.key.startswith("fwd/"):
            times[e.key] += e.cpu_time_total / 1e6
        flops += e.flops or 0
    return {"preset": preset_name, "threads": threads, "batch": cfg.batch_size, "steps": steps,
            "samples_per_s": steps * cfg.batch_size / plain, "step_ms": 1000 * plain / steps,
            "times": dict(times), "gflop_per_step": flops / steps / 1e9,
            "gflops": flops / steps / 1e9 / (plain / steps), "peak_gflops": matmul_peak(threads),
            "parameters": sum(p.numel() for p in model.parameters())}


def markdown(r: dict) -> str:
    total = sum(v for k, v in r["times"].items() if not k.startswith("fwd/"))
    lines = [f"## DAgger step, preset `{r['preset']}` ({r['parameters']:,} parameters), batch {r['batch']}, "
             f"{r['threads']} torch thread(s)", "",
             f"{r['samples_per_s']:.0f} samples/s ({r['step_ms']:.1f} ms per step, without the profiler); "
             f"{r['gflop_per_step']:.2f} GFLOP per step counted by the profiler (matrix products) = "
             f"**{r['gflops']:.1f} GFLOP/s achieved, {100 * r['gflops'] / r['peak_gflops']:.0f} % of a dense 1024² "
             f"matmul's {r['peak_gflops']:.1f} GFLOP/s** (same threads, same run).", "",
             "| part of the step | share of the step (profiled) |", "|---|---|"]
    for k in ("batch assembly", "forward", "losses", "backward", "gradient clipping", "optimizer"):
        lines.append(f"| {k} | {100 * r['times'].get(k, 0) / total:.1f} % |")
        if k == "forward":
            for part in PARTS:
                lines.append(f"| &nbsp;&nbsp;{part} | {100 * r['times'].get('fwd/' + part, 0) / total:.1f} % |")
    lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="default")
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--policy", default="results/checkpoints/il", help="checkpoint the rollout step drives")
    p.add_argument("--rollout-steps", type=int, default=300, help="env steps of the rollout breakdown (0 = none)")
    p.add_argument("--out", help="write the Markdown here (default: print it)")
    args = p.parse_args(argv)
    command = "python -m benchmarks.profile " + " ".join(argv if argv is not None else sys.argv[1:])
    parts = ["# Profile: a training step and a rollout step", "",
             f"Made by `{command.strip()}` on {os.cpu_count()} CPU(s), torch {torch.__version__}.", ""]
    parts += [markdown(profile_dagger(args.preset, args.steps, t)) for t in args.threads]
    if args.rollout_steps:
        parts.append(breakdown(args.policy, args.rollout_steps, 1, 1).markdown())
    text = "\n".join(parts)
    if args.out:
        Path(args.out).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
