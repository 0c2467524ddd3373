"""Collection throughput against the bare simulator and against RLlib's samplers, 1 and 2 at once.

    python -m benchmarks.collect --policy CKPT_DIR [--steps 1000] [--repeats 3] [--envs 1 4 16] [--peer-envs 16]

Every group below lives for the whole run (started once, so start-up is outside the figures) and
every actor in it drives the training routes of rollout slot 0 in the same order (so 1 and 2
actors, and bare and ours, do the same work per actor); only one group runs at a time:

* **bare**: ``env.step`` of the same scenario envs and observation config with a constant action
  (keep speed and lane), as many envs per actor as the rollout actor it is compared with, stepped
  in turn, a fresh env per episode, as the rollout actor makes one;
* **ours**: a rollout actor — the policy (batched over its envs) + the shadow expert + the takeover
  monitor + recording + streaming segments to the replay store actor;
* **RLlib** (when the ``bench`` group is installed): PPO's EnvRunners (:mod:`benchmarks.rllib`), policy
  only with a torch MLP of the same parameter count (``rllib``) and with our driving model itself as
  the RLModule (``rllib-ours``: the same compute per observation), and doing all of a rollout actor's
  work (``rllib-takeover``: our inference in the RLModule, our per-env step — driver, shadow expert,
  takeover monitor and its risk query, recording, segments to the same store actor — in the env).

Each actor times its own work (Ray's call overhead is outside every figure). A figure is the
median over ``--repeats`` runs (min–max); every ratio is taken per run, then its median.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from contextlib import contextmanager
from dataclasses import asdict

import numpy as np
import ray

from benchmarks import rllib
from benchmarks.common import Figure, Section, Target, ratios
from takead.actors.rollout import RolloutSpec, slot_routes
from takead.config import RolloutConfig
from takead.policy.agent import policy_config
from takead.policy.checkpoint import load_checkpoint, pack_checkpoint
from takead.run.roles.rollout_actor import start_rollout_actor
from takead.run.roles.runtime import init_ray
from takead.run.roles.store_actor import start_store
from takead.scenarios import make_env

ROUND = 1  # the training routes of round 1 (what the first round's actors drive)


class BareActor:
    """The simulator alone: ``envs`` envs stepped in turn with a constant action, on the routes of
    rollout ``slot`` (as a rollout actor with ``envs`` envs drives them)."""

    def __init__(self, perception: dict, slot: int, envs: int):
        self.perception = perception
        self.routes = slot_routes(slot, ROUND, RolloutConfig(envs=envs))
        self.envs = [self._new() for _ in range(envs)]

    def _new(self):
        spec = next(self.routes)
        env = make_env(spec, perception=self.perception).unwrapped
        env.reset(seed=spec.seed)
        return env

    def run(self, steps: int) -> float:
        """``steps`` env steps in all (``steps // envs`` per env); returns env steps/s."""
        action = np.array([0.2, 0.0])  # throttle that about holds speed, no steering
        per_env = max(steps // len(self.envs), 1)
        t0 = time.perf_counter()
        for _ in range(per_env):
            for i, env in enumerate(self.envs):
                _, _, term, trunc, _ = env.step(action)
                if term or trunc:
                    self.envs[i] = self._new()
        return per_env * len(self.envs) / (time.perf_counter() - t0)


class _Ours:
    def __init__(self, actors: list, envs: int):
        self.actors, self.envs = actors, envs

    def rates(self, steps: int) -> list[float]:
        before = ray.get([a.run.remote(1) for a in self.actors])  # the actors time their own run()
        after = ray.get([a.run.remote(max(steps // self.envs, 1)) for a in self.actors])
        return [(b["env_steps"] - a["env_steps"]) / (b["seconds"] - a["seconds"]) for a, b in zip(before, after)]


class _Bare:
    def __init__(self, actors: list):
        self.actors = actors

    def rates(self, steps: int) -> list[float]:
        ray.get([a.run.remote(5) for a in self.actors])
        return ray.get([a.run.remote(steps) for a in self.actors])


@contextmanager
def _timing(totals: dict[str, float]):
    """Time every call of the parts of a collection step (restored afterwards)."""
    from takead.actors.expert import Expert
    from takead.policy.agent import ControlState, PolicyNet
    from takead.scenarios.base import ScenarioEnv

    parts = {"env.step (simulator + observation)": (ScenarioEnv, "step"), "policy forward (batched)": (PolicyNet, "__call__"),
             "shadow expert (Expert.act)": (Expert, "act"), "collision risk of the plan": (Expert, "collision_risk"),
             "control state (ensemble, follower, creeping)": (ControlState, "control")}
    saved = {name: getattr(cls, attr) for name, (cls, attr) in parts.items()}
    for name in parts:  # a part not called in a run (no plan to check, say) took 0 s there
        totals.setdefault(name, 0.0)

    def wrap(name, fn):
        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                totals[name] = totals.get(name, 0.0) + time.perf_counter() - t0
        return timed

    for name, (cls, attr) in parts.items():
        setattr(cls, attr, wrap(name, saved[name]))
    try:
        yield
    finally:
        for name, (cls, attr) in parts.items():
            setattr(cls, attr, saved[name])


def breakdown(policy: str, steps: int, envs: int, repeats: int, backend: str = "eager") -> Section:
    """Where one env step of a rollout actor goes (in process, one torch thread), the policy run by
    ``backend`` (``policy.backend``)."""
    import torch

    from takead.actors.rollout import RolloutWorker

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as a rollout actor runs (restored at the end)
    ckpt = load_checkpoint(policy)
    cfg = RolloutConfig(envs=envs)
    worker = RolloutWorker("bench", ckpt, RolloutSpec(cfg, policy=policy_config(ckpt, {"backend": backend})), ROUND,
                           slot_routes(0, ROUND, cfg))
    worker.run(2)
    figs: dict[str, Figure] = {}
    for _ in range(repeats):
        totals: dict[str, float] = {}
        n0, t0 = worker.stats.env_steps, time.perf_counter()
        with _timing(totals):
            worker.run(max(steps // envs, 1))
        wall, n = time.perf_counter() - t0, worker.stats.env_steps - n0
        rest = wall - sum(totals.values())
        for name, v in [*totals.items(), ("the rest (monitor, recording, segments)", rest), ("total", wall)]:
            figs.setdefault(name, Figure()).add(1000 * v / n)
    torch.set_num_threads(threads)
    env = figs["env.step (simulator + observation)"]
    rows = [[name, f.fmt(3), ratios(f, env).fmt(2)] for name, f in figs.items()]
    share = ratios(env, figs["total"])  # the simulator's share of a collection step, on the very same states
    target = Target(f"simulator share of a collection step, same states (1 worker, envs={envs}, {backend})", "≥ 0.80",
                    share.median, share.median >= 0.8)
    return Section(
        f"Where a collection step goes (1 rollout worker in process, envs={envs}, policy.backend={backend})",
        f"{steps} env steps per run, {repeats} runs; every part timed around its calls (the risk query runs "
        "inside the takeover monitor's decision; the rest is the monitor, recording and segment shipping). "
        "Per env step; the policy forward is one batched call per step of all envs. The simulator's share "
        f"of the step, {share.fmt(2)}, is collection ÷ bare simulator on exactly the states collection visits.",
        ["part", "ms per env step", "÷ env.step"], rows, [target])


def section(policy: str, steps: int, repeats: int, envs: tuple[int, ...] = (1, 4, 16),
            peer_envs: tuple[int, ...] | None = None, log=print) -> Section:
    """``peer_envs``: envs per RLlib EnvRunner to measure (default 1 and ``max(envs)``)."""
    init_ray(num_cpus=32)  # logical CPUs: every group stays alive; only one runs at a time
    peer_envs = sorted(peer_envs or {1, max(envs)})  # RLlib: one env per runner and as many as our largest
    n_actors = 6 * len(envs) + 9 * len(peer_envs)  # 1 + 2 actors of bare and ours per envs, RLlib's 1 + 2 runners x 3 modules
    cpus = min(1.0, ray.cluster_resources().get("CPU", 1.0) / n_actors)  # what each reserves, to fit them all
    ckpt = load_checkpoint(policy)
    perception = asdict(ckpt.observation)
    params = sum(p.numel() for p in ckpt.model.parameters())
    packed = ray.put(pack_checkpoint(ckpt))
    store = start_store(tempfile.mkdtemp(prefix="takead-bench-store-"), ckpt.replay_schema())
    groups: dict[str, object] = {}
    for n in (1, 2):
        for e in envs:
            groups[f"bare x{n} envs={e}"] = _Bare([ray.remote(num_cpus=cpus)(BareActor).remote(perception, 0, e)
                                                   for _ in range(n)])
            cfg = RolloutConfig(envs=e, num_cpus=cpus)
            groups[f"ours x{n} envs={e}"] = _Ours([
                start_rollout_actor(store, packed, f"bench-x{n}-e{e}-{i}", 0, ROUND,
                                    RolloutSpec(cfg, policy=policy_config(ckpt))) for i in range(n)], e)
    missing = rllib.available()
    rl_params = 0
    if not missing:
        for n in (1, 2):
            for e in peer_envs:
                g = rllib.RLlibSampler(n, params, perception, cpus=cpus, envs=e)
                groups[f"rllib x{n} envs={e}"], rl_params = g, g.params
                for module in ("ours", "takeover"):
                    groups[f"rllib-{module} x{n} envs={e}"] = rllib.RLlibSampler(n, params, perception, cpus=cpus,
                                                                                 envs=e, module=module, policy=policy)
    log(f"collection: {len(groups)} groups started")
    figs = {k: Figure() for k in groups}
    for rep in range(repeats):
        for k, g in groups.items():
            figs[k].add(statistics.mean(g.rates(steps)))
        log(f"  repeat {rep + 1}/{repeats}: " + ", ".join(f"{k} {f.values[-1]:.0f}" for k, f in figs.items()))
    for g in groups.values():
        if isinstance(g, rllib.RLlibSampler):
            g.stop()
        else:
            for a in g.actors:
                ray.kill(a)
    ray.kill(store)

    rows, targets = [], []
    for k, f in figs.items():
        n = int(k.split("x")[1].split()[0])
        e = k.split("envs=")[1]
        bare = ratios(f, figs[f"bare x{n} envs={e}"])
        peer_key = f"rllib x{n} envs={e}"
        peer = ratios(f, figs[peer_key]) if peer_key in figs and k.startswith("ours") else None
        like = ratios(f, figs["rllib-ours" + peer_key[5:]]) if peer else None
        same = ratios(f, figs["rllib-takeover" + peer_key[5:]]) if peer else None
        scale = ratios(Figure([2 * v for v in f.values]), figs[k.replace("x2", "x1")]) if n == 2 else None
        rows.append([k, f.fmt(1), bare.fmt(2), *(r.fmt(2) if r else "—" for r in (peer, like, same, scale))])
    best = max(envs, key=lambda e: figs[f"ours x1 envs={e}"].median)
    for n in (1, 2):
        r = ratios(figs[f"ours x{n} envs={best}"], figs[f"bare x{n} envs={best}"]).median
        targets.append(Target(f"collection ÷ bare, {n} actor{'s' * (n > 1)} (envs={best})", "≥ 0.90", r, r >= 0.9))
    s = ratios(Figure([2 * v for v in figs[f"ours x2 envs={best}"].values]), figs[f"ours x1 envs={best}"]).median
    targets.append(Target(f"2 actors ÷ 1 actor (envs={best}, total)", "≥ 1.80", s, s >= 1.8))
    if not missing:
        for n in (1, 2):
            e = best if best in peer_envs else max(envs)
            r = ratios(figs[f"ours x{n} envs={e}"], figs[f"rllib x{n} envs={e}"]).median
            targets.append(Target(f"collection (with expert) ÷ RLlib (policy only), x{n} envs={e}", "≥ 1.00", r,
                                  r >= 1.0))
            r = ratios(figs[f"ours x{n} envs={e}"], figs[f"rllib-ours x{n} envs={e}"]).median
            targets.append(Target(f"collection (with expert) ÷ RLlib running our model, x{n} envs={e}", "≥ 1.00", r,
                                  r >= 1.0))
            r = ratios(figs[f"ours x{n} envs={e}"], figs[f"rllib-takeover x{n} envs={e}"]).median
            targets.append(Target(f"collection ÷ RLlib doing the same work, x{n} envs={e}", "≥ 1.00", r, r >= 1.0))
    notes = [f"Our policy: {params:,} parameters; RLlib's sampling module: "
             + (f"{rl_params:,} parameters (PPO default MLP, ~30× less compute per observation); rllib-ours: "
                f"our driving model as an RLModule (`benchmarks/rllib_module.py`: the same weights and inference "
                f"path, top-1 control bins as the action); rllib-takeover: RLlib doing a rollout actor's work "
                f"(`TakeoverEnv` runs `RolloutWorker.step_env` on the outputs of our inference in the RLModule; "
                f"segments to the same store actor; pinned byte-identical to a rollout worker's by "
                f"`tests/test_benchmarks.py`)." if not missing else f"not measured — {missing}."),
             "The bare envs, driven by a constant action, end episodes (collide, stand, finish) at other times "
             "than ours, so bare and ours step different states and the per-run ratios swing; the next table "
             "measures the simulator's share of a collection step on the same states. The bare rows' "
             "'2 actors ÷ 1' is this machine's own limit for two processes."]
    return Section(
        "Collection: env steps/s per actor",
        f"{steps} env steps per actor per run, {repeats} runs; the training routes of round {ROUND}. "
        "bare = `env.step` with a constant action; ours = policy + shadow expert + takeover monitor + "
        "recording + streaming to the store actor; rllib = PPO EnvRunners with PPO's default MLP, rllib-ours = the "
        "same EnvRunners running our driving model (policy only), rllib-takeover = the same EnvRunners doing all "
        "of ours' work (`envs` = `num_envs_per_env_runner`). "
        "Median (min–max) over runs; ratios per run, then their median.",
        ["what", "env steps/s per actor", "÷ bare (same actors)", "÷ RLlib MLP (same actors)",
         "÷ RLlib, our model (same actors)", "÷ RLlib, same work (same actors)", "2 actors ÷ 1 (total)"],
        rows, targets, notes)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", required=True, help="checkpoint directory (e.g. results/checkpoints/il)")
    p.add_argument("--steps", type=int, default=1000, help="env steps per actor per run")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--envs", type=int, nargs="+", default=[1, 4, 16], help="envs per rollout actor to measure")
    p.add_argument("--peer-envs", type=int, nargs="+", default=None,
                   help="envs per RLlib EnvRunner to measure (default: 1 and the largest --envs)")
    args = p.parse_args(argv)
    peer = tuple(args.peer_envs) if args.peer_envs else None
    print(section(args.policy, args.steps, args.repeats, tuple(args.envs), peer).markdown())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
