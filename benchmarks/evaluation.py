"""Closed-loop evaluation throughput: test routes per minute with 1 and 2 workers.

    python -m benchmarks.evaluation --policy CKPT_DIR [--routes 8] [--repeats 3]

``takead eval``'s route worker on the first ``--routes`` test routes (interleaved over scenario
types): in process, and as 2 Ray actors fed by an ``ActorPool`` (what ``takead eval --workers 2``
does), started and warmed before the timed runs; env steps/s counts the policy steps of every route.
"""

from __future__ import annotations

import argparse
import time

from actors.policies import policy_spec
from benchmarks.common import Figure, Section, ratios
from takead.evaluate import RouteWorker
from takead.policy.checkpoint import load_checkpoint
from takead.scenarios import split_routes


def section(policy: str, routes: int = 8, repeats: int = 3, log=print) -> Section:
    from learner.roles import RayPool

    specs = split_routes("test", n=routes)
    perception = load_checkpoint(policy).observation
    args = (policy_spec(policy), perception)
    t0 = time.perf_counter()
    pool = RayPool(RouteWorker, [args] * 2)
    for _ in range(2):  # started and warm (the policy loaded)
        pool.submit((0, specs[0]))
    while pool.has_next():
        pool.get_next_unordered()
    startup = time.perf_counter() - t0
    local = RouteWorker(*args)
    local.run((0, specs[0]))

    def on_pool() -> list:
        for item in enumerate(specs):
            pool.submit(item)
        done = dict(pool.get_next_unordered() for _ in specs)
        return [done[i] for i in range(len(specs))]

    runners = {1: lambda: [local.run(item)[1] for item in enumerate(specs)], 2: on_pool}
    figs: dict[int, tuple[Figure, Figure]] = {w: (Figure(), Figure()) for w in runners}
    for rep in range(repeats):
        for w, go in runners.items():
            t0 = time.perf_counter()
            logs = go()
            dt = time.perf_counter() - t0
            bad = [f"{g.scenario}#{g.seed}: {g.error.splitlines()[0]}" for g in logs if g.ended == "error"]
            if bad:
                raise RuntimeError(f"evaluation failed on {bad}")
            figs[w][0].add(60 * len(logs) / dt)
            figs[w][1].add(sum(len(g.ego_x) for g in logs) / dt)
        log(f"  eval repeat {rep + 1}/{repeats}: " + ", ".join(f"{w} worker(s) {figs[w][0].values[-1]:.1f} routes/min"
                                                            for w in figs))
    pool.close()
    rows = []
    for w, (rpm, sps) in figs.items():
        scale = ratios(rpm, figs[1][0]).fmt(2) if w > 1 else "—"
        rows.append([f"{w} worker{'s' * (w > 1)}", rpm.fmt(1), sps.fmt(0), scale])
    return Section(
        "Evaluation: test routes per minute",
        f"`takead eval`'s route worker (`RouteWorker.run`: policy, infraction monitor, metrics log) on the first "
        f"{routes} test routes (interleaved over scenario types), {repeats} runs; 1 worker in process, 2 as Ray "
        f"actors fed by an `ActorPool`, as `takead eval --workers 2` does. Start-up of the 2 workers (Ray actors, "
        f"policy loaded, first route) took {startup:.1f} s, outside the figures.",
        ["workers", "routes/min", "env steps/s (all workers)", "÷ 1 worker"], rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", required=True)
    p.add_argument("--routes", type=int, default=8)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    print(section(args.policy, args.routes, args.repeats).markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
