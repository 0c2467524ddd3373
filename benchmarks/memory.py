"""Peak memory (RSS) of every process of a real ``takead run`` over 3 rounds: it must stay flat.

    python -m benchmarks.memory --policy CKPT_DIR [--rounds 3] [--samples 300]

A small but complete run (:func:`takead.run.launch.run`: demos, then per round collection by rollout
actors into the store actor, DAgger + SimPO in the learner actor, evaluation workers) from the
checkpoint, while a sampler polls every process of the local Ray instance twice a second (Ray's
worker processes are titled ``ray::ClassName``) and the driver itself. Each process is put in its
role (its actor class) and round (from the run's ``progress.json``); the table gives each role's
peak RSS per round and the growth from the first round to the last.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import threading
from pathlib import Path

import psutil

from benchmarks.common import Section, Target

ROLES = {"RolloutActor": "rollout actor", "StoreActor": "store", "LearnerActor": "learner",
         "RouteWorker": "evaluation worker", "driver": "driver (takead run)"}


def _round(progress: Path) -> int:
    try:
        done = json.loads(progress.read_text())["done"]
    except (OSError, ValueError, KeyError):
        return 0
    evals = [k for k in done if k.endswith("/eval") and k != "r0/eval"]
    return len(evals) + 1 if "r0/eval" in done else 0


class Sampler(threading.Thread):
    """Peak RSS per (role, round) of the driver and of every ``ray::`` process."""

    def __init__(self, progress: Path, period: float = 0.5):
        super().__init__(daemon=True)
        self.progress, self.period = progress, period
        self.peaks: dict[tuple[str, int], float] = {}
        self.stop = threading.Event()
        self.me = psutil.Process()

    def _sample(self) -> None:
        r = _round(self.progress)
        if r == 0:
            return
        procs = [("driver", self.me)]
        for p in psutil.process_iter(["cmdline"]):
            cmd = p.info.get("cmdline") or []
            if cmd and cmd[0].startswith("ray::"):
                procs.append((cmd[0][5:].split(".")[0].split(":")[0], p))
        for role, p in procs:
            if role not in ROLES:
                continue
            try:
                mb = p.memory_info().rss / 2**20
            except psutil.Error:
                continue
            key = (role, r)
            self.peaks[key] = max(self.peaks.get(key, 0.0), mb)

    def run(self) -> None:
        while not self.stop.wait(self.period):
            self._sample()


def section(policy: str, rounds: int = 3, samples: int = 300, eval_routes: int = 7, demos: int = 600,
            log=print) -> Section:
    from takead.actors.demo import collect_demos
    from takead.config import DemoConfig
    from takead.run.launch import RunRequest, run
    from takead.run.roles.ray_pool import RayPool
    from takead.run.roles.runtime import init_ray

    init_ray(num_cpus=2)
    with tempfile.TemporaryDirectory(prefix="takead-bench-mem-") as tmp:
        init = Path(tmp) / "init"  # a copy: round 0's evaluation writes its eval.json beside the weights
        shutil.copytree(policy, init)
        demo_dir = Path(tmp) / "demos"
        collect_demos(str(demo_dir), DemoConfig(samples=demos, scene=False), 2, pools=RayPool)
        out = Path(tmp) / "run"
        sampler = Sampler(out / "progress.json")
        sampler.start()
        run(RunRequest(str(out), "default", (f"run.samples={samples}", f"run.eval_routes={eval_routes}",
                                             "learner.dagger_epochs=1", "learner.simpo_epochs=1"),
                       rounds=rounds, demos=str(demo_dir), init=str(init)), log=lambda m: None)
        sampler.stop.set()
        sampler.join()
    peaks = sampler.peaks
    rows, targets = [], []
    for role, name in ROLES.items():
        per = [peaks.get((role, r)) for r in range(1, rounds + 1)]
        if not any(per):
            continue
        first, last = per[0], per[-1]
        growth = last / first if first and last else float("nan")
        rows.append([name, *(f"{v:.0f}" if v else "—" for v in per), f"{growth:.2f}"])
        targets.append(Target(f"{name} peak RSS, round {rounds} ÷ round 1", "≤ 1.10", growth, growth <= 1.10))
    return Section(
        f"Memory: peak RSS (MiB) per round over {rounds} rounds",
        f"A complete `takead run` from the checkpoint ({demos} demo samples, {samples} takeover samples per round, "
        f"one DAgger and one SimPO epoch, {eval_routes} evaluation routes per round, 2 rollout actors), every "
        "process sampled twice a second. Rollout actors, the learner and evaluation workers are new processes "
        "each round; the store and the driver live through the run.",
        ["process", *(f"round {r}" for r in range(1, rounds + 1)), f"round {rounds} ÷ round 1"], rows, targets)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", required=True)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--samples", type=int, default=300)
    args = p.parse_args(argv)
    print(section(args.policy, args.rounds, args.samples).markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
