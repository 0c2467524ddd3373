"""Learner throughput (DAgger, SimPO) against a bare PyTorch loop, and weight broadcast time.

    python -m benchmarks.learner [--preset default] [--samples 4096] [--repeats 3] [--actors 2 8]

Same model (the preset's size), same synthetic samples, same run:

* DAgger / SimPO: :class:`learner.learner.Learner` (shuffled gathers from ``SampleTensors``, the
  losses, clipping, metrics, version lag) vs a bare loop (batches sliced beforehand, the same loss
  function, backward, AdamW step);
* broadcast: ``ray.put`` of the packed weights once, then every actor loading that one reference
  (``PolicyNet.load_state``), until all have acknowledged.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import ray
import torch

from benchmarks.common import Figure, Section, Target, ratios
from benchmarks.profile import profile_dagger
from learner.learner import Learner
from takead.config import LearnerConfig, ObservationConfig
from takead.policy.checkpoint import Checkpoint, pack_checkpoint, unpack_checkpoint
from takead.policy.dataset import synthetic_samples
from takead.policy.model import DrivingModel
from takead.policy.vocab import Vocabulary
from takead.presets import load_preset
from takead.runtime import init_ray


class WeightsActor:
    """An actor holding a policy, as a rollout actor does (without its envs)."""

    def __init__(self, packed: dict):
        from takead.config import PolicyConfig
        from takead.policy.agent import PolicyNet

        torch.set_num_threads(1)
        self.net = PolicyNet(unpack_checkpoint(packed), PolicyConfig(block=0))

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


def section(preset_name: str = "default", samples: int = 4096, repeats: int = 3, actors: tuple[int, ...] = (2, 8),
            log=print) -> Section:
    preset = load_preset(preset_name)
    mcfg = preset.model
    data = synthetic_samples(samples, mcfg)
    vocab = torch.from_numpy(Vocabulary.fit(data.data["expert/plan"].numpy(), mcfg.vocab_size).centers)
    cfg = LearnerConfig(**{**preset.learner.__dict__, "dagger_epochs": 1, "simpo_epochs": 1, "device": "cpu"})
    batches = [data.batch(np.arange(i, min(i + cfg.batch_size, len(data)))) for i in range(0, len(data), cfg.batch_size)]

    def fresh(seed):
        torch.manual_seed(seed)
        return DrivingModel(mcfg, vocab)

    previous = LearnerConfig(**{**cfg.__dict__, "split_queries": False})  # the learner before the split route
    figs = {(stage, who): Figure() for stage in ("dagger", "simpo") for who in ("ours", "bare", "previous")}
    for rep in range(repeats + 1):  # the first round warms up
        for stage in ("dagger", "simpo"):
            learner = Learner(Checkpoint(fresh(rep), ObservationConfig()), cfg)
            ours = getattr(learner, stage)(data)["samples_per_s"]
            ref = Learner(Checkpoint(fresh(rep), ObservationConfig()), cfg)  # its loss code on the bare model
            bare = bare_loop(ref.model, batches, getattr(ref, f"{stage}_loss"),
                             cfg.dagger_lr if stage == "dagger" else cfg.simpo_lr)
            before = getattr(Learner(Checkpoint(fresh(rep), ObservationConfig()), previous), stage)(data)["samples_per_s"]
            if rep:
                figs[stage, "ours"].add(ours)
                figs[stage, "bare"].add(bare)
                figs[stage, "previous"].add(before)
        log(f"  learner repeat {rep}/{repeats}: dagger {ours:.0f} samples/s")
    rows, targets = [], []
    for stage in ("dagger", "simpo"):
        r = ratios(figs[stage, "ours"], figs[stage, "bare"])
        gain = ratios(figs[stage, "ours"], figs[stage, "previous"])
        rows.append([f"{stage} (samples/s)", figs[stage, "ours"].fmt(0), figs[stage, "bare"].fmt(0), r.fmt(2),
                     figs[stage, "previous"].fmt(0), gain.fmt(2)])
        targets.append(Target(f"learner {stage} ÷ bare PyTorch loop", "≥ 0.90", r.median, r.median >= 0.9))
        targets.append(Target(f"learner {stage} samples/s ÷ the previous learner (same run)", "≥ 2.0",
                              gain.median, gain.median >= 2.0))
    prof = profile_dagger(preset_name, steps=3, threads=torch.get_num_threads(), samples=min(samples, 1024))
    share = prof["gflops"] / prof["peak_gflops"]
    rows.append(["dagger step: GFLOP/s (profiler-counted) ÷ a dense matmul's", f"{prof['gflops']:.1f}",
                 f"{prof['peak_gflops']:.1f}", f"{share:.2f}", "—", "—"])
    targets.append(Target("learner GFLOP/s ÷ matmul peak (reported)", "reported", share, True))
    init_ray(num_cpus=32)  # logical: the weight-holding actors are idle but for the load
    ckpt = Checkpoint(fresh(0), ObservationConfig())
    packed = pack_checkpoint(ckpt)
    mb = len(packed["weights"]) / 1e6
    for n in actors:
        holders = [ray.remote(num_cpus=1)(WeightsActor).remote(packed) for _ in range(n)]
        ray.get([a.load.remote(0, packed["weights"]) for a in holders])
        f = Figure()
        for v in range(1, repeats + 2):
            t0 = time.perf_counter()
            ref = ray.put(packed["weights"])  # once, whatever the number of actors
            ray.get([a.load.remote(v, ref) for a in holders])
            if v > 1:
                f.add(1000 * (time.perf_counter() - t0))
        for a in holders:
            ray.kill(a)
        rows.append([f"broadcast to {n} actors (ms, {mb:.2f} MB)", f.fmt(1), "—", "—", "—", "—"])
        targets.append(Target(f"broadcast to {n} actors (s)", "< 0.5", f.median / 1000, f.median < 500))
    return Section(
        "Learner and weight broadcast",
        f"Preset `{preset_name}` model ({sum(q.numel() for q in ckpt.model.parameters()):,} parameters), "
        f"{samples} synthetic samples, batch {cfg.batch_size}, one epoch per figure, torch threads "
        f"{torch.get_num_threads()}. Ours = `Learner.dagger` / `Learner.simpo` (shuffled gathers, losses, "
        "clipping, LR schedule, metrics, version lag); bare = the same loss functions over batches sliced "
        "beforehand, backward, AdamW; previous = `Learner` with `learner.split_queries=false` (the reference "
        "query route, the learner before it). Broadcast = one `ray.put` of the safetensors weights, then every actor "
        "loading it into its `PolicyNet`, until all acknowledge.",
        ["what", "ours", "bare", "ours ÷ bare", "previous", "ours ÷ previous"], rows, targets)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="default")
    p.add_argument("--samples", type=int, default=4096)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--actors", type=int, nargs="+", default=[2, 8])
    args = p.parse_args(argv)
    print(section(args.preset, args.samples, args.repeats, tuple(args.actors)).markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
