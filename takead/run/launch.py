"""``takead run``: a run directory's round loop, composed of in-process or Ray services, resumable
at every stage.

``RUN_DIR/progress.json`` lists the completed stages and the per-round results; a stage is marked
only once its output is durable (demo shards, checkpoint directory, store index), so ``takead run
--resume RUN_DIR`` after a crash at any point redoes at most the stage that was running — and a
collection continues to the round's target without re-collecting what the store already holds.
``--resume RUN_DIR --rounds N`` adds rounds to a run, finished or not (the round to test is then
chosen again over all of them). This module decides what a request continues (:func:`resolve`)
and composes the loop (:func:`run`); :mod:`takead.run.loop` runs it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

from takead.errors import InputError
from takead.policy.checkpoint import read_config
from takead.presets import Preset, load_preset
from takead.run.directory import RunDir, as_json, changed, same_path
from takead.run.loop import RoundLoop
from takead.run.roles.ray_services import RayServices
from takead.run.services import LocalServices, Services
from takead.run.status import CollectStatus
from takead.run.tracker import require_wandb
from takead.scenarios import check_scenarios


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
    """A demonstration directory to use (None: ``OUT/demos``). A run that pre-trains records demos there
    until it holds ``demos.samples``; a run from ``init`` records none, and its DAgger needs this one."""
    init: str | None = None
    """Start from this checkpoint instead of pre-training."""
    collected: str | None = None
    """Take round 1's collection from this run instead of collecting it: a run from the same
    ``init`` whose config differs only in the learner's section (and ``run.rounds``,
    ``run.test_chosen``). Table V's variants learn from their seed's one set of takeovers."""

    def config(self) -> Preset:
        extra = [f"run.{k}={v}" for k, v in (("rounds", self.rounds), ("actors", self.actors)) if v is not None]
        return load_preset(self.preset, [*self.overrides, *extra])

    def json(self) -> dict:
        """The request as ``run.json`` keeps it (without ``out``)."""
        return {k: v for k, v in asdict(self).items() if k != "out"}


def save_run_json(request: RunRequest, preset: Preset) -> None:
    """The run's ``run.json``: what it was asked for and the config it runs with."""
    RunDir(request.out).write_run(request.json(), asdict(preset))


def saved(rundir: RunDir) -> RunRequest:
    """The request the run in ``rundir`` was started with (its paths absolute)."""
    fields = {**rundir.request(), "out": str(rundir.path)}
    return RunRequest(**{**fields, "overrides": tuple(fields["overrides"])})


def resolve(request: RunRequest, resume: bool, auto_resume: bool,
            log: Callable[[str], None] = print) -> tuple[RunRequest, Preset, bool]:
    """The request and config a run continues (``--resume``; ``--auto-resume`` when ``out`` holds the
    same run), or ``request`` and its config for a new run; refuses what would mix two runs.

    A continued run keeps the config it started with (``run.json``), whatever the preset files say
    now, with only the rounds and actors as asked."""
    rundir = RunDir(request.out)
    out = rundir.path
    old = saved(rundir) if rundir.exists() else None
    if auto_resume and old is not None:  # a retried job: continue the run it started, if it is this one
        def key(cfg: dict) -> dict:  # the resolved config, whatever the pool size
            return {**cfg, "run": {k: v for k, v in cfg["run"].items() if k != "actors"}}

        if key(as_json(request.config())) != key(as_json(rundir.config())) or not same_path(old.demos, request.demos) \
                or not same_path(old.init, request.init) or not same_path(old.collected, request.collected):
            raise InputError(f"--auto-resume {out}: it holds another run (preset {old.preset!r} with "
                             f"{list(old.overrides)}, rounds {old.rounds}, demos {old.demos}, init {old.init}, "
                             f"collected {old.collected}); "
                             f"asked for {request.preset!r} with {list(request.overrides)}, rounds {request.rounds}, "
                             f"demos {request.demos}, init {request.init}: use another --out")
        resume = True
    if resume:
        if old is None:
            raise InputError(f"--resume {out}: no {RunDir.RUN} (not a run directory)")
        started = rundir.config()
        if request.rounds is not None and request.rounds < started.run.rounds:
            raise InputError(f"--resume {out} --rounds {request.rounds}: the run was asked for {started.run.rounds} "
                             "rounds; a resumed run can add rounds, not drop them")
        request = replace(old, actors=request.actors if request.actors is not None else old.actors,
                          rounds=request.rounds if request.rounds is not None else old.rounds)
        now = request.config()
        preset = replace(started, run=replace(started.run, rounds=now.run.rounds, actors=now.run.actors))
        drift = changed(as_json(preset), as_json(now))
        if drift:
            log(f"{out}: its preset resolves differently today ({'; '.join(map(str, drift))}); the run continues with "
                f"the config it started with ({RunDir.RUN})")
        return request, preset, True
    if (out / RunDir.PROGRESS).exists():
        raise InputError(f"{out} already holds a run; continue it with --resume or choose another --out")
    if out.is_file() or (out.is_dir() and old is None and any(out.iterdir())):
        raise InputError(f"--out {out}: {'a file' if out.is_file() else 'a directory that holds other files, not a run'}; "
                         "a run starts in a new or empty directory")
    config = request.config()
    check_scenarios(config.rollout.scenarios)  # before any stage: an actor would fail on it much later
    return request, config, False


def services_for(preset: Preset, local: bool) -> Services:
    """The services a run of ``preset`` runs on: this process (``local``), or Ray."""
    cfg = preset.run
    if local:
        return LocalServices(cfg.actors)
    return RayServices(max(cfg.actors, cfg.eval_workers), cfg.actors, preset.rollout.slots)


def run(request: RunRequest, resume: bool = False, auto_resume: bool = False, log: Callable[[str], None] = print,
        on_status: Callable[[CollectStatus], None] | None = None,
        before_stage: Callable[[str], None] | None = None, local: bool = False,
        services: Services | None = None) -> list[dict]:
    """Run (or continue) the rounds of ``request``; returns the per-round results.

    ``local``: every service in this process (no Ray); ``services``: these instead (the tests'
    :class:`takead.run.fakes.FakeServices`); ``on_status`` gets each collection's
    :class:`takead.run.status.CollectStatus` as it changes; ``before_stage`` is called with each
    stage's key before it runs (a test seam: raising there is a crash at that stage)."""
    request, preset, resume = resolve(request, resume, auto_resume, log)
    if request.collected and not request.init:
        raise InputError(f"{request.out}: a run takes round 1's takeovers from another (collected "
                         f"{request.collected}) only from the same --init checkpoint; give --init")
    if request.init and not request.demos and preset.learner.dagger and not resume:
        raise InputError(f"--init {request.init} without --demos: a run from a checkpoint records no demonstrations, "
                         "and DAgger replays them; add --demos DIR (the demos the checkpoint learned from, e.g. "
                         "results/work/demos) or --set learner.dagger=false")
    if request.init and not resume:  # checked before the run directory exists: a refused run leaves nothing
        read_config(request.init)
    if request.collected and not resume and not RunDir(request.collected).exists():
        raise InputError(f"--collected {request.collected}: not a run directory (no run.json)")
    rundir = RunDir(request.out)
    require_wandb(preset.run.wandb_project)
    rundir.path.mkdir(parents=True, exist_ok=True)
    prog = rundir.progress(before_stage)
    before = rundir.config().run.rounds if resume else None
    if before != preset.run.rounds:  # new, or extended by --rounds
        if before is not None:
            log(f"extending {rundir.path} from {before} to {preset.run.rounds} rounds")
            prog.done = [k for k in prog.done if k != "test"]  # the round to test is chosen again
            prog.save()  # durable before any stage runs: a crash now must not keep the old choice
        save_run_json(request, preset)
    loop = RoundLoop(services or services_for(preset, local), rundir, preset, prog, log, on_status, request.init, request.demos,
                     request.collected, {"preset": request.preset, "overrides": list(request.overrides)})
    return loop.run()
