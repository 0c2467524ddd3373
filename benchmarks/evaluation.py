"""Closed-loop evaluation throughput: test routes per minute, 1 and 2 workers, one route at a time
against routes driven side by side (batched policy forward).

    python -m benchmarks.evaluation --policy CKPT_DIR [--routes 14] [--repeats 3] [--batch 8]

``takead eval``'s path (:func:`takead.evaluate.evaluate`) on the first ``--routes`` test routes
(interleaved over scenario types): 1 worker in process, 2 as Ray actors fed by an ``ActorPool``
(what ``takead eval --workers 2`` does), started and warmed before the timed runs; batch 1 (each
route alone, as before batched evaluation) and ``--batch`` in the same repeat. The two runs must
give the same report (the benchmark fails otherwise); env steps/s counts the policy steps of every route.
"""

from __future__ import annotations

import argparse
import json
import time

from benchmarks.common import Figure, Section, Target, ratios
from takead.actors.policies import policy_spec
from takead.evaluate import RouteWorker, evaluate, report
from takead.policy.checkpoint import load_checkpoint
from takead.scenarios import split_routes
from takead.workers import LocalPool


class _Kept:
    """A started pool that outlives :func:`evaluate`'s ``close`` (so the timed runs reuse it)."""

    def __init__(self, pool):
        self.pool = pool

    def submit(self, item) -> None:
        self.pool.submit(item)

    def has_next(self) -> bool:
        return self.pool.has_next()

    def get_next_unordered(self):
        return self.pool.get_next_unordered()

    def close(self) -> None:
        pass


def section(policy: str, routes: int = 14, repeats: int = 3, batch: int = 8, log=print) -> Section:
    from takead.run.roles.ray_pool import RayPool

    specs = split_routes("test", n=routes)
    spec = policy_spec(policy)
    perception = load_checkpoint(policy).observation
    t0 = time.perf_counter()
    pools = {1: _Kept(LocalPool(RouteWorker(spec, perception))), 2: _Kept(RayPool(RouteWorker, [(spec, perception)] * 2))}
    for w, kept in pools.items():  # started and warm (the policy loaded, one route driven)
        for _ in range(w):
            kept.submit((1, [(0, specs[0])]))
        while kept.has_next():
            kept.get_next_unordered()
    startup = time.perf_counter() - t0

    runs = [(w, b) for w in pools for b in (1, batch)]
    figs: dict[tuple[int, int], tuple[Figure, Figure]] = {k: (Figure(), Figure()) for k in runs}
    reference = None  # the first report of the run: 1 worker, batch 1
    for rep in range(repeats):
        for w, b in runs:
            t0 = time.perf_counter()
            logs = evaluate(spec, specs, w, lambda cls, args, kept=pools[w]: kept, perception, batch=b)
            dt = time.perf_counter() - t0
            bad = [f"{g.scenario}#{g.seed}: {g.error.splitlines()[0]}" for g in logs if g.ended == "error"]
            if bad:
                raise RuntimeError(f"evaluation failed on {bad}")
            doc = json.dumps(report(policy, logs), sort_keys=True)
            reference = reference or doc
            if doc != reference:
                raise RuntimeError(f"evaluation with {w} worker(s), batch {b} gave a different report than batch 1")
            figs[w, b][0].add(60 * len(logs) / dt)
            figs[w, b][1].add(sum(len(g.ego_x) for g in logs) / dt)
        log(f"  eval repeat {rep + 1}/{repeats}: " + ", ".join(
            f"{w} worker(s) batch {b} {f[0].values[-1]:.1f} routes/min" for (w, b), f in figs.items()))
    for kept in pools.values():
        kept.pool.close()
    rows, targets = [], []
    for (w, b), (rpm, sps) in figs.items():
        scale = ratios(rpm, figs[1, b][0]).fmt(2) if w > 1 else "—"
        gain = ratios(rpm, figs[w, 1][0])
        rows.append([f"{w} worker{'s' * (w > 1)}", str(b), rpm.fmt(1), sps.fmt(0), scale, gain.fmt(2) if b > 1 else "—"])
        if b > 1:
            targets.append(Target(f"evaluation routes/min, batch {b} ÷ one route at a time ({w} worker{'s' * (w > 1)}), "
                                  "same report", "≥ 1.5", gain.median, gain.median >= 1.5))
    return Section(
        "Evaluation: test routes per minute",
        f"`takead eval`'s path (`evaluate`: policy, infraction monitor, metrics log) on the first {routes} test "
        f"routes (interleaved over scenario types), {repeats} runs; 1 worker in process, 2 as Ray actors fed by an "
        f"`ActorPool`, as `takead eval --workers 2` does; batch 1 drives each route alone (the path before batched "
        f"evaluation), batch {batch} drives up to {batch} routes per worker side by side with one batched policy "
        f"forward per step. Every run's report is byte-identical to batch 1's (checked). Start-up of the "
        f"workers (Ray actors, policy loaded, first route) took {startup:.1f} s, outside the figures.",
        ["workers", "batch", "routes/min", "env steps/s (all workers)", "÷ 1 worker", "÷ batch 1"], rows, targets)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", required=True)
    p.add_argument("--routes", type=int, default=14)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--batch", type=int, default=8)
    args = p.parse_args(argv)
    print(section(args.policy, args.routes, args.repeats, args.batch).markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
