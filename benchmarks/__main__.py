"""The benchmark suite: one run, one machine, every figure against its baseline of the same run.

    python -m benchmarks [--policy results/checkpoints/il] [--quick] [--only collect,learner,...]
                         [--out benchmarks/RESULTS.md]

Sections (each also runs alone as ``python -m benchmarks.NAME``):

* ``collect``   env steps/s: the bare simulator, our collection, RLlib's EnvRunners; 1 and 2 actors;
                and where a collection step's time goes
* ``inference`` the policy's forward pass: ONNX Runtime against eager PyTorch, batch 1 / 16 / 64
* ``learner``   DAgger / SimPO samples/s against a bare PyTorch loop; weight broadcast to all actors
* ``store``     replay store write / read MB/s against plain file I/O of the same bytes
* ``evaluation`` test routes per minute, 1 and 2 workers
* ``memory``    peak RSS of every process of a real 3-round run, per round
* ``load``      one collection round with 16 rollout actors on this machine's cores against 2:
                back-pressure, store latency, peak RSS
* ``mainjob``   the main job's stages at a reduced scale against the previous code (a git worktree),
                interleaved in the same run

``--quick`` runs the same table with short budgets (under 10 minutes on 2 cores, half of it the main job's two runs); the full run
writes ``--out`` (default ``benchmarks/RESULTS.md``) and, beside it, its targets table as
``targets.json`` (one record per target: name, goal, measured, met); a quick run writes only when
``--out`` is given.
RLlib's rows need the optional ``bench`` dependency group (``pip install -e '.[bench]'``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path

from benchmarks.common import Section, table

SECTIONS = ("collect", "inference", "learner", "store", "evaluation", "memory", "load", "mainjob")
# per section: (full budget, quick budget) keyword arguments
BUDGETS = {
    "collect": ({"steps": 1000, "repeats": 5, "envs": (1, 4, 16)},
                {"steps": 150, "repeats": 2, "envs": (16,), "peer_envs": (16,)}),  # the targets' envs only
    "inference": ({"calls": 20, "repeats": 5}, {"calls": 8, "repeats": 3}),
    "learner": ({"samples": 4096, "repeats": 3, "actors": (2, 8)}, {"samples": 384, "repeats": 3, "actors": (2,)}),
    "store": ({"segments": 400, "repeats": 5}, {"segments": 100, "repeats": 3}),
    "evaluation": ({"routes": 14, "repeats": 3}, {"routes": 3, "repeats": 2}),
    "memory": ({"rounds": 3, "samples": 300, "eval_routes": 7, "demos": 600},
               {"rounds": 3, "samples": 40, "eval_routes": 1, "demos": 200}),
    "load": ({"actors": 16, "samples": 600}, {"actors": 4, "samples": 60}),
    "mainjob": ({"repeats": 1}, {"demos": 300, "samples": 30, "eval_routes": 1}),
}
ROOT = Path(__file__).resolve().parents[1]


def run_section(name: str, policy: str, quick: bool) -> list[Section]:
    kw = BUDGETS[name][quick]
    if name == "collect":
        from benchmarks.collect import breakdown, section

        return [section(policy, **kw), *(breakdown(policy, 2 * kw["steps"], max(kw["envs"]), kw["repeats"], backend)
                                         for backend in ("eager", "onnx"))]
    if name == "learner":
        from benchmarks.learner import section

        return [section("default", **kw)]
    if name == "mainjob":
        from benchmarks.mainjob import section

        return [section(**kw)]
    elif name == "inference":
        from benchmarks.inference import section
    elif name == "store":
        from benchmarks.store import section
    elif name == "evaluation":
        from benchmarks.evaluation import section
    elif name == "load":
        from benchmarks.load import section
    else:
        from benchmarks.memory import section
    return [section(policy, **kw)]


def machine() -> str:
    import ray
    import torch

    from benchmarks import rllib

    peer = "not installed" if rllib.available() else "installed"
    return (f"{os.cpu_count()} CPUs ({platform.processor() or platform.machine()}), Python "
            f"{platform.python_version()}, torch {torch.__version__} ({torch.get_num_threads()} threads by default), "
            f"Ray {ray.__version__}, RLlib {peer}")


def report(sections: list[Section], command: str, seconds: float, quick: bool, host: str) -> str:
    targets = [t for s in sections for t in s.targets]
    out = ["# Benchmark results", "",
           f"Produced by `{command}` in {seconds / 60:.1f} min on: {host}." +
           (" **Quick budgets** (short runs): read the ratios only." if quick else ""), "",
           "Absolute figures swing 20–40 % on these machines within minutes; every ratio is measured in the "
           "same run, per repeat, and the table gives its median (min–max).", "",
           "## Targets (the performance issue)", "", table(["what", "goal", "measured", ""], [t.row() for t in targets])]
    for s in sections:
        out += ["", s.markdown()]
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    p.add_argument("--policy", default=str(ROOT / "results" / "checkpoints" / "il"), help="checkpoint directory")
    p.add_argument("--quick", action="store_true", help="short budgets (under 10 minutes)")
    p.add_argument("--only", default=",".join(SECTIONS), help=f"comma-separated sections of {', '.join(SECTIONS)}")
    p.add_argument("--out", default=None, help="Markdown report (full run: benchmarks/RESULTS.md)")
    args = p.parse_args(argv)
    names = [n.strip() for n in args.only.split(",") if n.strip()]
    unknown = sorted(set(names) - set(SECTIONS))
    if unknown:
        p.error(f"--only: unknown section(s) {unknown}; known: {', '.join(SECTIONS)}")
    if not (Path(args.policy) / "model.safetensors").is_file():
        p.error(f"--policy {args.policy}: no model.safetensors (a checkpoint directory, e.g. results/checkpoints/il)")
    os.environ.setdefault("RAY_DEDUP_LOGS", "1")
    host = machine()  # before any section changes torch's thread count
    t0 = time.perf_counter()
    sections = []
    for i, name in enumerate(names, 1):
        print(f"[{i}/{len(names)}] {name} …", flush=True)
        s0 = time.perf_counter()
        done = run_section(name, args.policy, args.quick)
        sections += done
        print("\n\n".join(d.markdown() for d in done), f"\n({name}: {time.perf_counter() - s0:.0f} s)\n", flush=True)
    command = "python -m benchmarks " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    text = report(sections, command.strip(), time.perf_counter() - t0, args.quick, host)
    print(text)
    out = args.out or (None if args.quick else str(ROOT / "benchmarks" / "RESULTS.md"))
    if out:
        Path(out).write_text(text)
        targets = Path(out).with_name("targets.json")
        targets.write_text(json.dumps([t.record() for s in sections for t in s.targets], indent=1) + "\n")
        print(f"written: {out}, {targets}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
