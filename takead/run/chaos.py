"""Kill each component of a running ``takead run`` and check that nothing was lost (``takead chaos``).

:func:`run_chaos` starts ``takead run RUN_ARGS --out OUT`` in its own process (its own local Ray
instance, or the cluster ``RAY_ADDRESS`` names), and SIGKILLs, in turn, while the run goes on:

* ``rollout``: a rollout actor, once the collection has stored samples (the pool replaces it);
* ``store``: the replay store, once more samples were stored (Ray restarts it; it recovers its
  shard, the actors resend what it had not acknowledged);
* ``control``: the pool control (restarted on its state file; the driver's calls wait for it);
* ``learner``: the learner, while it trains (restarted; the round is learned again, deterministically);
* ``driver``: the run's own process, at the next stage, and every process it started (a lost
  machine); then ``takead run --resume OUT`` finishes the run.

With ``TAKEAD_STORE_FAULT=MARKER`` in the environment, the store also kills itself once, right
after a segment's samples are flushed and before its index line (:func:`takead.learner.store.fault_point`):
the window a SIGKILL from outside rarely hits.

Each component is found by its Ray process title (``ray::StoreActor`` ...) among the run's
processes. Then :func:`check_run` checks the invariants: the run completed (every stage, the
summary); every round has its products; the store's index holds each segment once; its counts
equal the samples in the shards, shard by shard; and the samples of every indexed takeover
segment are all in the shards (acknowledged means stored).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import psutil

from takead.data import read_samples
from takead.errors import InputError
from takead.run.directory import eval_name

KILLS = ("rollout", "store", "control", "learner", "driver")
TITLES = {"rollout": "ray::RolloutActor", "store": "ray::StoreActor", "control": "ray::PoolControl",
          "learner": "ray::LearnerActor"}
LEARNER_ALIVE_S = 1.0  # a learner is killed once it has run this long (its round under way)


@dataclass
class Kill:
    """One SIGKILL: what, the process, and where the run was."""

    what: str
    pid: int
    at_s: float
    stage: str
    stored: int | None = None


@dataclass
class ChaosReport:
    out: str
    kills: list[Kill] = field(default_factory=list)
    missed: list[str] = field(default_factory=list)
    """Kills asked for that found no moment to happen (the run ended first)."""
    invariants: dict[str, str] = field(default_factory=dict)
    """Each invariant -> "ok" or what broke it."""
    returncodes: list[int] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.missed and bool(self.invariants) and all(v == "ok" for v in self.invariants.values())

    def to_json(self) -> dict:
        return {**asdict(self), "ok": self.ok}


def _read(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}  # not written yet, or being replaced


def _processes(root: psutil.Process) -> list[psutil.Process]:
    try:
        return [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _titled(procs: list[psutil.Process], title: str) -> list[psutil.Process]:
    out = []
    for p in procs:
        try:
            cmd = " ".join(p.cmdline())
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            continue
        if cmd.startswith(title):
            out.append(p)
    return out


def _kill_all(procs: list[psutil.Process]) -> None:
    for p in procs:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass
    psutil.wait_procs(procs, timeout=30)


def run_chaos(run_args: Sequence[str], out: str | Path, kills: Sequence[str] = KILLS, timeout_s: float = 3600,
              log: Callable[[str], None] = print, poll_s: float = 0.2) -> ChaosReport:
    """Run ``takead run RUN_ARGS --out OUT`` and kill ``kills`` in that order (see the module)."""
    unknown = [k for k in kills if k not in KILLS]
    if unknown or len(set(kills)) != len(kills) or not kills:
        raise InputError(f"--kill: each of {', '.join(KILLS)} at most once, in any order; got {list(kills)}")
    if "--out" in run_args or "--resume" in run_args:
        raise InputError("the run's arguments name neither --out nor --resume: chaos gives --out OUT and resumes itself")
    out = Path(out)
    if out.exists():
        raise InputError(f"{out}: exists; chaos starts a new run there")
    logfile = out.with_name(out.name + ".chaos.log")
    report, t0 = ChaosReport(str(out)), time.time()
    pending = list(kills)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "takead", "run", *run_args, "--out", str(out)]
    with open(logfile, "ab") as sink:
        driver = subprocess.Popen(cmd, stdout=sink, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        root, mark, learner_seen = psutil.Process(driver.pid), None, {}
        log(f"chaos: {' '.join(cmd)} (pid {driver.pid}; its output: {logfile})")
        while driver.poll() is None and pending and time.time() - t0 < timeout_s:
            time.sleep(poll_s)
            progress, status = _read(out / "progress.json"), _read(out / "collect-status.json")
            done = progress.get("done", [])
            collecting = bool(status) and not status.get("done") and status.get("stored", 0) > 0
            stored = status.get("stored", 0) if collecting else None
            what, procs = pending[0], _processes(root)
            victim = None
            if what in ("rollout", "store", "control"):
                # one after another in a collection, each once more samples were stored than at the last kill
                last = report.kills[-1] if report.kills else None
                grown = last is None or last.stored is None or (stored or 0) > last.stored \
                    or str(status.get("round")) != last.stage
                if collecting and grown:
                    victim = next(iter(_titled(procs, TITLES[what])), None)
            elif what == "learner":
                for p in _titled(procs, TITLES["learner"]):
                    learner_seen.setdefault(p.pid, time.time())
                    if time.time() - learner_seen[p.pid] >= LEARNER_ALIVE_S:
                        victim = p
            elif what == "driver":
                mark = mark if mark is not None else len(done)
                if len(done) > mark:  # the next stage under way
                    victim = root
            if victim is None:
                continue
            stage = str(status.get("round")) if what in ("rollout", "store", "control") else (done[-1] if done else "")
            report.kills.append(Kill(what, victim.pid, round(time.time() - t0, 1), stage, stored))
            log(f"chaos: SIGKILL {what} (pid {victim.pid}) at {report.kills[-1].at_s} s, "
                + (f"round {stage} collection, {stored} samples stored" if stored is not None else f"after {stage}"))
            if what == "driver":
                everything = _processes(root)
                driver.kill()  # the machine is gone: the driver (its exit code read here) and every process it started
                driver.wait()
                _kill_all([p for p in everything if p.pid != driver.pid])
                report.returncodes.append(driver.returncode)
                pending.pop(0)
                log(f"chaos: resuming: takead run --resume {out}")
                driver = subprocess.Popen([sys.executable, "-m", "takead", "run", "--resume", str(out)], stdout=sink,
                                          stderr=subprocess.STDOUT, env=env, start_new_session=True)
                root = psutil.Process(driver.pid)
                continue
            victim.send_signal(signal.SIGKILL)
            pending.pop(0)
        try:
            driver.wait(timeout=max(1.0, timeout_s - (time.time() - t0)))
        except subprocess.TimeoutExpired:
            _kill_all(_processes(root))
            driver.wait()
        report.returncodes.append(driver.returncode)
    report.missed = pending
    report.invariants = check_run(out)
    report.seconds = round(time.time() - t0, 1)
    return report


def check_run(out: str | Path) -> dict[str, str]:
    """The invariants of a finished run directory (each ``"ok"`` or what broke it)."""
    out = Path(out)
    res: dict[str, str] = {}
    progress = _read(out / "progress.json")
    run = _read(out / "run.json")
    done = progress.get("done", [])
    cfg = (run.get("config") or {}).get("run", {})
    rounds, split = int(cfg.get("rounds", 0)), cfg.get("eval_split", "val")
    res["completed"] = "ok" if (out / "summary.json").is_file() and "test" in done else \
        f"not finished: done {done}, summary.json {'present' if (out / 'summary.json').is_file() else 'missing'}"
    missing = [f"round-{r:02d}/{name}" for r in range(rounds + 1) for name in
               (["model.safetensors", eval_name(split)] + (["collect.json", "learner.json"] if r else []))
               if not (out / f"round-{r:02d}" / name).is_file()]
    res["rounds complete"] = "ok" if rounds and not missing else f"missing {missing or 'the run config (rounds)'}"
    index = out / "store" / "index.jsonl"
    records = [json.loads(line) for line in index.read_text().splitlines() if line.strip()] if index.is_file() else []
    keys = Counter((r["round"], r["actor"], r["scenario"], r["seed"], r["segment"], r.get("kind", "takeover"))
                   for r in records)
    twice = [k for k, n in keys.items() if n > 1]
    res["each segment indexed once"] = "ok" if records and not twice else (f"indexed twice: {twice[:5]}" if twice
                                                                           else "no index")
    by_shard = Counter()
    for r in records:
        if not r.get("discarded"):
            by_shard[r["shard"]] += r["samples"]
    in_shards, segments = Counter(), Counter()
    for shard in sorted((out / "store").glob("round-*/shard-*.mcap")):
        batch = read_samples(shard)
        rel = str(shard.relative_to(out / "store"))
        in_shards[rel] = len(batch)
        for m in batch.meta:
            if m.get("kind") in ("takeover", "pre"):
                segments[(m["round"], m["actor"], m["scenario"], m["seed"], m["segment"])] += 1
    res["index equals shards"] = "ok" if by_shard == in_shards and by_shard else \
        f"index {dict(by_shard)} vs shards {dict(in_shards)}"
    lost = [(k, n, segments.get(k[:5], 0)) for k, n in
            Counter({(r["round"], r["actor"], r["scenario"], r["seed"], r["segment"]): r["samples"]
                     for r in records if not r.get("discarded") and r.get("kind", "takeover") == "takeover"}).items()
            if segments.get(k[:5], 0) != n]
    res["acknowledged segments stored"] = "ok" if not lost else f"{len(lost)} segments differ (key, indexed, in shards): " \
                                                                f"{lost[:3]}"
    return res
