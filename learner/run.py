"""``takead run``: the paper's Algorithm 1 end to end, resumable at every stage.

    demos → pre-training (round 0) → evaluate → for each round r:
        broadcast weights → collect takeovers → DAgger + SimPO → checkpoint (round r) → evaluate

``RUN_DIR/progress.json`` lists the completed stages and the per-round results; a stage is
marked only once its output is durable (demo shards, checkpoint directory, store index), so
``takead run --resume RUN_DIR`` after a crash at any point redoes at most the stage that was
running — and a collection continues to the round's target without re-collecting what the store
already holds.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import ray

from takead.errors import InputError
from takead.io import write_json
from takead.presets import Preset, load_preset

PROGRESS, SUMMARY, RUNCFG = "progress.json", "summary.json", "run.json"


@dataclass(frozen=True)
class RunRequest:
    """What ``takead run`` is asked for: a preset with overrides, and the run's inputs."""

    out: str
    """The run directory."""
    preset: str = "default"
    overrides: tuple[str, ...] = ()
    """``section.field=value`` on top of the preset."""
    rounds: int | None = None
    """``run.rounds`` (None: the preset's)."""
    actors: int | None = None
    """``run.actors`` (None: the preset's); the one setting a resumed run may change."""
    demos: str | None = None
    """A demonstration directory to use (recorded there if short; None: ``OUT/demos``)."""
    init: str | None = None
    """Start from this checkpoint instead of pre-training."""

    def config(self) -> Preset:
        extra = [f"run.{k}={v}" for k, v in (("rounds", self.rounds), ("actors", self.actors)) if v is not None]
        return load_preset(self.preset, [*self.overrides, *extra])


class Progress:
    """The run's ``progress.json``: completed stages, per-round results, per-stage wall times."""

    def __init__(self, out: Path, before_stage: Callable[[str], None] | None = None):
        self.path = out / PROGRESS
        doc = json.loads(self.path.read_text()) if self.path.exists() else {"done": [], "rounds": []}
        self.done: list[str] = doc["done"]
        self.rounds: list[dict] = doc["rounds"]
        self.seconds: dict[str, float] = doc.get("seconds", {})  # wall time of each finished stage
        self.before_stage = before_stage

    def save(self) -> None:
        write_json(self.path, {"done": self.done, "rounds": self.rounds, "seconds": self.seconds})

    def stage(self, key: str, fn: Callable[[], None], log) -> None:
        if key in self.done:
            log(f"[dim]{key}: done before, skipped[/]")
            return
        t0 = time.perf_counter()
        log(f"[bold]{key}[/] …")
        if self.before_stage is not None:  # the test seam: a hook that may raise to simulate a crash here
            self.before_stage(key)
        fn()
        self.done.append(key)
        self.seconds[key] = round(time.perf_counter() - t0, 1)
        self.save()
        log(f"[bold]{key}[/] done in {time.perf_counter() - t0:.0f} s")


def round_dir(out: Path, r: int) -> Path:
    return out / f"round-{r:02d}"


def _evaluate(ckpt_dir: Path, preset: Preset, r: int, extra: dict, reuse: bool = False) -> dict:
    """Evaluate a round's checkpoint on the test split (``reuse``: keep an ``eval.json`` the
    checkpoint already has for exactly these routes, e.g. an ``--init`` checkpoint evaluated before)."""
    from learner.roles import pools
    from takead.evaluate import evaluate_to_file
    from takead.policy import checkpoint_policy
    from takead.scenarios import split_routes

    specs = split_routes("test", None, preset.run.eval_routes or None)
    old = ckpt_dir / "eval.json"
    doc = json.loads(old.read_text()) if reuse and old.is_file() else None
    same = doc is not None and doc.get("split") == "test" and \
        [(x["scenario"], x["seed"]) for x in doc.get("routes", [])] == [(s.scenario, s.seed) for s in specs]
    if not same:
        workers = preset.run.eval_workers
        doc = evaluate_to_file(checkpoint_policy(str(ckpt_dir)), specs, old, workers, pools(workers), {"split": "test"})
    return {"round": r, **{k: v for k, v in doc.items() if k != "routes"}, **extra}


def write_summary(out: Path, rounds: list[dict]) -> None:
    write_json(out / SUMMARY, rounds)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    xs = [r["round"] for r in rounds]
    ax.plot(xs, [r["ds"] for r in rounds], "o-", label="DS")
    ax.plot(xs, [r["sr"] for r in rounds], "s--", label="SR (%)")
    ax.set_xlabel("round (0 = imitation only)")
    ax.set_xticks(xs)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("closed loop, test split")
    fig.tight_layout()
    fig.savefig(out / "rounds.png", dpi=120)
    plt.close(fig)


def _same_path(a: str | None, b: str | None) -> bool:
    return (a is None) == (b is None) and (a is None or Path(a).resolve() == Path(b).resolve())


def _resolve(request: RunRequest, resume: bool, auto_resume: bool) -> tuple[RunRequest, bool]:
    """The request a run continues (``--resume``; ``--auto-resume`` when ``out`` holds the same run),
    or ``request`` for a new run; refuses what would mix two runs."""
    out = Path(request.out)
    saved_doc = json.loads((out / RUNCFG).read_text()) if (out / RUNCFG).is_file() else None
    saved = None
    if saved_doc is not None:
        fields = {**saved_doc["request"], "out": request.out}
        saved = RunRequest(**{**fields, "overrides": tuple(fields["overrides"])})
    if auto_resume and saved is not None:  # a retried job: continue the run it started, if it is this one
        def key(cfg: dict) -> dict:  # the resolved config, whatever the pool size
            return {**cfg, "run": {k: v for k, v in cfg["run"].items() if k != "actors"}}

        asked = json.loads(json.dumps(asdict(request.config()), default=str))
        if key(asked) != key(saved_doc["config"]) or not _same_path(saved.demos, request.demos) \
                or not _same_path(saved.init, request.init):
            raise InputError(f"--auto-resume {out}: it holds another run (preset {saved.preset!r} with "
                             f"{list(saved.overrides)}, rounds {saved.rounds}, demos {saved.demos}, init {saved.init}); "
                             f"asked for {request.preset!r} with {list(request.overrides)}, rounds {request.rounds}, "
                             f"demos {request.demos}, init {request.init}: use another --out")
        resume = True
    if resume:
        if saved is None:
            raise InputError(f"--resume {out}: no {RUNCFG} (not a run directory)")
        return replace(saved, actors=request.actors if request.actors is not None else saved.actors), True
    if (out / PROGRESS).exists():
        raise InputError(f"{out} already holds a run; continue it with --resume or choose another --out")
    return request, False


def run(request: RunRequest, resume: bool = False, auto_resume: bool = False, log: Callable[[str], None] = print,
        on_status: Callable | None = None, before_stage: Callable[[str], None] | None = None) -> list[dict]:
    """Run (or continue) the rounds of ``request``; returns the per-round results.

    ``on_status`` gets each collection's :class:`learner.collect.CollectStatus` as it changes;
    ``before_stage`` is called with each stage's key before it runs (a test seam: raising there
    is a crash at that stage)."""
    from actors.demo import collect_demos
    from actors.rollout import takeover_schema
    from learner.collect import collect
    from learner.roles import pools, pretrain_remote, request_rollout_resources, start_control, start_learner, start_store
    from takead.policy.agent import policy_config
    from takead.policy.checkpoint import load_checkpoint, pack_checkpoint
    from takead.runtime import init_ray

    request, resume = _resolve(request, resume, auto_resume)
    out, demos, init = Path(request.out), request.demos, request.init
    preset = request.config()
    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        write_json(out / RUNCFG, {"request": {k: v for k, v in asdict(request).items() if k != "out"},
                                  "config": asdict(preset)})
    prog = Progress(out, before_stage)
    cfg = preset.run
    init_ray(num_cpus=max(cfg.actors, cfg.eval_workers))
    demo_dir = demos or str(out / "demos")

    if not init:
        prog.stage("demos", lambda: collect_demos(demo_dir, preset.demos.samples, cfg.actors, scene=False,
                                                  pools=pools(cfg.actors)), log)

        def do_pretrain():
            pretrain_remote(demo_dir, str(round_dir(out, 0)), str(out / "tensorboard" / "pretrain"), preset.model,
                            preset.pretrain, asdict(preset.policy))

        prog.stage("pretrain", do_pretrain, log)
    first = Path(init) if init else round_dir(out, 0)

    def record(r: int, ckpt_dir: Path, extra: dict) -> None:
        doc = _evaluate(ckpt_dir, preset, r, extra, reuse=r == 0 and bool(init))
        prog.rounds = [x for x in prog.rounds if x["round"] != r] + [doc]
        prog.rounds.sort(key=lambda x: x["round"])
        x = prog.rounds[-1]
        log(f"round {r}: DS {x['ds']:.2f}, SR {x['sr']:.2f}")

    prog.stage("r0/eval", lambda: record(0, first, {}), log)
    store = start_store(str(out / "store"), takeover_schema(load_checkpoint(first)), demo_dir)
    control = start_control(cfg.actors, preset.rollout.slots)  # `takead scale` resizes the pool through it
    try:
        for r in range(1, cfg.rounds + 1):
            prev = first if r == 1 else round_dir(out, r - 1)
            ckpt = load_checkpoint(prev)

            def do_collect():
                status = collect(ckpt, r, cfg.samples, cfg.actors, str(out), preset.rollout, preset.takeover,
                                 policy_config(ckpt), demos=demo_dir, store=store, control=control,
                                 on_update=on_status)
                round_dir(out, r).mkdir(parents=True, exist_ok=True)
                write_json(round_dir(out, r) / "collect.json", status.to_json())

            prog.stage(f"r{r}/collect", do_collect, log)

            def do_learn():
                packed = ray.put(pack_checkpoint(ckpt))
                state = str(prev) if (prev / "learner.json").exists() else None
                learner = start_learner(packed, preset.learner, str(out / "tensorboard" / "learner"), state)
                try:
                    dagger_src = ray.get(store.dagger_sources.remote(r))
                    simpo_src = ray.get(store.simpo_sources.remote(r))
                    losses = ray.get(learner.train_round.remote(dagger_src, simpo_src))
                    meta = {"round": r, "losses": losses, "store": ray.get(store.figures.remote())["stats"]}
                    ray.get(learner.checkpoint.remote(str(round_dir(out, r)), json.loads(json.dumps(meta, default=str))))
                finally:
                    ray.kill(learner)
                for stage, m in losses.items():
                    log(f"  {stage}: " + ", ".join(f"{k} {v:.4g}" for k, v in m.items() if isinstance(v, float)))

            prog.stage(f"r{r}/learn", do_learn, log)

            def do_eval():
                c = json.loads((round_dir(out, r) / "collect.json").read_text())
                extra = {"takeover_samples": c["stored"], "takeovers": c["totals"]["takeovers"],
                         "collection_takeovers_per_km": c["totals"]["takeovers_per_km"],
                         "discarded": c["totals"]["discarded"]}
                record(r, round_dir(out, r), extra)

            prog.stage(f"r{r}/eval", do_eval, log)
    finally:
        request_rollout_resources(0, {})
        ray.kill(control, no_restart=True)
        ray.kill(store)
    write_summary(out, prog.rounds)
    return prog.rounds
