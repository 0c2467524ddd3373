"""The round loop: the paper's Algorithm 1, one stage at a time, on whatever services it is given.

    demos → pre-training (round 0) → evaluate → for each round r:
        collect (the previous round's policy drives, the shadow expert takes over) → learn
        (DAgger + SimPO) → checkpoint (round r) → evaluate
    → the round with the best DS on ``run.eval_split`` (val) → evaluated once on the test split

Every round is evaluated on the validation split (``eval-val.json`` in its directory), the run's
round is chosen there (``chosen.json``), and only that round is evaluated on the test split
(``eval.json``): no choice sees the test split. With ``run.collect_below`` a round collects only
on the scenario types the previous round scored below it on (the paper's DS < 60).

The loop does bookkeeping only: it names stages, reads and writes the run directory
(:class:`takead.run.directory.RunDir`), and asks its :class:`takead.run.services.Services` for the work —
in this process (:class:`~takead.run.services.LocalServices`) or on Ray
(:class:`takead.run.roles.ray_services.RayServices`). It imports no Ray.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path

from takead.actors.rollout import RolloutSpec
from takead.errors import InputError
from takead.io import write_json
from takead.learner.round_learner import PretrainJob
from takead.learner.round_losses import RoundLosses
from takead.metrics import EvaluationSummary
from takead.policy.agent import policy_config
from takead.policy.checkpoint import load_checkpoint
from takead.presets import Preset
from takead.run.directory import Progress, RunDir, as_json, differs, eval_name, preset_stages
from takead.run.services import Services
from takead.run.status import CollectionRecord, CollectStatus
from takead.run.tracker import RoundTracker
from takead.scenarios import split_routes

COLLECTION_FREE = ("learner", "run.rounds", "run.test_chosen")
"""Config fields and sections a collection does not depend on (a run's ``collected`` source may differ in them)."""


def weak_types(eval_doc: dict, below: float) -> list[str]:
    """The scenario types whose mean route score in ``eval_doc`` is below ``below`` (DS)."""
    scores: dict[str, list[float]] = {}
    for route in eval_doc["routes"]:
        scores.setdefault(route["scenario"], []).append(route["score"])
    return [t for t, v in scores.items() if sum(v) / len(v) < below]


class RoundLoop:
    """The stages of one run, each a method; :meth:`run` calls them through the run's
    :class:`~takead.run.directory.Progress`.

    ``init``: start from this checkpoint instead of pre-training; ``demos``: the demonstration
    directory (default ``RUN_DIR/demos``); ``collected``: take round 1's collection from this run;
    ``provenance``: what goes into every checkpoint's meta (preset and overrides)."""

    def __init__(self, services: Services, rundir: RunDir, preset: Preset, progress: Progress,
                 log: Callable[[str], None] = print, on_status: Callable[[CollectStatus], None] | None = None,
                 init: str | None = None, demos: str | None = None, collected: str | None = None,
                 provenance: dict | None = None):
        self.services, self.dir, self.preset, self.prog = services, rundir, preset, progress
        self.log, self.on_status = log, on_status
        self.init, self.collected = init, collected
        self.provenance = provenance or {}
        self.demo_dir = demos or str(rundir.demos)
        self.first = Path(init) if init else rundir.round(0)
        self._store = None
        self.tracker = RoundTracker(rundir.path, preset.run.wandb_project,
                                    {**self.provenance, "config": as_json(preset)})

    def run(self) -> list[dict]:
        try:
            for key in preset_stages(self.preset, not self.init):
                self.prog.stage(key, self.stage(key), self.log)
        except BaseException:
            self.tracker.close(exit_code=1)  # the W&B run shows as failed; a resume continues it
            raise
        finally:
            self.tracker.close()
            self.services.close()
        self.dir.write_summary(self.prog.rounds)
        return self.prog.rounds

    def stage(self, key: str) -> Callable[[], None]:
        """The method that does stage ``key`` of :func:`~takead.run.directory.stage_keys`."""
        if "/" not in key:
            return {"demos": self.demos, "pretrain": self.pretrain, "test": self.test_chosen}[key]
        r, what = int(key.split("/")[0][1:]), key.split("/")[1]
        if r == 0:
            return lambda: self.record(0, self.first, {})
        return lambda: {"collect": self.collect, "learn": self.learn, "eval": self.evaluate}[what](r)

    def store(self):
        """The run's replay store, opened by the first stage that needs it (a resumed run whose
        rounds are all done opens none)."""
        if self._store is None:
            ck = load_checkpoint(self.first)
            self._store = self.services.open_store(str(self.dir.store), ck.replay_schema(), self.demo_dir,
                                                   {"perception": asdict(ck.observation), **self.provenance,
                                                    "config": as_json(self.preset)})
        return self._store

    def previous(self, r: int) -> Path:
        return self.first if r == 1 else self.dir.round(r - 1)

    def demos(self) -> None:
        self.services.demos(self.demo_dir, self.preset.demos, self.preset.run.actors, self.preset.expert)

    def pretrain(self) -> None:
        p = self.preset
        self.services.pretrain(PretrainJob(self.demo_dir, str(self.dir.round(0)), p.model, p.pretrain, asdict(p.policy),
                                           str(self.dir.tensorboard("pretrain")), {**self.provenance, "data": self.demo_dir}))

    def eval_path(self, ckpt_dir: Path, split: str) -> Path:
        """Where the run keeps a checkpoint's evaluation on ``split``: beside the checkpoint, or in
        ``round-00/`` for an ``--init`` checkpoint (the user's directory is never written to)."""
        if ckpt_dir == self.first and self.init:
            return self.dir.round(0) / eval_name(split)
        return ckpt_dir / eval_name(split)

    def evaluation(self, ckpt_dir: Path, r: int, extra: dict, reuse: bool = False, split: str | None = None) -> dict:
        """Evaluate a round's checkpoint on ``split`` (default ``run.eval_split``; ``reuse``: keep an
        evaluation of exactly these routes that the run, or the ``--init`` checkpoint's directory,
        already holds; the run keeps its own copy)."""
        run = self.preset.run
        split = split or run.eval_split
        specs = split_routes(split, None, run.eval_routes or None)
        out = self.eval_path(ckpt_dir, split)
        routes = [(s.scenario, s.seed) for s in specs]
        for old in dict.fromkeys((out, ckpt_dir / eval_name(split))) if reuse else ():
            doc = json.loads(old.read_text()) if old.is_file() else None
            if doc is not None and doc.get("split") == split and \
                    [(x["scenario"], x["seed"]) for x in doc.get("routes", [])] == routes:
                if old != out:
                    out.parent.mkdir(parents=True, exist_ok=True)
                    write_json(out, doc)
                summary = EvaluationSummary.from_report(doc)
                break
        else:
            out.parent.mkdir(parents=True, exist_ok=True)
            summary = self.services.evaluate(str(ckpt_dir), specs, out, run.eval_workers, split)
        return {"round": r, **summary.to_json(), **extra}

    def record(self, r: int, ckpt_dir: Path, extra: dict) -> None:
        doc = self.evaluation(ckpt_dir, r, extra, reuse=r == 0 and bool(self.init))
        self.prog.record(doc)
        self.tracker.log(doc)
        self.log(f"round {r}: DS {doc['ds']:.2f}, SR {doc['sr']:.2f}")

    def rollout(self, r: int, ckpt) -> RolloutSpec:
        """Round ``r``'s rollout spec (``ckpt`` drives): with ``run.collect_below``, only the types
        the previous round's evaluation scored below it on (every type if none)."""
        p = self.preset
        below, rollout = p.run.collect_below, p.rollout
        if below:
            doc = json.loads(self.eval_path(self.previous(r), p.run.eval_split).read_text())
            weak = weak_types(doc, below)
            self.log(f"round {r}: collecting on {', '.join(weak) or 'every type (none below ' + str(below) + ')'}")
            rollout = replace(rollout, scenarios=tuple(weak))
        return RolloutSpec(rollout, p.takeover, policy_config(ckpt), p.expert)

    def collect(self, r: int) -> None:
        if r == 1 and self.collected:
            return self.adopt(RunDir(self.collected))
        self.store()
        ckpt = load_checkpoint(self.previous(r))
        spec = self.rollout(r, ckpt)
        status = self.services.collect(ckpt, r, self.preset.run.samples, str(self.dir.path), spec, self.on_status)
        self.dir.round(r).mkdir(parents=True, exist_ok=True)
        write_json(self.dir.round(r) / "collect.json", {**status.to_json(), "scenarios": list(spec.rollout.scenarios)})

    def adopt(self, source: RunDir) -> None:
        """Round 1's collection is ``source``'s: its takeovers copied into this run's store and its
        ``collect.json`` kept, once it is checked to be what this run would have collected."""
        if self.init is None or not source.exists() or "r1/collect" not in source.done():
            raise InputError(f"collected {source.path}: no finished round-1 collection there from an --init checkpoint")
        drift = differs(source, self.preset, self.init, self.demo_dir, COLLECTION_FREE)
        if drift:
            raise InputError(f"collected {source.path}: collected with another config or policy "
                             f"({'; '.join(drift)}); it cannot stand for this run's")
        samples = self.store().adopt(str(source.store), 1)
        status = json.loads((source.round(1) / "collect.json").read_text())
        self.dir.round(1).mkdir(parents=True, exist_ok=True)
        write_json(self.dir.round(1) / "collect.json",
                   {**status, "collected_by": os.path.relpath(source.path, self.dir.path)})
        self.log(f"round 1: {samples} takeover samples from {source.path}")

    def learn(self, r: int) -> None:
        prev = self.previous(r)
        state = str(prev) if (prev / "learner.json").exists() else None
        store = self.store()
        with self.services.learner(load_checkpoint(prev), self.preset.learner,
                                   str(self.dir.tensorboard("learner")), state) as learner:
            losses = learner.train_round(store.dagger_sources(r), store.simpo_sources(r))
            meta = {"round": r, **self.provenance, "losses": losses.to_json(), "store": store.figures().stats}
            learner.checkpoint(str(self.dir.round(r)), json.loads(json.dumps(meta, default=str)))
        for line in learning_lines(losses):
            self.log(line)

    def evaluate(self, r: int) -> None:
        collection = CollectionRecord.from_json(json.loads((self.dir.round(r) / "collect.json").read_text()))
        self.record(r, self.dir.round(r), collection.round_fields())

    def test_chosen(self) -> None:
        """The round with the best DS on ``eval_split`` (the earliest of equals), evaluated once on
        the test split; ``chosen.json`` records both."""
        split = self.preset.run.eval_split
        best = max(self.prog.rounds, key=lambda x: (x["ds"], -x["round"]))
        ckpt = self.first if best["round"] == 0 else self.dir.round(best["round"])
        test = self.evaluation(ckpt, best["round"], {}, reuse=True, split="test")
        out = self.dir.path
        self.dir.write_chosen({"round": best["round"], "chosen_by": f"best DS on {split}",
                               "checkpoint": str(ckpt.relative_to(out)) if ckpt.is_relative_to(out)
                               else str(ckpt.resolve()), split: best, "test": test})
        self.log(f"chosen round {best['round']} (DS {best['ds']:.2f} on {split}): "
                 f"test DS {test['ds']:.2f}, SR {test['sr']:.2f}")
        self.tracker.hparams({"preset": self.provenance.get("preset", ""),
                              "overrides": " ".join(self.provenance.get("overrides", [])) or "-",
                              "rounds": len(self.prog.rounds) - 1, "chosen_round": best["round"]},
                             {f"{split}_ds": best["ds"], f"{split}_sr": best["sr"], "test_ds": test["ds"],
                              "test_sr": test["sr"]})


HEADS = (("traj", "traj"), ("throttle", "ctrl/throttle"), ("brake", "ctrl/brake"), ("steer", "ctrl/steer"))


def learning_lines(losses: RoundLosses) -> list[str]:
    """A round's learning as a small table, one line per stage: samples, samples/s, loss and per head
    the argmax's agreement with the expert on the round's takeover samples before → after the stage
    (DAgger's accuracy on all its data where the round has none; every metric is in the round's
    ``config.json``, ``meta.losses``, and in TensorBoard)."""
    lines = ["  learning (per head: agreement with the expert on the round's takeover samples, before → after)",
             f"  {'stage':<7}{'samples':>9}{'/s':>7}{'loss':>8}  " + "".join(f"{h:>13}" for h, _ in HEADS)]
    for stage, m in losses.stages():
        cells = []
        for head, key in HEADS:
            if f"before/{head}/agree" in m:
                cells.append(f"{m[f'before/{head}/agree']:.2f} → {m[f'after/{head}/agree']:.2f}")
            else:
                v = m.get(f"{key}_acc", m.get(f"{key}/acc"))
                cells.append("—" if v is None else f"{v:.2f}")
        lines.append(f"  {stage:<7}{m.get('samples', 0):>9,.0f}{m.get('samples_per_s', 0):>7.0f}{m.get('loss', 0):>8.3f}  "
                     + "".join(f"{c:>13}" for c in cells))
    return lines
