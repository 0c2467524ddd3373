"""Learner throughput (DAgger, SimPO) against a bare PyTorch loop, and weight broadcast time.

    python -m benchmarks.learner [--preset default] [--samples 4096] [--repeats 3] [--actors 2 8]

Same model (the preset's size), same synthetic samples, same run:

* DAgger / SimPO: :class:`takead.learner.learning.Learner` (shuffled gathers from ``SampleTensors``, the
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
from takead.config import LearnerConfig, ObservationConfig
from takead.learner.learning import Learner
from takead.policy.checkpoint import Checkpoint, pack_checkpoint, unpack_checkpoint
from takead.policy.dataset import synthetic_samples
from takead.policy.model import DrivingModel
from takead.policy.parallel import layout
from takead.policy.vocab import Vocabulary
from takead.presets import load_preset
from takead.run.roles.runtime import init_ray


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

    threads = torch.get_num_threads()
    processes, own_threads = layout(cfg.processes, threads, torch.device("cpu"))
    # the learner before this issue: the reference query route, one process with every thread
    previous = LearnerConfig(**{**cfg.__dict__, "split_queries": False})
    who = ("ours", "bare", "previous", "processes")
    figs = {(stage, w): Figure() for stage in ("dagger", "simpo") for w in who}
    # data-parallel over one process per thread (learner.processes = 0), started once as a run's is
    par = Learner(Checkpoint(fresh(0), ObservationConfig()), cfg, processes=threads) if threads > 1 else None
    try:
        for rep in range(repeats + 1):  # the first round warms up
            for stage in ("dagger", "simpo"):
                torch.set_num_threads(own_threads)
                with Learner(Checkpoint(fresh(rep), ObservationConfig()), cfg, processes=processes) as ours:
                    rate = getattr(ours, stage)(data)["samples_per_s"]
                torch.set_num_threads(threads)
                ref = Learner(Checkpoint(fresh(rep), ObservationConfig()), cfg)  # its loss code on the bare model
                bare = bare_loop(ref.model, batches, getattr(ref, f"{stage}_loss"),
                                 cfg.dagger_lr if stage == "dagger" else cfg.simpo_lr)
                before = getattr(Learner(Checkpoint(fresh(rep), ObservationConfig()), previous), stage)(data)
                if par is not None:
                    torch.set_num_threads(1)
                    spread = getattr(par, stage)(data)["samples_per_s"]
                    torch.set_num_threads(threads)
                if rep:
                    figs[stage, "ours"].add(rate)
                    figs[stage, "bare"].add(bare)
                    figs[stage, "previous"].add(before["samples_per_s"])
                    if par is not None:
                        figs[stage, "processes"].add(spread)
            log(f"  learner repeat {rep}/{repeats}: dagger {rate:.0f} samples/s")
    finally:
        if par is not None:
            par.close()
        torch.set_num_threads(threads)
    rows, targets = [], []
    for stage in ("dagger", "simpo"):
        r = ratios(figs[stage, "ours"], figs[stage, "bare"])
        gain = ratios(figs[stage, "ours"], figs[stage, "previous"])
        rows.append([f"{stage} (samples/s)", figs[stage, "ours"].fmt(0), figs[stage, "bare"].fmt(0), r.fmt(2),
                     figs[stage, "previous"].fmt(0), gain.fmt(2)])
        targets.append(Target(f"learner {stage} ÷ bare PyTorch loop", "≥ 0.90", r.median, r.median >= 0.9))
        targets.append(Target(f"learner {stage} samples/s ÷ the previous learner (same run)", "≥ 2.0",
                              gain.median, gain.median >= 2.0))
    if par is not None:
        for stage in ("dagger", "simpo"):
            vs_ours = ratios(figs[stage, "processes"], figs[stage, "ours"])
            rows.append([f"{stage} over {threads} processes x 1 thread (samples/s; ÷ ours in the bare columns)",
                         figs[stage, "processes"].fmt(0), figs[stage, "ours"].fmt(0), vs_ours.fmt(2),
                         figs[stage, "previous"].fmt(0), ratios(figs[stage, "processes"], figs[stage, "previous"]).fmt(2)])
            targets.append(Target(f"learner {stage} over {threads} processes ÷ in one process (reported)", "reported",
                                  vs_ours.median, True))
    # FLOP per sample counted by the profiler in one process; achieved = that × the learner's samples/s,
    # against a dense matmul on every thread of the machine (what the learner's processes share)
    prof = profile_dagger(preset_name, steps=3, threads=threads, samples=min(samples, 1024))
    achieved = prof["gflop_per_step"] / prof["batch"] * figs["dagger", "ours"].median
    share = achieved / prof["peak_gflops"]
    rows.append([f"dagger step: GFLOP/s (profiler-counted FLOP × samples/s) ÷ a dense matmul's ({threads} threads)",
                 f"{achieved:.1f}", f"{prof['peak_gflops']:.1f}", f"{share:.2f}", "—", "—"])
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
        f"{samples} synthetic samples, batch {cfg.batch_size}, one epoch per figure. Ours = `Learner.dagger` / "
        f"`Learner.simpo` as the preset runs them ({processes} process(es) of {own_threads} torch thread(s): "
        "`learner.processes`; shuffled gathers, losses, clipping, LR schedule, metrics, version lag); bare = the "
        f"same loss functions over batches sliced beforehand, backward, AdamW, in one process of {threads} "
        "thread(s); previous = `Learner` with `learner.split_queries=false` in one process of "
        f"{threads} thread(s) (the learner before this issue); processes = ours over {threads} data-parallel "
        "processes of one thread each (`learner.processes=0`, `takead/policy/parallel.py`). Broadcast = one "
        "`ray.put` of the safetensors weights, then every actor loading it into its `PolicyNet`, until all "
        "acknowledge.",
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
