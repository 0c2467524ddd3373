"""The evaluation's noise floor (printed beside every screen in results/README.md): how far
closed-loop DS moves when a checkpoint's weights move by a negligible amount.

Each copy multiplies every weight by ``1 + scale · ε`` (ε standard normal, its own seed per copy);
the copies and the checkpoint itself are evaluated on the same routes. The spread of their DS —
and each copy's paired ΔDS against the checkpoint — is the floor a setting's gain must exceed
before a one-seed screen may rank it.

Resumable: every copy and evaluation is written under ``out`` and skipped when it is already there.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from takead.breakdown import paired_interval
from takead.evaluate import evaluate_to_file
from takead.io import write_json
from takead.policy.checkpoint import load_checkpoint, save_checkpoint
from takead.workers import PoolFactory, local_pool


def perturbed(ckpt_dir: str | Path, out: Path, scale: float, seed: int) -> Path:
    """A copy of the checkpoint with each weight × (1 + scale · N(0, 1)), written to ``out``."""
    if (out / "config.json").is_file():
        return out
    ckpt = load_checkpoint(ckpt_dir)
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in ckpt.model.named_parameters():
            p.mul_(1.0 + scale * torch.randn(p.shape, generator=gen, dtype=p.dtype))
    meta = {**ckpt.meta, "perturbed": {"from": str(ckpt_dir), "scale": scale, "seed": seed}}
    save_checkpoint(out, replace(ckpt, meta=meta))
    return out


def noise_floor(ckpt_dir: str, specs: list, out: str | Path, copies: int = 5, scale: float = 1e-6,
                workers: int = 1, pools: PoolFactory = local_pool, split: str = "val", log=print) -> dict:
    """Evaluate ``ckpt_dir`` and ``copies`` perturbed copies of it on ``specs``; ``out/floor.json``."""
    from takead.actors.policies import policy_spec

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    docs = {}
    for k in range(copies + 1):
        name = "original" if k == 0 else f"copy-{k}"
        path = out / f"eval-{name}.json"
        if not path.is_file():
            ckpt = ckpt_dir if k == 0 else str(perturbed(ckpt_dir, out / name, scale, seed=k))
            log(f"noise floor: evaluating {name} on {len(specs)} {split} routes")
            evaluate_to_file(policy_spec(ckpt), specs, path, workers, pools, {"split": split, "copy": name})
        docs[name] = json.loads(path.read_text())
    floor = summarize(docs, scale)
    floor.update({"checkpoint": ckpt_dir, "split": split, "routes": len(specs)})
    write_json(out / "floor.json", floor)
    return floor


def summarize(docs: dict[str, dict], scale: float) -> dict:
    """The DS/SR of each evaluation, their spread, and each copy's paired ΔDS against the original."""
    ds = {k: d["ds"] for k, d in docs.items()}
    base = docs["original"]
    deltas = {k: d["ds"] - base["ds"] for k, d in docs.items() if k != "original"}
    values = np.array(list(ds.values()))
    return {
        "scale": scale, "ds": ds, "sr": {k: d["sr"] for k, d in docs.items()},
        "ds_std": float(values.std(ddof=1)) if len(values) > 1 else 0.0,
        "ds_range": float(values.max() - values.min()),
        "delta": deltas,
        "delta_abs_max": max((abs(v) for v in deltas.values()), default=0.0),
        "delta_interval": {k: list(paired_interval(base, d)) for k, d in docs.items() if k != "original"},
    }


def markdown(floor: dict) -> str:
    lines = [f"Noise floor of `{floor['checkpoint']}` on {floor['routes']} {floor['split']} routes (weights × "
             f"(1 + {floor['scale']:g}·ε)): DS sd {floor['ds_std']:.2f}, range {floor['ds_range']:.2f}, "
             f"largest |ΔDS| of a copy {floor['delta_abs_max']:.2f}.", "",
             "| evaluation | DS | SR (%) | ΔDS vs original [95 % by route] |", "|---|---|---|---|"]
    for k, v in floor["ds"].items():
        d = floor["delta"].get(k)
        ci = floor["delta_interval"].get(k)
        cell = "—" if d is None else f"{d:+.2f} [{ci[0]:+.2f}, {ci[1]:+.2f}]"
        lines.append(f"| {k} | {v:.2f} | {floor['sr'][k]:.1f} | {cell} |")
    return "\n".join(lines) + "\n"
