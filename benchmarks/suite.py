"""The inner test loop's CPU time: ``pytest -m "not e2e"`` of this working tree against an earlier
commit's, one after the other, in one run.

    python -m benchmarks.suite [--against 6dd4197] [--repeats 1] [--keep DIR]

CPU time is user + sys of **every** process a run starts: pytest, its xdist workers and the Ray daemons
and workers its tests start. Ray's daemons outlive the process that started them, so this process makes
itself their *subreaper* (``prctl(PR_SET_CHILD_SUBREAPER)``): orphans re-parent to it and it reaps them,
which puts their CPU into its ``RUSAGE_CHILDREN``. A run's figure is that counter's growth from before
the run until every descendant is reaped, plus what the processes reaped by a parent that ignores
``SIGCHLD`` used (Ray's workers and actors: :mod:`benchmarks.cpu_sampler`), which no counter holds.
Each tree runs its own tests with its own pytest settings (``pyproject.toml``), its code imported
through ``PYTHONPATH`` (checked); the order alternates by repeat.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import re
import resource
import shlex
import signal
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from benchmarks.common import ROOT, Figure, Section, Target, print_section, ratios
from benchmarks.cpu_sampler import CPUSampler
from benchmarks.trees import check_imports, has_commit, interleaved, scratch_with_worktree

PREVIOUS = "6dd4197"  # the inner loop before the house issue (issue 51)
GOAL = 0.60
PR_SET_CHILD_SUBREAPER = 36
SUITE_MARK = "TAKEAD_SUITE_RUN"  # in the environment of every process a measured run starts
INNER_LOOP = ("-m", "pytest", "-m", "not e2e", "-q", "-p", "no:cacheprovider")


def become_subreaper() -> None:
    """Orphaned descendants re-parent to this process (Linux), so their CPU is counted when reaped."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_CHILD_SUBREAPER) failed: CPU time of orphans would be lost")


def children() -> list[int]:
    """This process's live children (after :func:`become_subreaper`, orphaned descendants included)."""
    me, out = os.getpid(), []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat[stat.rindex(")") + 2:].split()[1]) == me:
                out.append(int(d.name))
    return out


def reap_all(grace: float) -> int:
    """Wait for every child (orphans re-parented here included); those still alive after ``grace``
    seconds are killed. Returns how many had to be killed."""
    deadline, killed = time.monotonic() + grace, 0
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return killed
        if pid:
            continue
        if time.monotonic() > deadline:
            for c in children():
                try:
                    os.kill(c, signal.SIGKILL)
                    killed += 1
                except ProcessLookupError:
                    pass
            deadline = float("inf")
        time.sleep(0.05)


def cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


@dataclass
class Run:
    """One tree's figures over the repeats."""

    label: str
    root: Path
    cpu: Figure = field(default_factory=Figure)
    wall: Figure = field(default_factory=Figure)
    outcome: list[str] = field(default_factory=list)


def measure(cmd: list[str], cwd: Path, env: dict, log: Path, grace: float = 30.0) -> tuple[float, float, int, int]:
    """``cmd`` in ``cwd``: (CPU seconds of it and every descendant, wall seconds, exit code, processes
    killed after it exited). The descendants that a parent ignoring ``SIGCHLD`` leaves to the kernel
    (Ray's workers and actors) never reach ``RUSAGE_CHILDREN``: a :class:`CPUSampler` on a mark in
    their environment adds what they used."""
    become_subreaper()
    if children():
        raise RuntimeError(f"this process already has children {children()}: their CPU would be counted")
    run = uuid.uuid4().hex
    before, t0 = cpu_seconds(), time.perf_counter()
    with CPUSampler(f"{SUITE_MARK}={run}") as sampler, open(log, "w") as f:
        proc = subprocess.Popen(cmd, cwd=cwd, env={**env, SUITE_MARK: run}, stdout=f, stderr=subprocess.STDOUT)
        rc = proc.wait()
        wall = time.perf_counter() - t0
        killed = reap_all(grace)
    return cpu_seconds() - before + sampler.lost(), wall, rc, killed


def summary(log: Path) -> str:
    """pytest's last line (``N passed, M skipped in S s``), or the log's last line."""
    lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    found = [ln for ln in lines if re.search(r"\b(passed|failed|error)", ln) and " in " in ln]
    return (found or lines or ["(no output)"])[-1].strip("= ")


def run_suite(run: Run, log: Path, extra: list[str]) -> None:
    env = {**os.environ, "PYTHONPATH": str(run.root)}
    check_imports(run.label, run.root, env)
    cpu, wall, rc, killed = measure([sys.executable, *INNER_LOOP, *extra], run.root, env, log)
    run.cpu.add(cpu)
    run.wall.add(wall)
    run.outcome.append(f"{summary(log)} (exit {rc}{f', {killed} left-over processes killed' if killed else ''})")


def section(against: str = PREVIOUS, repeats: int = 1, keep: str | None = None, extra: list[str] = ()) -> Section:
    title = "The inner test loop's CPU time against the previous code (same run)"
    if not has_commit(against):
        return Section(title, f"Not measured: this checkout has no commit {against}.", ["tree"])
    new = Run("working tree", ROOT)
    with scratch_with_worktree(against, keep, "takead-bench-suite-") as (tmp, old_root):
        old = Run(f"{against} (previous)", old_root)
        for rep, name, run in interleaved(old, new, repeats):
            run_suite(run, tmp / f"{name}-{rep}.log", list(extra))
    ratio = ratios(new.cpu, old.cpu)
    rows = [[r.label, r.cpu.fmt(), r.wall.fmt(), "; ".join(r.outcome)] for r in (old, new)]
    rows.append(["**new ÷ old**", f"**{ratio.fmt(2)}**", ratios(new.wall, old.wall).fmt(2), ""])
    return Section(
        title,
        f"`python {shlex.join(INNER_LOOP)}` in each tree ({repeats} repeat(s), the order alternating), "
        f"{os.cpu_count()} cores. CPU: user + sys of every process the run started, Ray's daemons included.",
        ["tree", "CPU s", "wall s", "pytest says"], rows,
        [Target("inner loop CPU ÷ previous code, same run", f"≤ {GOAL:.2f}", ratio.median, ratio.median <= GOAL)])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.suite", description=__doc__.splitlines()[0])
    p.add_argument("--against", default=PREVIOUS, help="the earlier commit (default: %(default)s)")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--keep", default=None, help="keep the logs (and the worktree while it runs) in this directory")
    args, extra = p.parse_known_args(argv)
    if args.repeats < 1:
        p.error(f"--repeats must be >= 1, got {args.repeats}")
    s = section(args.against, args.repeats, args.keep, extra)
    return print_section(s)


if __name__ == "__main__":
    raise SystemExit(main())
