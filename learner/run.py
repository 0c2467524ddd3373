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
import os
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import ray

from takead.presets import Preset, load_preset

PROGRESS, SUMMARY, RUNCFG = "progress.json", "summary.json", "run.json"


class Progress:
    def __init__(self, out: Path):
        self.path = out / PROGRESS
        doc = json.loads(self.path.read_text()) if self.path.exists() else {"done": [], "rounds": []}
        self.done: list[str] = doc["done"]
        self.rounds: list[dict] = doc["rounds"]
        self.seconds: dict[str, float] = doc.get("seconds", {})  # wall time of each finished stage

    def save(self) -> None:
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"done": self.done, "rounds": self.rounds, "seconds": self.seconds}, indent=1))
        os.replace(tmp, self.path)

    def stage(self, key: str, fn: Callable[[], None], log) -> None:
        if key in self.done:
            log(f"[dim]{key}: done before, skipped[/]")
            return
        t0 = time.perf_counter()
        log(f"[bold]{key}[/] …")
        if os.environ.get("TAKEAD_FAIL_STAGE") == key:  # fault injection for the resume tests
            raise RuntimeError(f"injected failure in stage {key} (TAKEAD_FAIL_STAGE)")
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
    from takead.evaluate import evaluate, report
    from takead.scenarios import split_routes

    specs = split_routes("test", None, preset.run.eval_routes or None)
    old = ckpt_dir / "eval.json"
    if reuse and old.is_file():
        doc = json.loads(old.read_text())
        same = [(x["scenario"], x["seed"]) for x in doc.get("routes", [])] == [(s.scenario, s.seed) for s in specs]
        if same and doc.get("split") == "test":
            return {"round": r, **{k: v for k, v in doc.items() if k != "routes"}, **extra}
    logs = evaluate(str(ckpt_dir), specs, workers=preset.run.eval_workers)
    doc = report(str(ckpt_dir), logs, {"split": "test"})
    (ckpt_dir / "eval.json").write_text(json.dumps(doc, indent=1))
    return {"round": r, **{k: v for k, v in doc.items() if k != "routes"}, **extra}


def write_summary(out: Path, rounds: list[dict]) -> None:
    (out / SUMMARY).write_text(json.dumps(rounds, indent=1))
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


def run(out_dir: str, preset_name: str = "default", overrides: list[str] | None = None, rounds: int | None = None,
        actors: int | None = None, demos: str | None = None, init: str | None = None, resume: bool = False,
        auto_resume: bool = False, log: Callable[[str], None] = print, live=None) -> list[dict]:
    from actors.demo import collect_demos
    from actors.rollout import takeover_schema
    from learner.collect import collect
    from learner.pool import request_rollout_resources, start_control
    from learner.system import pretrain_remote, start_learner, start_store
    from takead.policy.agent import policy_config
    from takead.policy.checkpoint import load_checkpoint, pack_checkpoint
    from takead.runtime import init_ray

    out = Path(out_dir)
    if auto_resume and (out / RUNCFG).is_file():  # a retried job: continue the run it started
        saved = json.loads((out / RUNCFG).read_text())
        asked = [*(overrides or []), *([f"run.rounds={rounds}"] if rounds is not None else [])]
        kept = [o for o in saved["overrides"] if not o.startswith("run.actors=")]
        same = lambda a, b: (a is None) == (b is None) and (a is None or Path(a).resolve() == Path(b).resolve())  # noqa: E731
        if saved["preset"] != preset_name or kept != asked or not same(saved["demos"], demos) \
                or not same(saved["init"], init):
            raise ValueError(f"--auto-resume {out}: it holds a run of preset {saved['preset']!r} with "
                             f"{kept}, demos {saved['demos']}, init {saved['init']}; asked for {preset_name!r} "
                             f"with {asked}, demos {demos}, init {init}: use another --out")
        resume = True
    if resume:
        if not (out / RUNCFG).is_file():
            raise FileNotFoundError(f"--resume {out}: no {RUNCFG} (not a run directory)")
        saved = json.loads((out / RUNCFG).read_text())
        preset_name, overrides, demos, init = saved["preset"], saved["overrides"], saved["demos"], saved["init"]
        if actors is not None:  # a resumed run may use a different pool size; nothing else changes
            overrides = [*overrides, f"run.actors={actors}"]
    else:
        if (out / PROGRESS).exists():
            raise FileExistsError(f"{out} already holds a run; continue it with --resume or choose another --out")
        overrides = list(overrides or [])
        if rounds is not None:
            overrides.append(f"run.rounds={rounds}")
        if actors is not None:
            overrides.append(f"run.actors={actors}")
    preset = load_preset(preset_name, overrides)
    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        (out / RUNCFG).write_text(json.dumps({"preset": preset_name, "overrides": overrides, "demos": demos,
                                              "init": init, "config": asdict(preset)}, indent=1, default=str))
    prog = Progress(out)
    cfg = preset.run
    init_ray(num_cpus=max(cfg.actors, cfg.eval_workers))
    demo_dir = demos or str(out / "demos")

    if not init:
        prog.stage("demos", lambda: collect_demos(demo_dir, preset.demos.samples, cfg.actors, scene=False), log)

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
            collected: dict = {}

            def do_collect():
                from learner.cli import status_view

                fail_partial = os.environ.get("TAKEAD_FAIL_STAGE") == f"r{r}/collect:partial"

                def on_update(s):
                    if live:
                        live.update(status_view(s.to_json()))
                    if fail_partial and 0 < s.stored < cfg.samples:  # fault injection: die mid-collection
                        raise RuntimeError(f"injected failure in stage r{r}/collect after {s.stored} samples")

                status = collect(ckpt, r, cfg.samples, cfg.actors, str(out), preset.rollout, preset.takeover,
                                 policy_config(ckpt), demos=demo_dir, store=store, control=control,
                                 on_update=on_update)
                doc = status.to_json()
                (round_dir(out, r)).mkdir(parents=True, exist_ok=True)
                (round_dir(out, r) / "collect.json").write_text(json.dumps(doc, indent=1))
                collected.update(doc)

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
