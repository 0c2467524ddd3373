"""The work directory every experiment writes to, and what the experiments share there: their config,
the wall time of each product (``times.json``), evaluations, the probe routes' takeover rate, and
reading a run's chosen checkpoint."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path

from takead.actors.policies import policy_spec
from takead.app.definitions import (
    SAME_AS,
    TIMES,
    ZERO_SHOT,
)
from takead.errors import InputError
from takead.evaluate import evaluate, evaluate_to_file, report
from takead.io import write_json
from takead.run.directory import RunDir, differs, same_path
from takead.run.launch import RunRequest
from takead.run.roles.ray_pool import pools
from takead.scenarios import split_routes


@dataclass(frozen=True)
class ExperimentConfig:
    """What ``takead experiment`` runs (defaults: the ``default`` preset on this machine)."""

    work: str = "results/work"
    preset: str = "default"
    seeds: tuple[int, ...] = (0, 1, 2)
    """Seeds of Table I/II's rows (IL and each of ``ROWS``): pre-training seed (and validation split), learner seed."""
    rounds: int | None = None
    """Post-optimisation rounds of the rows' runs (None: the preset's ``run.rounds``); the tables
    report the round each run chose on val."""
    strategy_rounds: int = 1
    """Rounds of each Table V variant (the paper's Table V is one round: its both-stages row, 65.85, is Fig. 4's round 1)."""
    actors: int = 2
    workers: int = 2
    zero_shot_episodes: int = 20
    zero_shot_envs: tuple[str, ...] = ZERO_SHOT
    """Table III's highway-env environments (default: all four)."""
    videos: int | None = None
    """Render the first N of Fig. 5's routes only (None: the three fixed ones and the two whose
    score post-optimisation changed most)."""
    overrides: tuple[str, ...] = ()
    """Extra ``section.field=value`` for every run (e.g. a smaller budget)."""
    eval_routes: int | None = None
    """Evaluate on the first N test routes only (None: the whole test split)."""
    checkpoints: str = "results/checkpoints"
    """Where a report committed each row's seed-0 checkpoint (Table III reads one there when the row's
    run is not in the work directory)."""
    local: bool = False
    """Every run's services in this process (``takead run --local``); demos and evaluation on
    ``workers`` Ray workers still, as ``--workers`` says."""
    screen_seeds: int = 2
    """SimPO arms: how many seeds' val screens must be in before a setting is chosen and tested."""
    log: Callable[[str], None] = field(default=print, compare=False)

    def __post_init__(self) -> None:
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise InputError(f"seeds must be distinct and non-empty, got {self.seeds}")
        if self.rounds is not None and self.rounds < 1:
            raise InputError(f"rounds must be >= 1, got {self.rounds}")
        if self.screen_seeds < 1:
            raise InputError(f"screen_seeds must be >= 1, got {self.screen_seeds}")
        if self.videos is not None and self.videos < 1:
            raise InputError(f"videos must be >= 1, got {self.videos}")
        unknown = [e for e in self.zero_shot_envs if e not in ZERO_SHOT]
        if unknown or not self.zero_shot_envs:
            raise InputError(f"zero-shot environments {list(self.zero_shot_envs)}: must be some of {', '.join(ZERO_SHOT)}")


@contextmanager
def timed(work: Path, key: str):
    """Add the wall time of the block to ``work/times.json[key]`` (what the report's wall times read;
    a ``takead run`` keeps its own per stage in its progress.json)."""
    t0 = time.perf_counter()
    yield
    path = work / TIMES
    doc = json.loads(path.read_text()) if path.is_file() else {}
    doc[key] = round(doc.get(key, 0.0) + time.perf_counter() - t0, 1)
    write_json(path, doc)


def evaluate_row(policy: str, out: Path, cfg: ExperimentConfig, extra: dict | None = None, split: str = "test") -> dict:
    """``policy`` on ``split`` (its first ``cfg.eval_routes`` routes) → ``out``, unless ``out`` exists."""
    if out.is_file():
        return json.loads(out.read_text())
    cfg.log(f"evaluating {policy} on {split} -> {out}")
    work = Path(cfg.work)
    with timed(work, str(out.relative_to(work)) if out.is_relative_to(work) else out.name):
        return evaluate_to_file(policy_spec(policy), split_routes(split, None, cfg.eval_routes), out, cfg.workers,
                                pools(cfg.workers), {"split": split, **(extra or {})})


def probe(ckpt: Path, out: Path, takeover, expert, workers: int = 2, routes: int | None = None,
          name: str | None = None) -> dict:
    """``ckpt`` driven on the probe routes with the expert in shadow (``takeover``'s triggers take
    over; every trigger also evaluated on its own): ``out`` holds the summary, the takeovers per km
    and each trigger's starts per km (no per-route records: they are large). ``routes``: the first N only."""
    from takead.actors.shadow import shadowed_checkpoint
    from takead.actors.takeover import TRIGGERS, enabled
    from takead.coverage import coverage
    from takead.policy import PolicySpec
    from takead.scenarios import probe_routes

    spec = PolicySpec(str(ckpt), partial(shadowed_checkpoint, str(ckpt), asdict(takeover), asdict(expert), True))
    doc = report(name or str(ckpt), evaluate(spec, probe_routes()[:routes], workers, pools(workers)),
                 {"split": "train", "probe": True, "takeover": asdict(takeover)})
    on = enabled(takeover)
    summary = {k: v for k, v in doc.items() if k != "routes"} | {
        "triggers_on": list(on), "probe_routes": len(doc["routes"]),
        "starts_per_km": {t: coverage(doc, (t,), takeover.duration).starts_per_km for t in TRIGGERS},
        "union": coverage(doc, on, takeover.duration).record() if on else None}
    out.parent.mkdir(parents=True, exist_ok=True)  # round-00 of a run from --init has no directory of its own
    write_json(out, summary)
    return summary


def read_json(path: Path):
    """``path``'s JSON, or None if there is no such file."""
    return json.loads(path.read_text()) if path.is_file() else None


def strategy_run(work: Path, name: str, seed: int) -> Path:
    """The run behind Table V's variant ``name`` of ``seed``: ``t5-NAME-sS``, or the run it is the
    first rounds of (``SAME_AS``)."""
    key = f"t5-{name}-s{seed}"
    return work / ((read_json(work / SAME_AS) or {}).get(key) or key)


def chosen_checkpoint(run_dir: Path) -> Path:
    """The checkpoint of the round a finished ``takead run`` chose on val (its ``chosen.json``)."""
    return RunDir(run_dir).chosen_checkpoint()


def same_rounds(request: RunRequest, other: Path, rounds: int) -> bool:
    """Whether ``request``'s first ``rounds`` rounds are those the run in ``other`` has finished:
    the same config (but for ``run.rounds`` / ``run.test_chosen``), init and demos, and round 1's
    takeovers taken from ``other`` (``takead.run.launch.RunRequest.collected``). Then the rounds need not be learned
    again: a Table V variant that is the headline run's own first round reads that round."""
    theirs = RunDir(other)
    if not theirs.exists() or not (theirs.path / RunDir.PROGRESS).is_file() or request.init is None:
        return False
    done = theirs.done()
    demos = request.demos or str(Path(request.out) / "demos")
    return (all(f"r{r}/eval" in done for r in range(1, rounds + 1))
            and not differs(theirs, request.config(), request.init, demos, ("run.rounds", "run.test_chosen"))
            and same_path(request.collected, theirs.request().get("collected") or str(other)))
