"""Collection throughput against the bare simulator, and its scaling from 1 to 2 actors.

    python -m benchmarks.collect --policy CKPT_DIR [--steps 600] [--repeats 3] [--envs 1 4]

In one run, on the same training routes (the rollout actors' scenario mix) and Ray actors of one
CPU each:

* **bare**: ``env.step`` with a constant action (keep speed and lane), episodes reset as they end;
* **ours**: a rollout actor — policy (batched over its envs) + shadow expert + takeover monitor +
  recording + streaming segments to the replay store actor;

each with 1 actor and with 2 actors side by side. Env steps/s per actor is the median over
``--repeats`` runs (min–max given); the ratios are ours ÷ bare and 2 actors ÷ 1 actor.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

import numpy as np
import ray

from actors.rollout import takeover_schema, train_routes
from learner.system import start_rollout_actor, start_store
from takead.config import RolloutConfig, TakeoverConfig
from takead.policy.agent import policy_config
from takead.policy.checkpoint import load_checkpoint, pack_checkpoint
from takead.runtime import init_ray
from takead.scenarios import make_env


class BareActor:
    """The simulator alone: constant action, same routes as the rollout actor of ``slot``."""

    def __init__(self, round_: int, rollout: dict, slot: int):
        self.routes = train_routes(slot, round_, RolloutConfig(**rollout))
        self._new()

    def _new(self):
        spec = next(self.routes)
        self.env = make_env(spec).unwrapped
        self.env.reset(seed=spec.seed)

    def run(self, steps: int) -> float:
        action = np.array([0.2, 0.0])  # throttle that about holds speed, no steering
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, term, trunc, _ = self.env.step(action)
            if term or trunc:
                self._new()
        return steps / (time.perf_counter() - t0)


def measure(actors: list, steps: int, ours: bool) -> list[float]:
    """Env steps/s of each actor, all running at once."""
    if ours:  # the actors time their own run() (as the bare ones do): Ray's call overhead is outside both
        before = ray.get([a.run.remote(1) for a in actors])  # warm
        after = ray.get([a.run.remote(steps) for a in actors])
        return [(b["env_steps"] - a["env_steps"]) / (b["seconds"] - a["seconds"]) for a, b in zip(before, after)]
    ray.get([a.run.remote(5) for a in actors])
    return ray.get([a.run.remote(steps) for a in actors])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", required=True, help="checkpoint directory (e.g. the IL policy)")
    p.add_argument("--steps", type=int, default=1000, help="env steps per actor per run")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--envs", type=int, nargs="+", default=[1, 4], help="envs per rollout actor to measure")
    args = p.parse_args(argv)
    init_ray(num_cpus=2)
    ckpt = load_checkpoint(args.policy)
    packed = ray.put(pack_checkpoint(ckpt))
    store = start_store(tempfile.mkdtemp(prefix="takead-bench-store-"), takeover_schema(ckpt))
    base = RolloutConfig()
    results: dict[str, list[float]] = {}
    for rep in range(args.repeats):
        for n in (1, 2):
            # every actor drives the whole scenario mix in the same order (its own seeds): the same
            # work per actor whether 1 or 2 run, so the ratios compare like with like
            gens = [rep * 2 + i for i in range(n)]
            bare = [ray.remote(num_cpus=1)(BareActor).remote(1, base.__dict__, g) for g in gens]
            results.setdefault(f"bare x{n}", []).append(statistics.mean(measure(bare, args.steps, False)))
            for a in bare:
                ray.kill(a)
            for envs in args.envs:
                cfg = RolloutConfig(envs=envs, seed_base=base.seed_base)
                ours = [start_rollout_actor(store, packed, f"actor-{g}", g, 1, policy_config(ckpt), TakeoverConfig(),
                                            cfg) for g in gens]
                per_env_steps = max(args.steps // envs, 1)
                rates = measure(ours, per_env_steps, True)
                results.setdefault(f"ours x{n} envs={envs}", []).append(statistics.mean(rates))
                for a in ours:
                    ray.kill(a)
        print(f"repeat {rep + 1}/{args.repeats}: " + ", ".join(f"{k} {v[-1]:.1f}" for k, v in results.items()))
    med = {k: statistics.median(v) for k, v in results.items()}
    rng = {k: f"{min(v):.1f}–{max(v):.1f}" for k, v in results.items()}
    print("\n| what | env steps/s per actor (median) | min–max | ÷ bare (same actors) | 2 actors ÷ 1 actor (total) |")
    print("|---|---|---|---|---|")
    for k in results:
        n = int(k.split("x")[1].split()[0])
        bare = med[f"bare x{n}"]
        one = k.replace("x2", "x1")
        scale = f"{2 * med[k] / med[one]:.2f}" if n == 2 else "—"
        print(f"| {k} | {med[k]:.1f} | {rng[k]} | {med[k] / bare:.2f} | {scale} |")
    ray.kill(store)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
