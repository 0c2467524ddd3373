"""Expert demonstrations: the expert drives training routes, every step is recorded to MCAP.

One shard per route, ``demo-<scenario>-<seed>.mcap``. Workers return each shard as MCAP bytes and
the driver writes it (to a temporary name, renamed when complete), so on a multi-node cluster every
shard lands on the driver's node, next to the learner; ``index.jsonl`` lists every finished route (kept or
discarded). A rerun with the
same directory skips what is there and adds shards until the requested number of samples is
reached, so interrupted collection resumes without duplicates. Routes where the expert itself
commits an infraction are discarded (counted in the index), as the paper's inspection step.
"""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

from takead.actors.expert import Expert
from takead.actors.noise import Perturbation
from takead.actors.recording import EpisodeRecorder
from takead.config import DemoConfig, ExpertConfig, NoiseConfig, ObservationConfig
from takead.data import SampleWriter, count_samples
from takead.data.replay_schema import demo_schema
from takead.errors import InputError
from takead.io import write_bytes
from takead.scenarios import SCENARIOS, TEST_SEED_BASE, VAL_SEED_BASE, RouteSpec, make_env, split_of_seed
from takead.workers import PoolFactory, local_pool, run_all

INDEX = "index.jsonl"


@dataclass
class DemoResult:
    scenario: str
    seed: int
    samples: int
    status: str  # kept | discarded | error
    file: str = ""
    detail: str = ""
    seconds: float = 0.0


def shard_name(spec: RouteSpec) -> str:
    return f"demo-{spec.scenario}-{spec.seed:07d}.mcap"


class DemoWorker:
    """Drives routes with the expert; returns one MCAP shard (bytes) per kept route (a pool worker)."""

    def __init__(self, perception: ObservationConfig | None = None, scene: bool = True, actor: str = "demo-0",
                 expert: ExpertConfig | None = None, noise: NoiseConfig | None = None):
        self.perception, self.expert, self.noise = perception or ObservationConfig(), expert, noise or NoiseConfig()
        self.scene = scene
        self.actor = actor
        self.schema = demo_schema(self.perception)

    def run(self, spec: RouteSpec) -> tuple[DemoResult, bytes | None]:
        t0 = time.perf_counter()
        try:
            env = make_env(spec, perception=asdict(self.perception)).unwrapped
            obs, _ = env.reset(seed=spec.seed)
            expert = Expert(self.expert)
            expert.reset(env, env.tracker)
            perturb = Perturbation(self.noise, spec.scenario, spec.seed, env.route_log.dt)
            meta = {"scenario": spec.scenario, "seed": spec.seed, "split": spec.split, "round": 0,
                    "policy_version": 0, "actor": self.actor, "trigger": "demo", "segment": -1,
                    "driver": "expert+noise" if perturb.active else "expert"}
            rec = EpisodeRecorder(meta, scene=self.scene)
            step = 0
            while True:
                out = expert.act(env)  # the label: the expert's action at the state reached, perturbed or not
                action, perturbed = perturb(out.action, float(env.vehicle.speed))
                extra = {"perturbed": True, "executed_acceleration": float(action[0]),
                         "executed_steering": float(action[1])} if perturbed else None
                rec.record(env, obs, env.observer.truth, out, step, extra)
                obs, _, terminated, truncated, _ = env.step(action)
                step += 1
                if terminated or truncated:
                    break
            log = env.route_log
            if log.infractions or log.ended != "completed":
                kinds = ",".join(i.kind for i in log.infractions) or log.ended
                return DemoResult(spec.scenario, spec.seed, 0, "discarded", detail=kinds,
                                  seconds=time.perf_counter() - t0), None
            samples = rec.finish(log.dt)
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / shard_name(spec)
                info = {"round": 0, "kind": "demonstrations", "scenario": spec.scenario, "seed": spec.seed,
                        "perception": asdict(self.perception), "expert": asdict(self.expert or ExpertConfig()),
                        "noise": asdict(self.noise)}
                with SampleWriter(path, self.schema, scene=self.scene, split=spec.split, metadata=info) as writer:
                    for arrays, m, scene in samples:
                        writer.write(arrays, m, int(round(m["time"] * 1e9)), scene=scene)
                data = path.read_bytes()
            return DemoResult(spec.scenario, spec.seed, len(samples), "kept", path.name,
                              seconds=time.perf_counter() - t0), data
        except Exception as exc:  # a route that breaks is reported, never silently lost
            return DemoResult(spec.scenario, spec.seed, 0, "error", detail=f"{type(exc).__name__}: {exc}",
                              seconds=time.perf_counter() - t0), None


def demo_routes(split: str = "train") -> Iterator[RouteSpec]:
    """Every route of the split in seed order, interleaved over scenario types."""
    if split not in ("train", "test"):
        raise InputError(f"demonstrations of the {split!r} split: only train (or test) routes are recorded; "
                         "the val split stays unseen by training")
    seeds = range(VAL_SEED_BASE) if split == "train" else range(TEST_SEED_BASE, 2 * TEST_SEED_BASE)
    return (RouteSpec(name, seed, split) for seed in seeds for name in SCENARIOS)


def load_index(out: Path) -> dict[tuple[str, int], DemoResult]:
    """Finished routes of a demo directory; shards present but missing from the index count too."""
    done: dict[tuple[str, int], DemoResult] = {}
    index = out / INDEX
    if index.exists():
        for line in index.read_text().splitlines():
            if line.strip():
                r = DemoResult(**json.loads(line))
                done[(r.scenario, r.seed)] = r
    for path in sorted(out.glob("demo-*.mcap")):
        name, seed = path.stem[len("demo-"):].rsplit("-", 1)
        if (name, int(seed)) not in done:
            r = DemoResult(name, int(seed), count_samples(path), "kept", path.name)
            done[(name, int(seed))] = r
            with open(index, "a") as f:
                f.write(json.dumps(asdict(r)) + "\n")
    return done


def collect_demos(out_dir: str, cfg: DemoConfig, workers: int = 1, split: str = "train",
                  perception: ObservationConfig | None = None, expert: ExpertConfig | None = None,
                  pools: PoolFactory = local_pool,
                  progress: Callable[[int, DemoResult | None], None] | None = None) -> list[DemoResult]:
    """Drive the expert on ``workers`` workers of ``pools`` until ``out_dir`` holds at least
    ``cfg.samples`` samples (with ``cfg``'s scenes and recovery noise); returns every route."""
    samples = cfg.samples
    if workers < 1:
        raise InputError(f"--workers must be >= 1, got {workers}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    done = load_index(out)
    other = sorted({split_of_seed(r.seed) for r in done.values()} - {split})
    if other:  # one split per directory: test demonstrations beside the train ones would be trained on
        raise InputError(f"{out} holds demonstrations of the {' and '.join(other)} split; record the {split} split's "
                         "into a directory of their own")
    total = sum(r.samples for r in done.values() if r.status == "kept")
    todo = (s for s in demo_routes(split) if (s.scenario, s.seed) not in done)
    if progress:
        progress(total, None)
    results = list(done.values())

    def finished(r: DemoResult, data: bytes | None) -> None:
        nonlocal total
        if data is not None:  # the shard first, then its index line: a crash between leaves a shard load_index adopts
            write_bytes(out / r.file, data)
        results.append(r)
        with open(out / INDEX, "a") as f:
            f.write(json.dumps(asdict(r)) + "\n")
        total += r.samples
        if progress:
            progress(total, r)

    if total < samples:  # every worker busy until enough samples are stored; what is running finishes
        args = [(perception, cfg.scene, f"demo-{i}", expert, cfg.noise) for i in range(workers)]
        run_all(pools(DemoWorker, args), todo, workers, lambda result: finished(*result) or total < samples)
    return results
