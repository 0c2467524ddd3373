"""The paper's experiments on highway-env, each one resumable command: ``takead experiment NAME``.

Everything lands under one work directory (``results/work`` by default), one subdirectory per
product, each written atomically or resumable by the command that makes it, so an interrupted
experiment continues where it stopped and a finished one is skipped:

    demos/            expert demonstrations (shared by every seed)
    eval-{idm,expert,expert-binned}.json          baselines on the test split
    il-s{S}/          imitation checkpoint of seed S (+ eval.json, eval-val.json, l2.json)
    {row}-s{S}/       ``takead run`` from il-s{S} for each row of ``ROWS``, named by the data its expert
                      labels came from (``TIERS``; ARCHITECTURE.md's glossary): every round evaluated on val
                      (round-RR/eval-val.json), the round chosen there evaluated once on test
                      (chosen.json, and that round's eval.json)
    t5-{variant}-s{S}/  Table V: post-optimisation variants from il-s{S} (``strategy_rounds`` rounds,
                      the last one tested), learning from {REFERENCE_ROW}-s{S}'s round-1 takeovers
    t5-same-as.json   the variants that are {REFERENCE_ROW}-s{S}'s own first rounds (its config): read there
    simpo-{y_l}-s{S}/ SimPO on takeover data: SimPO (``SIMPO_SETTING``, y_l = ``argmax`` or ``recorded``) on
                      top of ``takead``-s{S}'s round chosen on val, from that round's takeover samples
                      only (``takead learn``), tested once on test against that round's own test
    arms-s{S}/{setting}/  the decisive test of SimPO (``takead.app.simpo_arms``): each arm's setting on
                      top of ``ARMS_ROW``-s{S}'s chosen round, screened on val (eval-val.json), the
                      setting chosen there tested with its start on test and ext; simpo-arms.json
    ablation-{il,REFERENCE_ROW}.json, zeroshot.json, videos/   (IL seed 0 against REFERENCE_ROW's seed 0)

``takead report`` turns the work directory into ``results/README.md``'s tables, ``results.json``,
the figures and ``results/checkpoints/``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from contextlib import nullcontext
from dataclasses import asdict
from functools import partial
from pathlib import Path

import torch

from takead.actors.demo import collect_demos, load_index
from takead.actors.render import render_gif
from takead.app import simpo_arms as arms
from takead.app.definitions import (
    ARMS_ROW,
    BASELINES,
    EXPERIMENTS,
    PAPER_ROW,
    REFERENCE_ROW,
    ROUND_SIMPO_ROW,
    ROWS,
    SAME_AS,
    SIMPO_REJECTED,
    SIMPO_ROW,
    SIMPO_SETTING,
    STRATEGIES,
    VIDEO_ROUTES,
    ZERO_SHOT_EPISODE,
)
from takead.app.paper import ablate, paper_post_overrides
from takead.app.workdir import ExperimentConfig, chosen_checkpoint, evaluate_row, probe, read_json, same_rounds, timed
from takead.errors import InputError
from takead.evaluate import ExternalSpec, evaluate, report
from takead.io import atomic_path, write_json
from takead.learner.offline import learn_offline
from takead.policy import checkpoint_policy
from takead.policy.checkpoint import load_checkpoint
from takead.policy.dataset import load_samples
from takead.policy.train import pretrain_checkpoint, validate
from takead.presets import load_preset
from takead.run.directory import RunDir
from takead.run.launch import RunRequest, run
from takead.run.roles.ray_pool import pools
from takead.scenarios import RouteSpec, split_routes


class Runner:
    def __init__(self, cfg: ExperimentConfig):
        self.cfg = cfg
        self.work = Path(cfg.work)
        self.work.mkdir(parents=True, exist_ok=True)
        self.preset = load_preset(cfg.preset, list(cfg.overrides))
        self._demo_samples = None  # loaded once, for every open-loop L2
        self._demos_ready = False

    # -- products -------------------------------------------------------------------------------
    def demos(self) -> Path:
        d = self.work / "demos"
        if not self._demos_ready:
            have = sum(r.samples for r in load_index(d).values() if r.status == "kept") if d.is_dir() else 0
            with timed(self.work, "demos") if have < self.preset.demos.samples else nullcontext():
                collect_demos(str(d), self.preset.demos, self.cfg.workers, expert=self.preset.expert,
                              pools=pools(self.cfg.workers))
            self._demos_ready = True
        return d

    def il(self, seed: int) -> Path:
        out = self.work / f"il-s{seed}"
        if not (out / "config.json").is_file():
            self.cfg.log(f"pre-training il-s{seed}")
            demos = self.demos()
            overrides = [*self.cfg.overrides, f"pretrain.seed={seed}"]
            preset = load_preset(self.cfg.preset, overrides)
            with timed(self.work, f"il-s{seed}/pretrain"):
                pretrain_checkpoint(str(demos), str(out), preset.model, preset.pretrain, asdict(preset.policy),
                                    str(out / "tensorboard"), meta={"data": str(demos.relative_to(self.work)),
                                                                    "preset": self.cfg.preset, "overrides": overrides})
        evaluate_row(str(out), out / "eval.json", self.cfg, {"row": "il", "seed": seed})
        # on val too: every row's run from this IL reads its round 0 here (a run never writes into its --init)
        evaluate_row(str(out), out / "eval-val.json", self.cfg, {"row": "il", "seed": seed}, "val")
        self.l2(out, seed)
        return out

    def l2(self, ckpt_dir: Path, seed: int) -> dict:
        """Open-loop L2 of the top-1 plan on seed ``seed``'s validation routes of the demos."""
        out = ckpt_dir / "l2.json"
        if out.is_file():
            return json.loads(out.read_text())

        pre = dataclasses.replace(self.preset.pretrain, seed=seed)
        if self._demo_samples is None:
            self._demo_samples = load_samples(str(self.work / "demos"))
        _, val = self._demo_samples.split(pre.val_fraction, seed)
        m = validate(load_checkpoint(ckpt_dir).model, val, pre, torch.device("cpu"))
        doc = {k: v for k, v in m.items() if k.startswith("l2/")} | {"val_samples": len(val)}
        write_json(out, doc)
        return doc

    def post(self, seed: int, name: str, extra: list[str], rounds: int | None = None,
             collected: Path | None = None) -> Path:
        """``takead run`` from il-s{seed} into ``name``; returns the run directory. A row's run
        (``rounds`` None) evaluates every round on val and the round chosen there once on test (the
        tables read that); a Table V run (``rounds`` given) tests its last round, fixed in advance."""
        request = self._request(seed, name, extra, rounds, collected)
        self.cfg.log(f"post-optimising {Path(request.out).name} from {Path(request.init).name}")
        run(request, auto_resume=True, log=self.cfg.log, local=self.cfg.local)
        out = Path(request.out)
        return self._tested(out, RunDir(out).round(rounds) if rounds is not None else chosen_checkpoint(out), seed)

    def _request(self, seed: int, name: str, extra: list[str], rounds: int | None, collected: Path | None):
        overrides = [*self.cfg.overrides, f"learner.seed={seed}", *extra]
        if rounds is not None:
            overrides.append("run.test_chosen=false")
        if self.cfg.eval_routes:
            overrides.append(f"run.eval_routes={self.cfg.eval_routes}")
        return RunRequest(str(self.work / name), self.cfg.preset, tuple(overrides),
                          rounds or self.cfg.rounds, self.cfg.actors, str(self.demos()), str(self.il(seed)),
                          str(collected) if collected else None)

    def _tested(self, out: Path, final: Path, seed: int, row: str | None = None) -> Path:
        """``final`` (a checkpoint of the run in ``out``) evaluated on test, with its open-loop L2."""
        evaluate_row(str(final), final / "eval.json", self.cfg, {"row": row or out.name.rsplit("-s", 1)[0], "seed": seed})
        self.l2(final, seed)
        return out

    def row_overrides(self, row: str) -> list[str]:
        """The ``--set`` overrides of row ``row``'s runs (``ROWS``)."""
        return paper_post_overrides(self.preset) if row == PAPER_ROW else list(ROWS[row])

    def row_run(self, row: str, seed: int) -> Path:
        """Row ``row``'s run of ``seed`` (``{row}-s{seed}``), its round chosen on val tested."""
        return self.post(seed, f"{row}-s{seed}", self.row_overrides(row))

    def final_pair(self) -> dict[str, Path]:
        """The first seed's IL checkpoint and ``REFERENCE_ROW``'s checkpoint of the round chosen on val."""
        seed = self.cfg.seeds[0]
        return {"il": self.il(seed), REFERENCE_ROW: chosen_checkpoint(self.row_run(REFERENCE_ROW, seed))}

    # -- experiments ----------------------------------------------------------------------------
    def baselines(self) -> None:
        for name in BASELINES:
            evaluate_row(name, self.work / f"eval-{name}.json", self.cfg, {"row": name})

    def all_il(self) -> None:
        for s in self.cfg.seeds:
            self.il(s)

    def all_seeds(self, row: str) -> None:
        for s in self.cfg.seeds:
            self.row_run(row, s)

    def strategies(self) -> None:
        """Every variant of a seed learns from one round-1 collection (:meth:`_strategy_source`),
        with ``REFERENCE_ROW``'s settings and its own stages; a variant that is that run's own first
        round(s) (:func:`same_rounds`: the row's config is one of the variants) reads them
        instead of learning them again (``SAME_AS``)."""
        k = self.cfg.strategy_rounds
        for seed in self.cfg.seeds:
            src = self._strategy_source(seed)
            for name, stages in STRATEGIES.items():
                extra = [*self.row_overrides(REFERENCE_ROW), *stages]
                key, same = f"t5-{name}-s{seed}", read_json(self.work / SAME_AS) or {}
                if key not in same and src is not None and not (self.work / key).exists() and \
                        same_rounds(self._request(seed, key, extra, k, src), src, k):
                    self.cfg.log(f"{key}: the same run as {src.name}'s first {k} round(s); reading those")
                    write_json(self.work / SAME_AS, same := {**same, key: src.name})
                if key in same:
                    self._tested(self.work / same[key], RunDir(self.work / same[key]).round(k), seed, f"t5-{name}")
                    continue
                out = self.post(seed, key, extra, k, collected=src)
                src = src or out

    def _strategy_source(self, seed: int) -> Path | None:
        """Where seed's Table V variants take their round-1 takeovers from: ``REFERENCE_ROW``'s run if
        it had collected them when the first variant started (``all`` runs the rows first); None: the
        first variant collects them for the others."""
        first = RunDir(self.work / f"t5-{next(iter(STRATEGIES))}-s{seed}")
        if first.exists():  # decided when the first variant started: keep it
            src = first.request().get("collected")
            return Path(src) if src else None
        reference = self.work / f"{REFERENCE_ROW}-s{seed}"
        return reference if "r1/collect" in RunDir(reference).done() else None

    def simpo(self) -> None:
        """Per seed and y_l: SimPO from ``SIMPO_ROW``'s chosen checkpoint on that round's takeover
        samples (``simpo-{y_l}-s{S}``), tested; the pair to read is it against that checkpoint's test."""
        for seed in self.cfg.seeds:
            run_dir = self.work / f"{SIMPO_ROW}-s{seed}"
            if RunDir(run_dir).chosen() is None:  # not finished: run it (a finished one is only read)
                run_dir = self.row_run(SIMPO_ROW, seed)
            start, rnd = chosen_checkpoint(run_dir), RunDir(run_dir).chosen()["round"]
            self._tested(run_dir, start, seed)  # the DAgger round's own test (the pair's base), if not yet
            if rnd < 1:  # no DAgger round to add SimPO to
                self.cfg.log(f"{run_dir.name} chose round 0 (the IL) on val: no SimPO pair for seed {seed}")
                continue
            for rejected in SIMPO_REJECTED:
                out = self.work / f"simpo-{rejected}-s{seed}"
                if not (out / "config.json").is_file():
                    overrides = [*self.cfg.overrides, f"learner.seed={seed}", *self.row_overrides(SIMPO_ROW),
                                 *SIMPO_SETTING, f"learner.simpo_rejected={rejected}"]
                    cfg = load_preset(self.cfg.preset, overrides).learner
                    self.cfg.log(f"SimPO (y_l = {rejected}) on {run_dir.name}'s round {rnd} -> {out.name}")
                    tmp = out.with_name(out.name + ".tmp")
                    shutil.rmtree(tmp, ignore_errors=True)
                    with timed(self.work, f"{out.name}/learn"):
                        learn_offline(str(start), str(run_dir / "store"), rnd, cfg, str(tmp))
                    os.replace(tmp, out)
                evaluate_row(str(out), out / "eval.json", self.cfg, {"row": f"simpo-{rejected}", "seed": seed,
                                                              "start": str(start.relative_to(self.work))})

    def simpo_arms(self) -> None:
        """The decisive test of SimPO (:mod:`takead.app.simpo_arms`): every arm's setting learned from
        each finished ``ARMS_ROW`` run's chosen round and screened on val; once ``screen_seeds`` seeds
        are screened, per arm and y_l the LR best on val, evaluated with its start on test and ext; and
        arm (d), :meth:`_every_round`, against the same starts."""
        starts: dict[int, Path] = {}
        for seed in self.cfg.seeds:
            run_dir = self.work / f"{ARMS_ROW}-s{seed}"
            chosen = RunDir(run_dir).chosen()
            if chosen is None or chosen["round"] < 1:
                self.cfg.log(f"SimPO arms: {run_dir.name} has no chosen DAgger round yet "
                             f"(`takead experiment {ARMS_ROW}`); seed {seed} left out")
                continue
            starts[seed] = start = chosen_checkpoint(run_dir)
            for s in arms.settings():
                out = arms.setting_dir(self.work, seed, s)
                if not (out / "config.json").is_file():
                    cfg = load_preset(self.cfg.preset, [*self.cfg.overrides, f"learner.seed={seed}",
                                                        *self.row_overrides(ARMS_ROW), *s.overrides()]).learner
                    self.cfg.log(f"SimPO arm {s.name} on {run_dir.name}'s round {chosen['round']} -> {out}")
                    tmp = out.with_name(out.name + ".tmp")
                    shutil.rmtree(tmp, ignore_errors=True)
                    with timed(self.work, f"arms-s{seed}/{s.name}/learn"):
                        learn_offline(str(start), str(run_dir / "store"), chosen["round"], cfg, str(tmp))
                    os.replace(tmp, out)
                evaluate_row(str(out), out / "eval-val.json", self.cfg, {"row": f"arms-{s.name}", "seed": seed}, "val")
        seeds = sorted(starts)
        rows = arms.screen_rows(self.work, seeds, starts)
        doc = {"row": ARMS_ROW, "seeds": seeds, "screen": rows}
        if len(seeds) >= self.cfg.screen_seeds:
            doc["choice"] = choice = arms.choose(rows, seeds)
            for seed in seeds:
                for split, file in arms.SPLITS.items():
                    evaluate_row(str(starts[seed]), starts[seed] / file, self.cfg, {"row": ARMS_ROW, "seed": seed}, split)
                    for s in arms.chosen_settings(choice):
                        out = arms.setting_dir(self.work, seed, s)
                        evaluate_row(str(out), out / file, self.cfg, {"row": f"arms-{s.name}", "seed": seed}, split)
            doc["paired"] = arms.paired(self.work, seeds, starts, choice, self._every_round(seeds))
        else:
            self.cfg.log(f"SimPO arms: {len(seeds)} seed(s) screened, {self.cfg.screen_seeds} needed to choose and test")
        if read_json(self.work / arms.CHOICE) != json.loads(json.dumps(doc)):  # a rerun that adds nothing rewrites nothing
            write_json(self.work / arms.CHOICE, doc)

    def _every_round(self, seeds: list[int]) -> dict[int, arms.EveryRound]:
        """Arm (d): each seed's ``ROUND_SIMPO_ROW`` run's chosen round (≥ 1) on test and ext, its setting from the run."""
        out = {}
        for seed in seeds:
            run_dir = RunDir(self.work / f"{ROUND_SIMPO_ROW}-s{seed}")
            if (chosen := run_dir.chosen() if run_dir.exists() else None) is None or chosen["round"] < 1:
                continue  # not finished, or it chose the IL itself (round 0): no arm (d) for this seed
            learner, ckpt = run_dir.config().learner, run_dir.round(chosen["round"])
            for split, file in arms.SPLITS.items():
                evaluate_row(str(ckpt), ckpt / file, self.cfg, {"row": ROUND_SIMPO_ROW, "seed": seed}, split)
            out[seed] = arms.EveryRound(ckpt, chosen["round"], learner.simpo_rejected, learner.simpo_lr)
        return out

    def ablation(self) -> None:
        # the IL checkpoint always; REFERENCE_ROW's once its run has finished (``all`` runs it first)
        seed = self.cfg.seeds[0]
        ckpts = {"il": self.il(seed)}
        if RunDir(self.work / f"{REFERENCE_ROW}-s{seed}").chosen() is not None:
            ckpts[REFERENCE_ROW] = chosen_checkpoint(self.work / f"{REFERENCE_ROW}-s{seed}")
        for row, ckpt in ckpts.items():
            out = self.work / f"ablation-{row}.json"
            if not out.is_file():
                with timed(self.work, out.name):
                    write_json(out, ablate(str(ckpt), split_routes("test", None, self.cfg.eval_routes),
                                           self.cfg.workers, pools(self.cfg.workers), log=self.cfg.log))

    def zeroshot_checkpoints(self) -> dict[str, Path]:
        """Table III's policies: the first seed's IL and every row's checkpoint of the round its run
        chose on val — from its run in the work directory once finished, else the one a report
        committed (``checkpoints/ROW`` of ``cfg.checkpoints``); rows with neither are left out."""
        seed = self.cfg.seeds[0]
        out = {"il": self.il(seed)}
        for row in ROWS:
            run_dir = RunDir(self.work / f"{row}-s{seed}")
            committed = Path(self.cfg.checkpoints) / row
            if run_dir.exists() and run_dir.chosen() is not None:
                out[row] = run_dir.chosen_checkpoint()
            elif (committed / "config.json").is_file():
                out[row] = committed
        return out

    def zeroshot(self) -> None:
        """Table III: every policy of :meth:`zeroshot_checkpoints` on each zero-shot environment, the
        same episodes (seeds) for every policy, each episode's score kept (``routes``: the paired
        intervals); an entry written before episodes were kept is run again."""
        ckpts = self.zeroshot_checkpoints()
        out = self.work / "zeroshot.json"
        doc = json.loads(out.read_text()) if out.is_file() else {}
        for env in self.cfg.zero_shot_envs:
            for row, ckpt in ckpts.items():
                key = f"{env}/{row}"
                if "routes" not in doc.get(key, {}):
                    self.cfg.log(f"zero-shot {key}")
                    specs = [ExternalSpec(env, k) for k in range(self.cfg.zero_shot_episodes)]
                    with timed(self.work, f"zeroshot/{key}"):
                        logs = evaluate(checkpoint_policy(str(ckpt)), specs, self.cfg.workers, pools(self.cfg.workers))
                        rep = report(str(ckpt), logs, {"env": env, "row": row})
                    episodes = [{k: r[k] for k in ZERO_SHOT_EPISODE} for r in rep["routes"]]
                    doc[key] = {**{k: v for k, v in rep.items() if k != "routes"}, "routes": episodes}
                    write_json(out, doc)

    def probe(self) -> None:
        """Every round of every row's run in the work directory (finished or not) driven in shadow on
        the fixed probe routes (:func:`takead.scenarios.probe_routes`) with its run's triggers, every
        trigger also evaluated on its own: ``round-RR/probe.json``. A takeover rate measured on the same
        routes each round, unlike the collection's (each round drives new routes)."""
        for row in ROWS:
            for seed in self.cfg.seeds:
                run_dir = RunDir(self.work / f"{row}-s{seed}")
                if not run_dir.exists():
                    continue
                takeover = run_dir.config().takeover
                init = run_dir.request().get("init")
                for r, done in enumerate(["r0/eval", *(f"r{k}/learn" for k in range(1, 100))]):
                    if done not in run_dir.done():
                        break
                    ckpt = Path(init) if r == 0 and init else run_dir.round(r)
                    out = run_dir.round(r) / "probe.json"
                    if not out.is_file():
                        self.cfg.log(f"probe routes: {run_dir.path.name} round {r}")
                        with timed(self.work, f"{run_dir.path.name}/probe"):
                            probe(ckpt, out, takeover, self.preset.expert, self.cfg.workers, self.cfg.eval_routes,
                                  os.path.relpath(ckpt, self.work))  # no machine's path in a product

    def videos(self) -> None:
        ckpts = self.final_pair()
        d = self.work / "videos"
        d.mkdir(exist_ok=True)
        for scenario, route_seed in [*VIDEO_ROUTES, *self.changed_routes(ckpts)][:self.cfg.videos]:
            for row, ckpt in ckpts.items():
                out = d / f"{scenario}-{route_seed}-{row}.gif"
                if not out.is_file():
                    with timed(self.work, f"videos/{out.name}"), atomic_path(out) as tmp:
                        render_gif(str(ckpt), RouteSpec(scenario, route_seed, "test"), str(tmp), every=2,
                                   takeovers=True)

    def changed_routes(self, ckpts: dict[str, Path]) -> list[tuple[str, int]]:
        """The test routes whose score post-optimisation raised most and lowered most (one each)."""
        il, td = (json.loads((ckpts[k] / "eval.json").read_text())["routes"] for k in ("il", REFERENCE_ROW))
        before = {(r["scenario"], r["seed"]): r["score"] for r in il}
        delta = sorted((r["score"] - before[(r["scenario"], r["seed"])], r["scenario"], r["seed"]) for r in td
                       if (r["scenario"], r["seed"]) in before)
        picked = [(delta[-1][1], delta[-1][2]), (delta[0][1], delta[0][2])] if delta else []
        return [r for i, r in enumerate(picked) if r not in VIDEO_ROUTES and r not in picked[:i]]

    def run(self, name: str) -> None:
        if name not in EXPERIMENTS:
            raise InputError(f"unknown experiment {name!r}; one of {', '.join(EXPERIMENTS)}")
        steps = {"baselines": [self.baselines], "il": [self.all_il],
                 **{row: [partial(self.all_seeds, row)] for row in ROWS},
                 "strategies": [self.strategies], "simpo": [self.simpo], "simpo-arms": [self.simpo_arms],
                 "ablation": [self.ablation], "zeroshot": [self.zeroshot],
                 "probe": [self.probe], "videos": [self.videos]}
        steps["all"] = [f for k in EXPERIMENTS[:-1] for f in steps[k]]
        for step in steps[name]:
            step()
