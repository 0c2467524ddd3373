"""The paper's own bookkeeping: its post-optimisation settings (``takead-paper``'s row, Table V)
and Table IV's variants of a checkpoint's driving config (``takead eval --ablation``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields

from takead.config import LearnerConfig, TakeoverConfig
from takead.errors import InputError
from takead.evaluate import evaluate, report
from takead.policy import checkpoint_policy, is_checkpoint
from takead.presets import Preset, _yaml_value
from takead.workers import PoolFactory, local_pool

# The paper's post-optimisation (Algorithm 1, Sec. III-C) where a preset may deviate from it: the
# takeover triggers and what a round records (``takeover``), the learner (``learner``, its dataclass
# defaults are the paper's values), and collection only on the scenario types the previous round
# scored below 60 DS. Budgets (rounds, samples per round, actors, model size) stay the preset's.
PAPER_POST: dict[str, object] = {"takeover": TakeoverConfig(), "learner": LearnerConfig(),
                                 "run.collect_below": 60.0}
NOT_PAPER = ("seed", "device")  # per run, not settings of the method


def paper_post_overrides(preset: Preset) -> list[str]:
    """``--set`` overrides turning ``preset``'s post-optimisation into the paper's (``PAPER_POST``):
    one per field that differs, so ``takead-paper`` stays the paper's row whatever the project's
    defaults become, and its ``run.json`` lists exactly what was changed back."""
    out = []
    for key, paper in PAPER_POST.items():
        if isinstance(paper, (TakeoverConfig, LearnerConfig)):
            mine = getattr(preset, key)
            for f in fields(paper):
                if f.name not in NOT_PAPER and getattr(mine, f.name) != getattr(paper, f.name):
                    out.append(f"{key}.{f.name}={_yaml_value(getattr(paper, f.name))}")
        else:
            section, name = key.split(".")
            if getattr(getattr(preset, section), name) != paper:
                out.append(f"{key}={_yaml_value(paper)}")
    return out


ABLATIONS = (  # Table IV: (label, policy config overrides of a checkpoint)
    # the paper's four rows; "hybrid" is its Eq. (10): mean throttle, mean steer, max brake
    ("trajectory only", "mode=trajectory&creeping=false"),
    ("control only", "mode=control&creeping=false"),
    ("hybrid", "mode=hybrid&ensemble=mean&creeping=false"),
    ("hybrid + creeping", "mode=hybrid&ensemble=mean&creeping=true"),
    # the control-layer options measured on val (results/README.md, "Strong imitation"); the
    # defaults keep none of them but the bicycle steer
    ("hybrid + creeping, prefer-trajectory on disagreement", "mode=hybrid&ensemble=prefer-trajectory&creeping=true"),
    ("hybrid + creeping, prefer-control on disagreement", "mode=hybrid&ensemble=prefer-control&creeping=true"),
    ("hybrid + creeping, graded brake", "mode=hybrid&ensemble=mean&creeping=true&follower.brake_model=graded"),
    ("hybrid + creeping, v1 follower steer (lateral)",
     "mode=hybrid&ensemble=mean&creeping=true&follower.steer_model=lateral"),
)
PAPER_ABLATIONS = 4  # the first rows of ABLATIONS are the paper's Table IV


def ablate(checkpoint: str, specs: list, workers: int = 1, pools: PoolFactory = local_pool, split: str = "test",
           log: Callable[[str], None] = lambda s: None, paper_only: bool = False) -> list[dict]:
    """Table IV: the checkpoint with each :data:`ABLATIONS` variant of its driving config (only the
    paper's rows with ``paper_only``); one report per variant (without the per-route records)."""
    if not is_checkpoint(checkpoint):
        raise InputError(f"--policy {checkpoint!r} is not a checkpoint directory")
    rows = []
    for label, query in ABLATIONS[:PAPER_ABLATIONS] if paper_only else ABLATIONS:
        spec = checkpoint_policy(f"{checkpoint}?{query}")
        out = report(spec.name, evaluate(spec, specs, workers, pools), {"variant": label, "split": split})
        log(f"{label}: DS {out['ds']:.2f}, SR {out['sr']:.2f}")
        rows.append({k: v for k, v in out.items() if k != "routes"})
    return rows
