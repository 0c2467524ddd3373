"""More rollout actors than cores: one collection round with N actors against 2 in the same run.

    python -m benchmarks.load --policy CKPT_DIR [--actors 16] [--samples 600]

Each group is one real collection round on a local Ray instance (:func:`takead.run.roles.ray_services.collect_round`:
the store actor, the pool control, N rollout actors with their bounded sinks), Ray given N logical
CPUs on this machine's cores. A sampler polls every process twice a second (peak RSS by role);
the store reports its write latency and every actor the most segments it had awaiting the
store's acknowledgement (back-pressure: never more than ``rollout.max_inflight``). The baseline
(2 actors) runs in the same invocation; ratios are against it.
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

import psutil

from benchmarks.common import Section, Target

ROLES = ("RolloutActor", "StoreActor", "PoolControl")


class Peaks(threading.Thread):
    """Peak RSS (MiB) per role of the ``ray::`` processes and of this driver, and their peak sum."""

    def __init__(self, period: float = 0.5):
        super().__init__(daemon=True)
        self.period, self.stop = period, threading.Event()
        self.peaks: dict[str, float] = {}
        self.total = 0.0
        self.me = psutil.Process()

    def run(self) -> None:
        while not self.stop.wait(self.period):
            total = 0.0
            procs = [("driver", self.me)]
            for p in psutil.process_iter(["cmdline"]):
                cmd = p.info.get("cmdline") or []
                if cmd and cmd[0].startswith("ray::"):
                    procs.append((cmd[0][5:].split(".")[0], p))
            for role, p in procs:
                try:
                    mb = p.memory_info().rss / 2**20
                except psutil.Error:
                    continue
                total += mb
                if role in ROLES or role == "driver":
                    self.peaks[role] = max(self.peaks.get(role, 0.0), mb)
            self.total = max(self.total, total)


def one_round(policy: str, actors: int, samples: int) -> dict:
    """One collection round with ``actors`` rollout actors on a fresh local Ray instance."""
    import ray

    from takead.actors.rollout import RolloutSpec
    from takead.config import RolloutConfig
    from takead.policy.checkpoint import load_checkpoint
    from takead.run.roles.ray_services import RayServices

    ck = load_checkpoint(policy)
    spec = RolloutSpec(RolloutConfig())
    peaks = Peaks()
    with tempfile.TemporaryDirectory(prefix="takead-bench-load-") as tmp:
        services = RayServices(actors, actors, spec.rollout.slots)
        inflight: list[int] = []
        waits: dict[str, int] = {}
        try:
            store = services.open_store(str(Path(tmp) / "store"), ck.replay_schema(), None)
            peaks.start()
            t0 = time.perf_counter()
            status = services.collect(ck, 1, samples, tmp, spec,
                                      lambda st: (inflight.extend(a.get("inflight", 0) for a in st.actors.values()),
                                                  waits.update({k: a.get("sink_waits", 0) for k, a in st.actors.items()})))
            seconds = time.perf_counter() - t0
            figures = store.figures()
        finally:
            peaks.stop.set()
            services.close()
            ray.shutdown()
    return {"actors": actors, "seconds": seconds, "stored": status.stored, "samples_per_s": status.stored / seconds,
            "inflight_max": max(inflight, default=0), "max_inflight": spec.rollout.max_inflight,
            "sink_waits": sum(waits.values()),
            "write_p50_ms": figures.write_p50_ms, "write_max_ms": figures.write_max_ms,
            "peaks": dict(peaks.peaks), "total_mb": peaks.total}


def section(policy: str, actors: int = 16, samples: int = 600, log=print) -> Section:
    runs = [one_round(policy, n, samples) for n in (2, actors)]
    base, big = runs
    rows = []
    for r in runs:
        rows.append([str(r["actors"]), f"{r['stored']}", f"{r['seconds']:.0f}", f"{r['samples_per_s']:.1f}",
                     f"{r['inflight_max']} / {r['max_inflight']}", str(r["sink_waits"]),
                     f"{r['write_p50_ms']:.1f} / {r['write_max_ms']:.0f}",
                     f"{r['peaks'].get('RolloutActor', 0):.0f}", f"{r['peaks'].get('StoreActor', 0):.0f}",
                     f"{r['peaks'].get('driver', 0):.0f}", f"{r['total_mb']:.0f}"])
    targets = [
        Target(f"segments awaiting acknowledgement per actor, x{actors}", f"≤ {big['max_inflight']}",
               big["inflight_max"], big["inflight_max"] <= big["max_inflight"]),
        # waits are back-pressure working (the 2-actor baseline waits too); more of them with more actors
        # would mean the store falls behind
        Target(f"the store keeps up: sink waits, x{actors} ÷ x2", "≤ 1.00", big["sink_waits"] / max(base["sink_waits"], 1),
               big["sink_waits"] <= max(base["sink_waits"], 1)),
        Target(f"rollout actor peak RSS, x{actors} ÷ x2", "≤ 1.10",
               big["peaks"]["RolloutActor"] / base["peaks"]["RolloutActor"],
               big["peaks"]["RolloutActor"] <= 1.10 * base["peaks"]["RolloutActor"]),
    ]
    return Section(
        f"Load: {actors} rollout actors on {psutil.cpu_count()} cores, one round",
        f"One collection round of {samples} takeover samples (the default rollout and takeover settings, this "
        f"checkpoint) with {actors} rollout actors against 2, each on a fresh local Ray instance given as many "
        "logical CPUs as actors. In flight: the most segments one actor had awaiting the store's acknowledgement "
        "(its sink's bound after the slash); sink waits: how often an actor found its bound reached and waited "
        "for the store. RSS peaks in MiB, sampled twice a second; the sum is over every "
        "process of the instance (Ray's own included).",
        ["actors", "stored", "s", "samples/s", "in flight (max / bound)", "sink waits", "store write median / max (ms)",
         "rollout actor RSS", "store RSS", "driver RSS", "all processes RSS"], rows, targets)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", required=True)
    p.add_argument("--actors", type=int, default=16)
    p.add_argument("--samples", type=int, default=600)
    args = p.parse_args(argv)
    s = section(args.policy, args.actors, args.samples)
    print(s.markdown())
    for t in s.targets:
        print(f"- {t.what}: {t.value:.2f} (goal {t.goal}) {'met' if t.met else 'MISSED'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
