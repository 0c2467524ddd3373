"""Policy inference: the ONNX Runtime backend against eager PyTorch, batch 1 / 16 / 64.

    python -m benchmarks.inference --policy CKPT_DIR [--repeats 5] [--threads 1]

Both run through :class:`PolicyNet` (numpy observations in, NaN checks, stacking, distributions
and top-1 choices out) on the same checkpoint and the same observations, one thread each (a
rollout actor's setting), alternated per repeat so that each ratio is paired. Before timing, the
two backends' choices are compared on every observation used.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from benchmarks.common import Figure, Section, Target, ratios, shown
from takead.config import PolicyConfig
from takead.policy.agent import PolicyNet
from takead.policy.checkpoint import load_checkpoint
from takead.policy.dataset import synthetic_samples

BATCHES = (1, 16, 64)


def _per_call(net: PolicyNet, obs: list[dict], calls: int) -> float:
    t0 = time.perf_counter()
    for _ in range(calls):
        net(obs)
    return 1000 * (time.perf_counter() - t0) / calls


def section(policy: str, calls: int = 20, repeats: int = 5, threads: int = 1, log=print) -> Section:
    torch.set_num_threads(threads)
    ckpt = load_checkpoint(policy)
    data = synthetic_samples(max(BATCHES), ckpt.model.cfg)
    b = data.batch(np.arange(max(BATCHES)))
    obs = [{k: v[i].numpy() for k, v in b.obs.items()} for i in range(max(BATCHES))]
    nets = {name: PolicyNet(load_checkpoint(policy), PolicyConfig(backend=name, block=0)) for name in ("eager", "onnx")}
    t0 = time.perf_counter()
    first = {name: net(obs) for name, net in nets.items()}  # the onnx one exports here
    export_s = time.perf_counter() - t0
    same = bool((first["eager"].traj_index == first["onnx"].traj_index).all()
                and (first["eager"].bins == first["onnx"].bins).all())
    dlog = max(float(np.abs(np.log(getattr(first["eager"], f)) - np.log(getattr(first["onnx"], f))).max())
               for f in ("traj_probs", "throttle_probs", "brake_probs", "steer_probs"))
    figs = {(n, bs): Figure() for n in nets for bs in BATCHES}
    for rep in range(repeats):
        for bs in BATCHES:
            k = max(2, calls * 16 // max(bs, 16))  # about the same observations per timed run
            for name, net in nets.items():
                net(obs[:bs])  # warm for this shape
                figs[name, bs].add(_per_call(net, obs[:bs], k))
        log(f"  inference repeat {rep + 1}/{repeats}: " + ", ".join(
            f"b{bs} eager {figs['eager', bs].values[-1]:.2f} / onnx {figs['onnx', bs].values[-1]:.2f} ms" for bs in BATCHES))
    rows, targets = [], []
    for bs in BATCHES:
        speedup = ratios(figs["eager", bs], figs["onnx", bs])
        rows.append([f"batch {bs}", figs["eager", bs].fmt(3), figs["onnx", bs].fmt(3), speedup.fmt(2)])
        if bs == 16:
            targets.append(Target("compiled inference ÷ eager, batch 16", "≥ 1.5", speedup.median, speedup.median >= 1.5))
    return Section(
        "Policy inference: ONNX Runtime vs eager PyTorch",
        f"`PolicyNet` on `{shown(policy)}`, {threads} thread(s), ms per call (median, min–max of {repeats} paired repeats). "
        f"First call of the ONNX backend (export + session) took {export_s:.1f} s; on the {max(BATCHES)} observations "
        f"used, max |Δ log-prob| = {dlog:.1e}, top-1 choices {'identical' if same else '**differ**'}.",
        ["batch", "eager (ms/call)", "onnx (ms/call)", "eager ÷ onnx"], rows, targets)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", default="results/checkpoints/il")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--calls", type=int, default=20)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    print(section(args.policy, args.calls, args.repeats, args.threads).markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
