"""``takead run``: the paper's Algorithm 1 end to end, resumable at every stage.

    demos → pre-training (round 0) → evaluate → for each round r:
        broadcast weights → collect takeovers → DAgger + SimPO → checkpoint (round r) → evaluate
    → the round with the best DS on ``run.eval_split`` (val) → evaluated once on the test split

Every round is evaluated on the validation split (``eval-val.json`` in its directory), the run's
round is chosen there (``chosen.json``), and only that round is evaluated on the test split
(``eval.json``): no choice sees the test split. With ``run.collect_below`` a round collects only
on the scenario types the previous round scored below it on (the paper's DS < 60).

``RUN_DIR/progress.json`` lists the completed stages and the per-round results; a stage is
marked only once its output is durable (demo shards, checkpoint directory, store index), so
``takead run --resume RUN_DIR`` after a crash at any point redoes at most the stage that was
running — and a collection continues to the round's target without re-collecting what the store
already holds. ``--resume RUN_DIR --rounds N`` adds rounds to a run, finished or not (the round
to test is then chosen again over all of them).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import ray

from actors.demo import collect_demos
from actors.rollout import takeover_schema
from learner.collect import CollectStatus, collect
from learner.roles import pools, pretrain_remote, request_rollout_resources, start_control, start_learner, start_store
from learner.tracking import RoundTracker, require_wandb
from takead.config import from_dict
from takead.errors import InputError
from takead.evaluate import evaluate_to_file
from takead.io import write_json
from takead.policy import checkpoint_policy
from takead.policy.agent import policy_config
from takead.policy.checkpoint import load_checkpoint, pack_checkpoint
from takead.presets import Preset, load_preset
from takead.runtime import init_ray
from takead.scenarios import split_routes

PROGRESS, SUMMARY, RUNCFG, CHOSEN = "progress.json", "summary.json", "run.json", "chosen.json"
# config entries a collection does not depend on (``RunRequest.collected`` may differ in them)
COLLECTION_FREE = ("learner.", "run.rounds:", "run.test_chosen:")


def eval_name(split: str) -> str:
    """A checkpoint's evaluation file on ``split`` (``eval.json`` is the test split's, as ``takead
    experiment`` and the report read it)."""
    return "eval.json" if split == "test" else f"eval-{split}.json"


@dataclass(frozen=True)
class RunRequest:
    """What ``takead run`` is asked for: a preset with overrides, and the run's inputs."""

    out: str
    """The run directory."""
    preset: str = "default"
    overrides: tuple[str, ...] = ()
    """``section.field=value`` on top of the preset."""
    rounds: int | None = None
    """``run.rounds`` (None: the preset's); a resumed run may raise it (more rounds)."""
    actors: int | None = None
    """``run.actors`` (None: the preset's); the one setting a resumed run may change."""
    demos: str | None = None
    """A demonstration directory to use (recorded there if short; None: ``OUT/demos``)."""
    init: str | None = None
    """Start from this checkpoint instead of pre-training."""
    collected: str | None = None
    """Take round 1's collection from this run instead of collecting it: a run from the same
    ``init`` whose config differs only in the learner's section (and ``run.rounds``,
    ``run.test_chosen``). Table V's variants learn from their seed's one set of takeovers."""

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


def stage_keys(rounds: int, pretrain: bool, test_chosen: bool) -> list[str]:
    """A run's stages in the order :meth:`RoundLoop.run` runs them (the keys of ``progress.json``)."""
    keys = (["demos", "pretrain"] if pretrain else []) + ["r0/eval"]
    keys += [f"r{r}/{s}" for r in range(1, rounds + 1) for s in ("collect", "learn", "eval")]
    return keys + (["test"] if test_chosen else [])


def _tests_chosen(test_chosen: bool, eval_split: str) -> bool:
    return test_chosen and eval_split != "test"


def run_stages(out: Path) -> dict | None:
    """Where the run in ``out`` stands (``takead status``): its stages in order, those done, and the
    first one not done (running now, or next if the run stopped); None if ``out`` holds no run."""
    if not (out / RUNCFG).is_file():
        return None
    doc = json.loads((out / RUNCFG).read_text())
    run_cfg = doc["config"]["run"]
    stages = stage_keys(run_cfg["rounds"], not doc["request"].get("init"),
                        _tests_chosen(run_cfg.get("test_chosen", False), run_cfg.get("eval_split", "test")))
    done = json.loads((out / PROGRESS).read_text())["done"] if (out / PROGRESS).is_file() else []
    return {"stages": stages, "done": [s for s in stages if s in done],
            "current": next((s for s in stages if s not in done), None)}


def round_dir(out: Path, r: int) -> Path:
    return out / f"round-{r:02d}"


def _evaluate(ckpt_dir: Path, preset: Preset, r: int, extra: dict, reuse: bool = False, split: str | None = None) -> dict:
    """Evaluate a round's checkpoint on ``split`` (default ``run.eval_split``; ``reuse``: keep an
    evaluation the checkpoint already has for exactly these routes, e.g. an ``--init`` checkpoint
    evaluated before)."""
    split = split or preset.run.eval_split
    specs = split_routes(split, None, preset.run.eval_routes or None)
    old = ckpt_dir / eval_name(split)
    doc = json.loads(old.read_text()) if reuse and old.is_file() else None
    same = doc is not None and doc.get("split") == split and \
        [(x["scenario"], x["seed"]) for x in doc.get("routes", [])] == [(s.scenario, s.seed) for s in specs]
    if not same:
        workers = preset.run.eval_workers
        doc = evaluate_to_file(checkpoint_policy(str(ckpt_dir)), specs, old, workers, pools(workers), {"split": split})
    return {"round": r, **{k: v for k, v in doc.items() if k != "routes"}, **extra}


def weak_types(eval_doc: dict, below: float) -> list[str]:
    """The scenario types whose mean route score in ``eval_doc`` is below ``below`` (DS)."""
    scores: dict[str, list[float]] = {}
    for route in eval_doc["routes"]:
        scores.setdefault(route["scenario"], []).append(route["score"])
    return [t for t, v in scores.items() if sum(v) / len(v) < below]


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
    ax.set_title(f"closed loop, {rounds[0].get('split', 'test')} split")
    fig.tight_layout()
    fig.savefig(out / "rounds.png", dpi=120)
    plt.close(fig)


PATHS = ("demos", "init", "collected")  # RunRequest's paths, saved in run.json relative to the run directory


def _request_json(request: RunRequest) -> dict:
    """``request`` as ``run.json`` keeps it: without ``out``, and its paths relative to the run
    directory, so that a work directory moved or copied whole (another machine, ``results/runs/``
    beside its IL and demos) still resumes."""
    out = Path(request.out).resolve()
    doc = {k: v for k, v in asdict(request).items() if k != "out"}
    return {**doc, **{k: os.path.relpath(Path(doc[k]).resolve(), out) for k in PATHS if doc[k] is not None}}


def save_run_json(request: RunRequest, preset: Preset) -> None:
    """The run's ``run.json``: what it was asked for and the config it runs with."""
    write_json(Path(request.out) / RUNCFG, {"request": _request_json(request), "paths": "run", "config": asdict(preset)})


def saved_request(doc: dict, out: Path) -> dict:
    """The request a ``run.json`` (``doc``) in ``out`` was started with, its paths absolute: relative
    ones are the run directory's (``"paths": "run"``) or, in a run.json from before that, the cwd's."""
    base = Path(out) if doc.get("paths") == "run" else Path.cwd()
    req = dict(doc["request"])
    return {**req, **{k: str((base / req[k]).resolve()) for k in PATHS if req.get(k) is not None}}


def _same_path(a: str | None, b: str | None) -> bool:
    return (a is None) == (b is None) and (a is None or Path(a).resolve() == Path(b).resolve())


def _as_json(preset: Preset) -> dict:
    return json.loads(json.dumps(asdict(preset), default=str))


def _started(doc: dict, out: Path) -> Preset:
    """The config a run started with (its ``run.json``), as this code reads it: a field added since
    takes its default, which by this project's rule keeps the behaviour from before the field."""
    return from_dict(Preset, doc["config"], f"{out / RUNCFG} config")


def _changed(a: dict, b: dict, prefix: str = "") -> list[str]:
    """``section.field: a → b`` for every leaf where two configs (as JSON) differ."""
    out = []
    for k in sorted(set(a) | set(b)):
        x, y = a.get(k), b.get(k)
        if isinstance(x, dict) and isinstance(y, dict):
            out += _changed(x, y, f"{prefix}{k}.")
        elif x != y:
            out.append(f"{prefix}{k}: {x!r} → {y!r}")
    return out


def _differs(doc: dict, other: Path, preset: Preset, init: str | None, demos: str, free: tuple[str, ...]) -> list[str]:
    """How the run in ``other`` (its ``run.json``, ``doc``) differs from a run of ``preset`` from
    ``init`` on ``demos``: its config's drift outside the ``free`` prefixes, and whether init or demos
    differ; empty if they do not."""
    drift = [d for d in _changed(_as_json(_started(doc, other)), _as_json(preset)) if not d.startswith(free)]
    theirs = saved_request(doc, other)
    if not _same_path(theirs.get("init"), init) or not _same_path(theirs.get("demos") or str(other / "demos"), demos):
        drift.append("init or demos differ")
    return drift


def same_rounds(request: RunRequest, other: Path, rounds: int) -> bool:
    """Whether ``request``'s first ``rounds`` rounds are those the run in ``other`` has finished:
    the same config (but for ``run.rounds`` / ``run.test_chosen``), init and demos, and round 1's
    takeovers taken from ``other`` (``RunRequest.collected``). Then the rounds need not be learned
    again: a Table V variant that is the headline run's own first round reads that round."""
    if not (other / RUNCFG).is_file() or not (other / PROGRESS).is_file() or request.init is None:
        return False
    doc = json.loads((other / RUNCFG).read_text())
    done = json.loads((other / PROGRESS).read_text())["done"]
    demos = request.demos or str(Path(request.out) / "demos")
    return (all(f"r{r}/eval" in done for r in range(1, rounds + 1))
            and not _differs(doc, other, request.config(), request.init, demos, ("run.rounds:", "run.test_chosen:"))
            and _same_path(request.collected, saved_request(doc, other).get("collected") or str(other)))


def _resolve(request: RunRequest, resume: bool, auto_resume: bool,
             log: Callable[[str], None] = print) -> tuple[RunRequest, Preset, bool]:
    """The request and config a run continues (``--resume``; ``--auto-resume`` when ``out`` holds the
    same run), or ``request`` and its config for a new run; refuses what would mix two runs.

    A continued run keeps the config it started with (``run.json``), whatever the preset files say
    now, with only the rounds and actors as asked."""
    out = Path(request.out)
    saved_doc = json.loads((out / RUNCFG).read_text()) if (out / RUNCFG).is_file() else None
    saved = None
    if saved_doc is not None:
        fields = {**saved_request(saved_doc, out), "out": request.out}
        saved = RunRequest(**{**fields, "overrides": tuple(fields["overrides"])})
    if auto_resume and saved is not None:  # a retried job: continue the run it started, if it is this one
        def key(cfg: dict) -> dict:  # the resolved config, whatever the pool size
            return {**cfg, "run": {k: v for k, v in cfg["run"].items() if k != "actors"}}

        asked = _as_json(request.config())
        if key(asked) != key(_as_json(_started(saved_doc, out))) or not _same_path(saved.demos, request.demos) \
                or not _same_path(saved.init, request.init) or not _same_path(saved.collected, request.collected):
            raise InputError(f"--auto-resume {out}: it holds another run (preset {saved.preset!r} with "
                             f"{list(saved.overrides)}, rounds {saved.rounds}, demos {saved.demos}, init {saved.init}, "
                             f"collected {saved.collected}); "
                             f"asked for {request.preset!r} with {list(request.overrides)}, rounds {request.rounds}, "
                             f"demos {request.demos}, init {request.init}: use another --out")
        resume = True
    if resume:
        if saved is None:
            raise InputError(f"--resume {out}: no {RUNCFG} (not a run directory)")
        rounds = saved_doc["config"]["run"]["rounds"]
        if request.rounds is not None and request.rounds < rounds:
            raise InputError(f"--resume {out} --rounds {request.rounds}: the run was asked for {rounds} rounds; "
                             "a resumed run can add rounds, not drop them")
        request = replace(saved, actors=request.actors if request.actors is not None else saved.actors,
                          rounds=request.rounds if request.rounds is not None else saved.rounds)
        now, started = request.config(), _started(saved_doc, out)
        preset = replace(started, run=replace(started.run, rounds=now.run.rounds, actors=now.run.actors))
        drift = _changed(_as_json(preset), _as_json(now))
        if drift:
            log(f"{out}: its preset resolves differently today ({'; '.join(drift)}); the run continues with "
                f"the config it started with ({RUNCFG})")
        return request, preset, True
    if (out / PROGRESS).exists():
        raise InputError(f"{out} already holds a run; continue it with --resume or choose another --out")
    return request, request.config(), False


class RoundLoop:
    """The stages of one run, each a method; :meth:`run` calls them through :class:`Progress`."""

    def __init__(self, request: RunRequest, preset: Preset, prog: Progress, log: Callable[[str], None],
                 on_status: Callable[[CollectStatus], None] | None):
        self.out, self.preset, self.prog, self.log, self.on_status = Path(request.out), preset, prog, log, on_status
        self.init, self.collected = request.init, request.collected
        self.provenance = {"preset": request.preset, "overrides": list(request.overrides)}  # in every checkpoint
        self.demo_dir = request.demos or str(self.out / "demos")
        self.first = Path(request.init) if request.init else round_dir(self.out, 0)
        self._store = self._control = None
        self.tracker = RoundTracker(self.out, preset.run.wandb_project,
                                    {**self.provenance, "config": json.loads(json.dumps(asdict(preset), default=str))})

    def run(self) -> list[dict]:
        cfg = self.preset.run
        try:
            for key in stage_keys(cfg.rounds, not self.init, _tests_chosen(cfg.test_chosen, cfg.eval_split)):
                self.prog.stage(key, self.stage(key), self.log)
        except BaseException:
            self.tracker.close(exit_code=1)  # the W&B run shows as failed; a resume continues it
            raise
        finally:
            self.tracker.close()
            if self._store is not None:
                request_rollout_resources(0, {})
                ray.kill(self._control, no_restart=True)
                ray.kill(self._store)
        write_summary(self.out, self.prog.rounds)
        return self.prog.rounds

    def stage(self, key: str) -> Callable[[], None]:
        """The method that does stage ``key`` of :func:`stage_keys`."""
        if "/" not in key:
            return {"demos": self.demos, "pretrain": self.pretrain, "test": self.test_chosen}[key]
        r, what = int(key.split("/")[0][1:]), key.split("/")[1]
        if r == 0:
            return lambda: self.record(0, self.first, {})
        return lambda: {"collect": self.collect, "learn": self.learn, "eval": self.evaluate}[what](r)

    def services(self):
        """The replay store and the pool control, started by the first stage that needs them (a
        resumed run whose rounds are all done starts neither)."""
        if self._store is None:
            self._store = start_store(str(self.out / "store"), takeover_schema(load_checkpoint(self.first)),
                                      self.demo_dir)
            self._control = start_control(self.preset.run.actors, self.preset.rollout.slots)  # `takead scale` resizes it
        return self._store, self._control

    def previous(self, r: int) -> Path:
        return self.first if r == 1 else round_dir(self.out, r - 1)

    def demos(self) -> None:
        actors = self.preset.run.actors
        collect_demos(self.demo_dir, self.preset.demos.samples, actors, scene=self.preset.demos.scene, pools=pools(actors),
                      expert=self.preset.expert, noise=self.preset.demos.noise)

    def pretrain(self) -> None:
        p = self.preset
        pretrain_remote(self.demo_dir, str(round_dir(self.out, 0)), str(self.out / "tensorboard" / "pretrain"), p.model,
                        p.pretrain, asdict(p.policy), {**self.provenance, "data": self.demo_dir})

    def record(self, r: int, ckpt_dir: Path, extra: dict) -> None:
        doc = _evaluate(ckpt_dir, self.preset, r, extra, reuse=r == 0 and bool(self.init))
        self.prog.rounds = sorted([x for x in self.prog.rounds if x["round"] != r] + [doc], key=lambda x: x["round"])
        self.tracker.log(doc)
        self.log(f"round {r}: DS {doc['ds']:.2f}, SR {doc['sr']:.2f}")

    def rollout(self, r: int):
        """Round ``r``'s rollout config: with ``run.collect_below``, only the types the previous
        round's evaluation scored below it on (every type if none)."""
        below, rollout = self.preset.run.collect_below, self.preset.rollout
        if not below:
            return rollout
        doc = json.loads((self.previous(r) / eval_name(self.preset.run.eval_split)).read_text())
        weak = weak_types(doc, below)
        self.log(f"round {r}: collecting on {', '.join(weak) or 'every type (none below ' + str(below) + ')'}")
        return replace(rollout, scenarios=tuple(weak))

    def collect(self, r: int) -> None:
        if r == 1 and self.collected:
            return self.adopt(Path(self.collected))
        cfg, ckpt = self.preset.run, load_checkpoint(self.previous(r))
        store, control = self.services()
        rollout = self.rollout(r)
        status = collect(ckpt, r, cfg.samples, cfg.actors, str(self.out), rollout, self.preset.takeover,
                         policy_config(ckpt), demos=self.demo_dir, store=store, control=control,
                         on_update=self.on_status, expert=self.preset.expert)
        round_dir(self.out, r).mkdir(parents=True, exist_ok=True)
        write_json(round_dir(self.out, r) / "collect.json", {**status.to_json(), "scenarios": list(rollout.scenarios)})

    def adopt(self, source: Path) -> None:
        """Round 1's collection is ``source``'s (``RunRequest.collected``): its takeovers copied into
        this run's store and its ``collect.json`` kept, once it is checked to be what this run would
        have collected."""
        doc = json.loads((source / RUNCFG).read_text()) if (source / RUNCFG).is_file() else None
        done = json.loads((source / PROGRESS).read_text())["done"] if (source / PROGRESS).is_file() else []
        if self.init is None or doc is None or "r1/collect" not in done:
            raise InputError(f"collected {source}: no finished round-1 collection there from an --init checkpoint")
        drift = _differs(doc, source, self.preset, self.init, self.demo_dir, COLLECTION_FREE)
        if drift:
            raise InputError(f"collected {source}: collected with another config or policy "
                             f"({'; '.join(drift)}); it cannot stand for this run's")
        store, _ = self.services()
        samples = ray.get(store.adopt.remote(str(source / "store"), 1))
        status = json.loads((round_dir(source, 1) / "collect.json").read_text())
        round_dir(self.out, 1).mkdir(parents=True, exist_ok=True)
        write_json(round_dir(self.out, 1) / "collect.json", {**status, "collected_by": os.path.relpath(source, self.out)})
        self.log(f"round 1: {samples} takeover samples from {source}")

    def learn(self, r: int) -> None:
        prev = self.previous(r)
        packed = ray.put(pack_checkpoint(load_checkpoint(prev)))
        state = str(prev) if (prev / "learner.json").exists() else None
        store, _ = self.services()
        learner = start_learner(packed, self.preset.learner, str(self.out / "tensorboard" / "learner"), state)
        try:
            dagger_src = ray.get(store.dagger_sources.remote(r))
            simpo_src = ray.get(store.simpo_sources.remote(r))
            losses = ray.get(learner.train_round.remote(dagger_src, simpo_src))
            meta = {"round": r, **self.provenance, "losses": losses,
                    "store": ray.get(store.figures.remote())["stats"]}
            ray.get(learner.checkpoint.remote(str(round_dir(self.out, r)), json.loads(json.dumps(meta, default=str))))
        finally:
            ray.kill(learner)
        for stage, m in losses.items():
            self.log(f"  {stage}: " + ", ".join(f"{k} {v:.4g}" for k, v in m.items() if isinstance(v, float)))

    def evaluate(self, r: int) -> None:
        c = json.loads((round_dir(self.out, r) / "collect.json").read_text())
        stored = c.get("store", {}).get("round", {})
        extra = {"takeover_samples": c["stored"], "takeovers": c["totals"]["takeovers"],
                 "collection_takeovers_per_km": c["totals"]["takeovers_per_km"], "discarded": c["totals"]["discarded"],
                 "collection_env_steps_per_s": c["totals"].get("mean_env_steps_per_s"),
                 "collection_km": c["totals"].get("km"),
                 # what the round's learning used of the expert: every label, and by where it sits
                 "expert_labels": stored.get("expert_labels", c["stored"] + stored.get("policy_samples", 0)),
                 "labels": stored.get("labels")}
        self.record(r, round_dir(self.out, r), extra)

    def test_chosen(self) -> None:
        """The round with the best DS on ``eval_split`` (the earliest of equals), evaluated once on
        the test split; ``chosen.json`` records both."""
        best = max(self.prog.rounds, key=lambda x: (x["ds"], -x["round"]))
        ckpt = self.first if best["round"] == 0 else round_dir(self.out, best["round"])
        test = _evaluate(ckpt, self.preset, best["round"], {}, reuse=True, split="test")
        write_json(self.out / CHOSEN, {"round": best["round"], "chosen_by": f"best DS on {self.preset.run.eval_split}",
                                       "checkpoint": str(ckpt.relative_to(self.out)) if ckpt.is_relative_to(self.out)
                                       else str(ckpt.resolve()), self.preset.run.eval_split: best, "test": test})
        self.log(f"chosen round {best['round']} (DS {best['ds']:.2f} on {self.preset.run.eval_split}): "
                 f"test DS {test['ds']:.2f}, SR {test['sr']:.2f}")


def run(request: RunRequest, resume: bool = False, auto_resume: bool = False, log: Callable[[str], None] = print,
        on_status: Callable[[CollectStatus], None] | None = None,
        before_stage: Callable[[str], None] | None = None) -> list[dict]:
    """Run (or continue) the rounds of ``request``; returns the per-round results.

    ``on_status`` gets each collection's :class:`learner.collect.CollectStatus` as it changes;
    ``before_stage`` is called with each stage's key before it runs (a test seam: raising there
    is a crash at that stage)."""
    request, preset, resume = _resolve(request, resume, auto_resume, log)
    if request.collected and not request.init:
        raise InputError(f"{request.out}: a run takes round 1's takeovers from another (collected "
                         f"{request.collected}) only from the same --init checkpoint; give --init")
    out = Path(request.out)
    require_wandb(preset.run.wandb_project)
    out.mkdir(parents=True, exist_ok=True)
    prog = Progress(out, before_stage)
    saved = json.loads((out / RUNCFG).read_text()) if resume else None
    if saved is None or saved["config"]["run"]["rounds"] != preset.run.rounds:  # new, or extended by --rounds
        if saved is not None:
            log(f"extending {out} from {saved['config']['run']['rounds']} to {preset.run.rounds} rounds")
            prog.done = [k for k in prog.done if k != "test"]  # the round to test is chosen again
            prog.save()  # durable before any stage runs: a crash now must not keep the old choice
        save_run_json(request, preset)
    cfg = preset.run
    init_ray(num_cpus=max(cfg.actors, cfg.eval_workers))
    return RoundLoop(request, preset, prog, log, on_status).run()
