"""A run directory, and the one class that names, reads and writes its files.

    RUN_DIR/
      run.json              what the run was asked for and the config it runs with (``format_version``)
      progress.json         completed stages, per-round results, per-stage wall times
      round-RR/             round RR's checkpoint (00 = imitation), its eval-val.json / eval.json,
                            the collection's collect.json
      store/round-RR/       the replay store's MCAP shards of round RR (the same round name)
      collect-status.json   the collection's live figures (``takead status``)
      summary.json, rounds.png   the per-round results once the run finishes
      chosen.json           the round chosen on ``run.eval_split``, tested once on the test split
      demos/, tensorboard/, wandb.json

Everything that reads a run (the loop and its resume, ``takead status``, ``takead experiment``,
``takead report``) goes through :class:`RunDir`. A ``run.json`` is read as the newest format:
each older ``format_version`` has one migration (:data:`MIGRATIONS`), so a status and a resume read
an old run alike. :func:`differs` says how a run's config, init and demos differ from a request's
(what ``--auto-resume``, ``--collected`` and Table V's shared rounds check).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from takead.config import from_dict
from takead.errors import InputError
from takead.io import round_name, write_json
from takead.presets import Preset

FORMAT_VERSION = 2
PATHS = ("demos", "init", "collected")
"""The request's paths, kept in ``run.json`` relative to the run directory."""


def eval_name(split: str) -> str:
    """A checkpoint's evaluation file on ``split`` (``eval.json`` is the test split's)."""
    return "eval.json" if split == "test" else f"eval-{split}.json"


def stage_keys(rounds: int, pretrain: bool, test_chosen: bool) -> list[str]:
    """A run's stages in the order the round loop runs them (the keys of ``progress.json``)."""
    keys = (["demos", "pretrain"] if pretrain else []) + ["r0/eval"]
    keys += [f"r{r}/{s}" for r in range(1, rounds + 1) for s in ("collect", "learn", "eval")]
    return keys + (["test"] if test_chosen else [])


def preset_stages(preset: Preset, pretrain: bool) -> list[str]:
    """The stages a run of ``preset`` runs (it tests the chosen round only when it chose on a split
    other than test)."""
    run = preset.run
    return stage_keys(run.rounds, pretrain, run.test_chosen and run.eval_split != "test")


def _v0_to_v1(doc: dict, out: Path) -> dict:
    """Format 0 kept the request's paths relative to the cwd it ran in (read as today's cwd, as
    it always was); format 1 keeps them relative to the run directory."""
    req = dict(doc["request"])
    for k in PATHS:
        if req.get(k) is not None:
            req[k] = os.path.relpath(Path(req[k]).resolve(), out.resolve())
    return {**doc, "request": req, "paths": "run"}


def _v1_to_v2(doc: dict, out: Path) -> dict:
    """Runs from before ``run.eval_split`` / ``run.test_chosen`` evaluated every round on the test
    split and chose no round: so they read, not with today's defaults (val, true)."""
    run = {"eval_split": "test", "test_chosen": False, **doc["config"]["run"]}
    return {**doc, "config": {**doc["config"], "run": run}}


MIGRATIONS: dict[int, Callable[[dict, Path], dict]] = {0: _v0_to_v1, 1: _v1_to_v2}
"""``MIGRATIONS[v]`` turns a format-``v`` ``run.json`` into format ``v + 1``."""


def format_of(doc: dict) -> int:
    return doc.get("format_version", 1 if doc.get("paths") == "run" else 0)


def migrate(doc: dict, out: Path) -> dict:
    """``doc`` (a ``run.json`` of ``out``, any format) as the newest format."""
    v = format_of(doc)
    if v > FORMAT_VERSION:
        raise InputError(f"{out / RunDir.RUN}: format_version {v} is newer than this code reads ({FORMAT_VERSION})")
    while v < FORMAT_VERSION:
        doc, v = MIGRATIONS[v](doc, out), v + 1
    return {**doc, "format_version": FORMAT_VERSION}


class Progress:
    """The run's ``progress.json``: completed stages, per-round results, per-stage wall times."""

    def __init__(self, path: Path, before_stage: Callable[[str], None] | None = None):
        self.path = path
        doc = json.loads(path.read_text()) if path.exists() else {"done": [], "rounds": []}
        self.done: list[str] = doc["done"]
        self.rounds: list[dict] = doc["rounds"]
        self.seconds: dict[str, float] = doc.get("seconds", {})  # wall time of each finished stage
        self.before_stage = before_stage

    def save(self) -> None:
        write_json(self.path, {"done": self.done, "rounds": self.rounds, "seconds": self.seconds})

    def record(self, doc: dict) -> None:
        """Round ``doc["round"]``'s result, replacing an earlier one of that round."""
        self.rounds = sorted([x for x in self.rounds if x["round"] != doc["round"]] + [doc], key=lambda x: x["round"])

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


class RunDir:
    """One run's directory (module docstring): its files' names and their reading and writing."""

    RUN, PROGRESS, SUMMARY, CHOSEN = "run.json", "progress.json", "summary.json", "chosen.json"
    STATUS, PLOT = "collect-status.json", "rounds.png"

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    # -- names ------------------------------------------------------------------------------------
    def round(self, r: int) -> Path:
        return self.path / round_name(r)

    @property
    def store(self) -> Path:
        return self.path / "store"

    @property
    def demos(self) -> Path:
        return self.path / "demos"

    def tensorboard(self, name: str) -> Path:
        return self.path / "tensorboard" / name

    # -- run.json ---------------------------------------------------------------------------------
    def exists(self) -> bool:
        """Whether the directory holds a run (its ``run.json``)."""
        return (self.path / self.RUN).is_file()

    def doc(self) -> dict | None:
        """``run.json`` as the newest format (:func:`migrate`); None if there is none."""
        path = self.path / self.RUN
        return migrate(json.loads(path.read_text()), self.path) if path.is_file() else None

    def write_run(self, request: dict, config: dict) -> None:
        """``run.json``: the request (its :data:`PATHS` made relative to the run directory) and config."""
        out = self.path.resolve()
        req = {**request, **{k: os.path.relpath(Path(request[k]).resolve(), out) for k in PATHS
                              if request.get(k) is not None}}
        write_json(self.path / self.RUN, {"format_version": FORMAT_VERSION, "request": req, "paths": "run",
                                          "config": config})

    def request(self) -> dict:
        """The request the run was started with, its paths absolute."""
        req = dict(self._doc()["request"])
        return {**req, **{k: str((self.path / req[k]).resolve()) for k in PATHS if req.get(k) is not None}}

    def config(self) -> Preset:
        """The config the run started with, as this code reads it (a field added since its format
        takes its default)."""
        return from_dict(Preset, self._doc()["config"], f"{self.path / self.RUN} config")

    def _doc(self) -> dict:
        doc = self.doc()
        if doc is None:
            raise InputError(f"{self.path}: no {self.RUN} (not a run directory)")
        return doc

    # -- progress ---------------------------------------------------------------------------------
    def progress(self, before_stage: Callable[[str], None] | None = None) -> Progress:
        return Progress(self.path / self.PROGRESS, before_stage)

    def done(self) -> list[str]:
        """The stages completed so far."""
        path = self.path / self.PROGRESS
        return json.loads(path.read_text())["done"] if path.is_file() else []

    def stages(self) -> list[str]:
        """The run's stages in order, from its config (what a resume would run)."""
        return preset_stages(self.config(), not self._doc()["request"].get("init"))

    def standing(self) -> dict | None:
        """Where the run stands (``takead status``): its stages, those done, and the first one not
        done (running now, or next if the run stopped); None if the directory holds no run."""
        if not self.exists():
            return None
        stages, done = self.stages(), set(self.done())
        return {"stages": stages, "done": [s for s in stages if s in done],
                "current": next((s for s in stages if s not in done), None)}

    # -- results ----------------------------------------------------------------------------------
    def rounds(self) -> list[dict] | None:
        """The per-round results: ``summary.json``, or ``progress.json``'s while the run goes on."""
        for name, key in ((self.SUMMARY, None), (self.PROGRESS, "rounds")):
            path = self.path / name
            if path.is_file():
                doc = json.loads(path.read_text())
                return doc if key is None else doc.get(key)
        return None

    def write_summary(self, rounds: list[dict]) -> None:
        """``summary.json`` and its plot, ``rounds.png``."""
        write_json(self.path / self.SUMMARY, rounds)
        rounds_plot(rounds, self.path / self.PLOT)

    def chosen(self) -> dict | None:
        """``chosen.json`` (the round chosen and its test evaluation), None before the run has one."""
        path = self.path / self.CHOSEN
        return json.loads(path.read_text()) if path.is_file() else None

    def write_chosen(self, doc: dict) -> None:
        write_json(self.path / self.CHOSEN, doc)

    def chosen_checkpoint(self) -> Path:
        """The checkpoint of the round the finished run chose."""
        doc = self.chosen()
        if doc is None:
            raise InputError(f"{self.path / self.CHOSEN}: missing (the run has not finished, or ran with "
                             "run.test_chosen=false)")
        ckpt = Path(doc["checkpoint"])
        return ckpt if ckpt.is_absolute() else self.path / ckpt


# -- comparing runs ---------------------------------------------------------------------------------
def same_path(a: str | None, b: str | None) -> bool:
    return (a is None) == (b is None) and (a is None or Path(a).resolve() == Path(b).resolve())


def as_json(preset: Preset) -> dict:
    return json.loads(json.dumps(asdict(preset), default=str))


@dataclass(frozen=True)
class Change:
    """One config leaf where two runs differ: its field path (``("learner", "dagger_lr")``) and values."""

    path: tuple[str, ...]
    before: object
    after: object

    def within(self, fields: tuple[str, ...]) -> bool:
        """Whether the leaf is one of ``fields`` or lies in one of them (``"learner"``: the section)."""
        return any(self.path[:len(f.split("."))] == tuple(f.split(".")) for f in fields)

    def __str__(self) -> str:
        return f"{'.'.join(self.path)}: {self.before!r} → {self.after!r}"


def changed(a: dict, b: dict, path: tuple[str, ...] = ()) -> list[Change]:
    """Every leaf where two configs (as JSON) differ."""
    out = []
    for k in sorted(set(a) | set(b)):
        x, y = a.get(k), b.get(k)
        if isinstance(x, dict) and isinstance(y, dict):
            out += changed(x, y, (*path, k))
        elif x != y:
            out.append(Change((*path, k), x, y))
    return out


def differs(other: RunDir, preset: Preset, init: str | None, demos: str, free: tuple[str, ...]) -> list[str]:
    """How the run in ``other`` differs from a run of ``preset`` from ``init`` on ``demos``: its
    config's changes outside the ``free`` fields and sections (``"learner"``, ``"run.rounds"``), and
    whether init or demos differ; empty if not."""
    drift = [str(c) for c in changed(as_json(other.config()), as_json(preset)) if not c.within(free)]
    theirs = other.request()
    if not same_path(theirs.get("init"), init) or not same_path(theirs.get("demos") or str(other.demos), demos):
        drift.append("init or demos differ")
    return drift


def rounds_plot(rounds: list[dict], path: Path) -> None:
    """DS and SR per round, one small figure."""
    import matplotlib  # lazy: pyplot only where a figure is drawn, on the Agg backend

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
    ax.set_title(f"closed loop, {rounds[0].get('split', 'test') if rounds else 'test'} split")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
