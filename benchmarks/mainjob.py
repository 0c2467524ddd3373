"""The main job, stage by stage, at a reduced fixed scale: this working tree against an earlier commit,
interleaved, in one run.

    python -m benchmarks.mainjob [--against 6dd4197] [--repeats 1] [--demos 3000] [--samples 300]
                                 [--eval-routes 14] [--pretrain-epochs 1] [--keep DIR]

Both trees run the README's main job, ``takead run --preset default --actors 2``, for one round
at the same reduced scale (the overrides of :func:`scale_overrides`: the demos, each pre-training stage's
epochs, the round's samples, the val routes; no test evaluation); everything else is each tree's own
preset and code. The earlier commit is checked out as a git worktree and imported through
``PYTHONPATH`` (so its Ray workers import it too). The two run one after the other, and the one that
goes first alternates by repeat, so a machine that slows down mid-run slows both.

Per stage (demos, pre-training, round 0's evaluation, collection, learning, evaluation) the table gives
each tree's seconds (``progress.json``) and sample passes (pre-training: epochs × training samples;
learning: the samples its stages saw, from the checkpoints' meta), and the ratio new ÷ old, per stage
and over the whole job.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from benchmarks.common import ROOT, Figure, Section, Target, print_section, ratios
from benchmarks.trees import check_imports, has_commit, interleaved, scratch_with_worktree

PREVIOUS = "6dd4197"  # the main job before the speed issue (issue 52)
STAGES = ("demos", "pretrain", "r0/eval", "r1/collect", "r1/learn", "r1/eval")
GOAL = 0.50


def scale_overrides(demos: int, samples: int, eval_routes: int, pretrain_epochs: int) -> list[str]:
    """The reduced scale, the same for both trees (fields both commits' configs have)."""
    epochs = [f"pretrain.{s}_epochs={pretrain_epochs}" for s in ("perception", "trajectory", "control")]
    return [f"demos.samples={demos}", *epochs, f"run.samples={samples}", f"run.eval_routes={eval_routes}",
            "run.test_chosen=false"]


@dataclass
class Tree:
    """One checkout the job runs from: its root (imported through PYTHONPATH) and its label."""

    label: str
    root: Path
    seconds: dict[str, Figure] = field(default_factory=lambda: {s: Figure() for s in STAGES})
    passes: dict[str, Figure] = field(default_factory=lambda: {s: Figure() for s in STAGES})
    total: Figure = field(default_factory=Figure)


def run_job(tree: Tree, out: Path, overrides: list[str], log: Path) -> None:
    """The main job of ``tree`` into ``out``; its output to ``log``; an error names the tree and the log."""
    env = {**os.environ, "PYTHONPATH": str(tree.root), "RAY_DEDUP_LOGS": "1"}
    check_imports(tree.label, tree.root, env)
    cmd = [sys.executable, "-m", "takead", "run", "--preset", "default", "--rounds", "1", "--actors", "2",
           "--out", str(out), *(a for o in overrides for a in ("--set", o))]
    with open(log, "w") as f:
        done = subprocess.run(cmd, cwd=tree.root, env=env, stdout=f, stderr=subprocess.STDOUT)
    if done.returncode:
        raise RuntimeError(f"{tree.label}: `{' '.join(cmd)}` exited {done.returncode}; see {log}")


def stage_passes(out: Path) -> dict[str, float]:
    """Sample passes of the stages that learn, from the run's checkpoints."""
    il = json.loads((out / "round-00" / "config.json").read_text())["meta"]
    pre = sum(s["epochs"] for s in il["stages"].values()) * il["train_samples"]
    losses = json.loads((out / "round-01" / "config.json").read_text())["meta"]["losses"]
    return {"pretrain": float(pre), "r1/learn": float(sum(m.get("samples", 0) for m in losses.values()))}


def measure(tree: Tree, out: Path, overrides: list[str]) -> None:
    run_job(tree, out, overrides, out.with_suffix(".log"))
    seconds = json.loads((out / "progress.json").read_text())["seconds"]
    passes = stage_passes(out)
    for s in STAGES:
        tree.seconds[s].add(seconds[s])
        tree.passes[s].add(passes.get(s, 0.0))
    tree.total.add(sum(seconds[s] for s in STAGES))


def section(against: str = PREVIOUS, repeats: int = 1, demos: int = 3000, samples: int = 300, eval_routes: int = 14,
            pretrain_epochs: int = 1, keep: str | None = None) -> Section:
    overrides = scale_overrides(demos, samples, eval_routes, pretrain_epochs)
    title = "Main job against the previous code (same run)"
    if not has_commit(against):
        return Section(title, f"Not measured: this checkout has no commit {against} (a shallow clone? "
                              "`git fetch --unshallow`).", ["stage"])
    new = Tree("working tree", ROOT)
    with scratch_with_worktree(against, keep, "takead-bench-mainjob-") as (tmp, old_root):
        old = Tree(f"{against} (previous)", old_root)
        for rep, name, tree in interleaved(old, new, repeats):
            measure(tree, tmp / f"{name}-{rep}", overrides)
    rows = []
    for s in STAGES:
        ratio = ratios(new.seconds[s], old.seconds[s])
        rows.append([s, old.seconds[s].fmt(), new.seconds[s].fmt(), ratio.fmt(2),
                     old.passes[s].fmt(0) if old.passes[s].median else "—",
                     new.passes[s].fmt(0) if new.passes[s].median else "—"])
    whole = ratios(new.total, old.total)
    rows.append(["**the job**", old.total.fmt(), new.total.fmt(), f"**{whole.fmt(2)}**", "", ""])
    return Section(
        title,
        f"`takead run --preset default --rounds 1 --actors 2` at a reduced scale "
        f"(`{' '.join(overrides)}`), {repeats} repeat(s), the previous code ({against}) from a git worktree, "
        "the order alternating by repeat. Seconds per stage from each run's progress.json; sample passes "
        "from its checkpoints.",
        ["stage", f"{against} s", "this tree s", "new ÷ old", f"{against} sample passes", "this tree sample passes"],
        rows, [Target("main job ÷ previous code, same run", f"≤ {GOAL:.2f}", whole.median, whole.median <= GOAL)])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.mainjob", description=__doc__.splitlines()[0])
    p.add_argument("--against", default=PREVIOUS, help="the earlier commit (default: %(default)s)")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--demos", type=int, default=3000, help="demonstration samples")
    p.add_argument("--samples", type=int, default=300, help="the round's takeover samples")
    p.add_argument("--eval-routes", type=int, default=14, help="val routes of each evaluation (spread over types)")
    p.add_argument("--pretrain-epochs", type=int, default=1, help="epochs of each pre-training stage")
    p.add_argument("--keep", default=None, help="keep the runs and their logs in this directory")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error(f"--repeats must be >= 1, got {args.repeats}")
    s = section(args.against, args.repeats, args.demos, args.samples, args.eval_routes, args.pretrain_epochs, args.keep)
    return print_section(s)


if __name__ == "__main__":
    raise SystemExit(main())
