"""Cost of the privileged expert per step and of its collision-risk query.

    python -m benchmarks.expert [--routes-per-type 1] [--repeats 3]

Measured in one run, interleaved: the bare ``env.step`` of the same routes (the baseline), the
expert's whole decision (``Expert.act``, forecast included), the traffic forecast alone, and
``collision_risk`` of a held-control plan and of a trajectory plan given that forecast — on every
scenario type and on highway-env's own ``highway-fast-v0``. Medians over all steps, with the
min–max of the per-repeat medians.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np

from takead.actors.expert import Expert
from takead.actors.forecast import TrafficForecast
from takead.baselines import IDMPolicy
from takead.config import ObservationConfig
from takead.evaluate import ExternalSpec, make_external_env
from takead.scenarios import SCENARIOS, RouteSpec, make_env

STRAIGHT = np.array([[7.5 * k, 0.0] for k in range(1, 7)])


def _ms(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, 1000 * (time.perf_counter() - t0)


def bench_suite(routes_per_type: int) -> dict[str, list[float]]:
    timings = {"env.step": [], "Expert.act": [], "forecast": [], "risk(control)": [], "risk(trajectory)": []}
    for name in SCENARIOS:
        for k in range(routes_per_type):
            env = make_env(RouteSpec(name, 1_000_000 + k, "test")).unwrapped
            env.reset(seed=1_000_000 + k)
            expert = Expert()
            expert.reset(env, env.tracker)
            for _ in range(400):
                out, t_act = _ms(lambda: expert.act(env))
                _, t_fc = _ms(lambda: TrafficForecast.of(env, horizon=3.0))
                _, t_rc = _ms(lambda: expert.collision_risk(("control", out.acceleration, out.angle)))
                _, t_rt = _ms(lambda: expert.collision_risk(("trajectory", STRAIGHT, 0.5)))
                (_, _, term, trunc, _), t_step = _ms(lambda: env.step(out.action))
                for key, t in zip(timings, (t_step, t_act, t_fc, t_rc, t_rt)):
                    timings[key].append(t)
                if term or trunc:
                    break
    return timings


def bench_highway_fast(steps: int) -> dict[str, list[float]]:
    env = make_external_env(ExternalSpec("highway-fast-v0", 0), ObservationConfig())
    obs, _ = env.reset(seed=0)
    policy = IDMPolicy()
    policy.reset(env, None)
    expert = Expert()
    expert.reset(env, None)
    timings = {"env.step": [], "forecast": [], "risk(control)": [], "risk(trajectory)": []}
    for _ in range(steps):
        action = policy.act(env, obs)
        _, t_fc = _ms(expert._forecast)  # this step's forecast, shared by the queries below
        _, t_rc = _ms(lambda: expert.collision_risk(("control", action[0] * 5, action[1] * np.pi / 4)))
        _, t_rt = _ms(lambda: expert.collision_risk(("trajectory", STRAIGHT, 0.5)))
        (obs, _, term, trunc, _), t_step = _ms(lambda: env.step(action))
        for key, t in zip(timings, (t_step, t_fc, t_rc, t_rt)):
            timings[key].append(t)
        if term or trunc:
            obs, _ = env.reset(seed=len(timings["env.step"]))
            policy.reset(env, None)
            expert.reset(env, None)
    return timings


def summarise(runs: list[dict[str, list[float]]]) -> dict[str, dict[str, float]]:
    out = {}
    for key in runs[0]:
        per_run = [float(np.median(r[key])) for r in runs]
        allv = np.concatenate([r[key] for r in runs])
        out[key] = {"median_ms": float(np.median(allv)), "min_ms": min(per_run), "max_ms": max(per_run),
                    "p95_ms": float(np.percentile(allv, 95)), "n": int(len(allv))}
    return out


def main(argv=None) -> int:
    warnings.filterwarnings("ignore")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--routes-per-type", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", help="also write the figures here")
    args = ap.parse_args(argv)
    suite, fast = [], []
    for _ in range(args.repeats):  # interleaved, so that drift hits every figure alike
        suite.append(bench_suite(args.routes_per_type))
        fast.append(bench_highway_fast(200))
    result = {"suite": summarise(suite), "highway-fast-v0": summarise(fast)}
    for where, figures in result.items():
        base = figures["env.step"]["median_ms"]
        print(f"\n{where} (median over all steps; min–max of per-repeat medians)")
        print("| what | median ms | min–max ms | p95 ms | × env.step |")
        print("|---|---|---|---|---|")
        for key, f in figures.items():
            print(f"| {key} | {f['median_ms']:.3f} | {f['min_ms']:.3f}–{f['max_ms']:.3f} | {f['p95_ms']:.3f} | "
                  f"{f['median_ms'] / base:.2f} |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
