"""Learner throughput (DAgger, SimPO) against a bare PyTorch loop, and weight broadcast time.

    python -m benchmarks.learner [--preset default] [--samples 4096] [--repeats 3] [--actors 2]

Same model (the preset's size), same synthetic samples, same run:

* DAgger / SimPO: :class:`learner.learner.Learner` (shuffled gathers from ``SampleTensors``, the
  losses, clipping, metrics, version lag) vs a bare loop (batches sliced beforehand, the same loss
  function, backward, AdamW step);
* broadcast: ``ray.put`` of the packed weights once, then every actor loading that one reference
  (``PolicyNet.load_state``), until all have acknowledged.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import ray
import torch

from benchmarks.policy import synthetic
from learner.learner import Learner
from takead.config import LearnerConfig, ObservationConfig
from takead.policy.checkpoint import Checkpoint, pack_checkpoint, unpack_checkpoint
from takead.policy.model import DrivingModel
from takead.policy.vocab import Vocabulary
from takead.presets import load_preset
from takead.runtime import init_ray


class WeightsActor:
    """An actor holding a policy, as a rollout actor does (without its envs)."""

    def __init__(self, packed: dict):
        from takead.policy.agent import PolicyConfig, PolicyNet

        torch.set_num_threads(1)
        self.net = PolicyNet(unpack_checkpoint(packed), PolicyConfig())

    def load(self, version: int, blob: bytes) -> int:
        from safetensors.torch import load

        self.net.load_state(version, load(blob))
        return version


def bare_loop(model, batches, loss_fn, lr) -> float:
    opt = torch.optim.AdamW(model.parameters(), lr=lr)
    model.train()
    t0 = time.perf_counter()
    n = 0
    for b in batches:
        loss, _ = loss_fn(b)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        n += len(b.plan)
    return n / (time.perf_counter() - t0)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="default")
    p.add_argument("--samples", type=int, default=4096)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--actors", type=int, default=2)
    args = p.parse_args(argv)
    preset = load_preset(args.preset)
    mcfg = preset.model
    data = synthetic(args.samples, mcfg)
    vocab = torch.from_numpy(Vocabulary.fit(data.data["expert/plan"].numpy(), mcfg.vocab_size).centers)
    cfg = LearnerConfig(**{**preset.learner.__dict__, "dagger_epochs": 1, "simpo_epochs": 1, "device": "cpu"})
    batches = [data.batch(np.arange(i, min(i + cfg.batch_size, len(data)))) for i in range(0, len(data), cfg.batch_size)]

    def fresh(seed):
        torch.manual_seed(seed)
        return DrivingModel(mcfg, vocab)

    rows = {}
    for rep in range(args.repeats + 1):  # the first round warms up
        for stage in ("dagger", "simpo"):
            learner = Learner(Checkpoint(fresh(rep), ObservationConfig()), cfg)
            ours = getattr(learner, stage)(data)["samples_per_s"]
            ref = Learner(Checkpoint(fresh(rep), ObservationConfig()), cfg)  # its loss code on the bare model
            bare = bare_loop(ref.model, batches, getattr(ref, f"{stage}_loss"),
                             cfg.dagger_lr if stage == "dagger" else cfg.simpo_lr)
            if rep:
                rows.setdefault(stage, []).append((ours, bare))
    init_ray(num_cpus=max(args.actors, 1))
    ckpt = Checkpoint(fresh(0), ObservationConfig())
    packed = pack_checkpoint(ckpt)
    actors = [ray.remote(num_cpus=1)(WeightsActor).remote(packed) for _ in range(args.actors)]
    ray.get([a.load.remote(0, packed["weights"]) for a in actors])
    times = []
    for v in range(1, args.repeats + 2):
        t0 = time.perf_counter()
        ref = ray.put(packed["weights"])  # once, whatever the number of actors
        ray.get([a.load.remote(v, ref) for a in actors])
        times.append(time.perf_counter() - t0)
    times = times[1:]
    print(f"preset {args.preset}: {sum(q.numel() for q in ckpt.model.parameters())} parameters, "
          f"batch {cfg.batch_size}, {args.samples} samples, torch threads {torch.get_num_threads()}")
    print("| what | ours samples/s (median, min–max) | bare samples/s (median, min–max) | ours ÷ bare |")
    print("|---|---|---|---|")
    for stage, pairs in rows.items():
        o, b = [x for x, _ in pairs], [y for _, y in pairs]
        r = [x / y for x, y in pairs]
        print(f"| {stage} | {statistics.median(o):.0f} ({min(o):.0f}–{max(o):.0f}) | "
              f"{statistics.median(b):.0f} ({min(b):.0f}–{max(b):.0f}) | {statistics.median(r):.2f} "
              f"({min(r):.2f}–{max(r):.2f}) |")
    print(f"| broadcast to {args.actors} actors | {1000 * statistics.median(times):.1f} ms median "
          f"({1000 * min(times):.1f}–{1000 * max(times):.1f}), {len(packed['weights']) / 1e6:.2f} MB | | |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
