"""The ``takead`` command line."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from collections import defaultdict

from takead.config import ConfigError


class UsageError(Exception):
    """Bad input from the command line: printed as one line, exit status 2."""


def _console():
    from rich.console import Console

    return Console(stderr=True)


def _stdout():
    """Tables on stdout, never cut: at least 150 columns when not on a (wider) terminal."""
    from rich.console import Console

    console = Console()
    return console if console.is_terminal and console.width >= 150 else Console(width=150)


def _specs(args):
    from takead.evaluate import ExternalSpec
    from takead.scenarios import split_routes

    if args.env:
        try:
            config = json.loads(args.config)
        except json.JSONDecodeError as exc:
            raise UsageError(f"--config is not valid JSON ({exc.msg} at position {exc.pos}): {args.config!r}")
        if not isinstance(config, dict):
            raise UsageError(f"--config must be a JSON object, got {type(config).__name__}")
        from takead.evaluate import external_config

        external_config(args.env, config)  # validates the id and every key before any work
        if args.episodes < 1:
            raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
        return [ExternalSpec(args.env, args.seed + k, json.dumps(config, sort_keys=True)) for k in range(args.episodes)]
    if args.routes is not None and args.routes < 1:
        raise UsageError(f"--routes must be >= 1, got {args.routes}")
    return split_routes(args.split, args.scenario, args.routes)


def _table(report: dict, title: str):
    from rich.table import Table

    from takead.metrics import ABILITIES

    t = Table(title=title)
    for col in ("DS", "SR (%)", "Efficiency", "Comfort", *[a.replace("_", " ").title() for a in ABILITIES], "Mean"):
        t.add_column(col, justify="right")
    ab = report["abilities"]
    cells = [report["ds"], report["sr"], report["efficiency"], report["comfort"], *[ab[a] for a in ABILITIES], ab["mean"]]
    t.add_row(*["—" if v is None else f"{v:.2f}" for v in cells])
    return t


def _per_type_table(report: dict):
    from rich.table import Table

    rows = defaultdict(list)
    for r in report["routes"]:
        rows[r["scenario"]].append(r)
    t = Table(title="per scenario type")
    for col in ("scenario", "routes", "DS", "SR (%)", "RC", "infractions"):
        t.add_column(col, justify="left" if col in ("scenario", "infractions") else "right")
    for name, rs in rows.items():
        kinds = defaultdict(int)
        for r in rs:
            for i in r["infractions"]:
                kinds[i["kind"]] += 1
            if r["ended"] == "error":
                kinds["error"] += 1
        t.add_row(name, str(len(rs)), f"{sum(r['score'] for r in rs) / len(rs):.1f}",
                  f"{100 * sum(r['success'] for r in rs) / len(rs):.0f}",
                  f"{sum(r['completion'] for r in rs) / len(rs):.1f}",
                  ", ".join(f"{k}×{v}" for k, v in sorted(kinds.items())))
    return t


def cmd_eval(args) -> int:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from takead.evaluate import evaluate, report
    from takead.policies import make_policy

    make_policy(args.policy)
    specs = _specs(args)
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    console = _console()
    t0 = time.perf_counter()
    with Progress(TextColumn("[bold]eval[/] {task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=console, disable=args.quiet) as bar:
        task = bar.add_task(args.policy, total=len(specs))
        logs = evaluate(args.policy, specs, workers=args.workers,
                        progress=lambda i, n, log: bar.update(task, completed=i, description=f"{args.policy} {log.scenario}"))
    wall = time.perf_counter() - t0
    out = report(args.policy, logs, {"split": "zero-shot" if args.env else args.split})
    errors = [r for r in out["routes"] if r["ended"] == "error"]
    stdout = _stdout()
    stdout.print(_table(out, f"{args.policy} on {args.env or args.split} ({len(logs)} routes, {wall:.0f} s)"))
    stdout.print(_per_type_table(out))
    if errors:
        console.print(f"[red]{len(errors)} route(s) failed to run (scored 0); first: {errors[0]['error'].splitlines()[0]}")
    if args.json:  # deterministic: the same routes and seeds give the same file, whatever --workers
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
        console.print(f"wrote {args.json} ({wall:.0f} s with {args.workers} worker(s))")
    return 0


def cmd_scenarios(args) -> int:
    from rich.table import Table

    from takead.scenarios import SCENARIOS, env_id

    t = Table(title="TakeAD scenario suite")
    for col in ("type", "gymnasium id", "abilities", "test routes", "train routes", "description"):
        t.add_column(col)
    for s in SCENARIOS.values():
        t.add_row(s.name, env_id(s.name), ", ".join(s.abilities), str(s.test_routes), "unbounded (seeds < 1e6)",
                  s.description)
    _stdout().print(t)
    print(f"{len(SCENARIOS)} types, {sum(s.test_routes for s in SCENARIOS.values())} test routes")
    return 0


def cmd_experiment(args) -> int:
    from takead.experiments import EXPERIMENTS, ExperimentConfig, Runner

    if args.name not in EXPERIMENTS:
        raise UsageError(f"unknown experiment {args.name!r}; one of {', '.join(EXPERIMENTS)}")
    try:
        seeds = tuple(int(x) for x in args.seeds.split(",") if x.strip())
    except ValueError:
        raise UsageError(f"--seeds must be comma-separated integers, got {args.seeds!r}") from None
    cfg = ExperimentConfig(args.work, args.preset, seeds, args.rounds, args.table_round, args.strategy_rounds,
                           args.actors, args.workers, args.episodes, tuple(args.set), args.eval_routes,
                           log=_console().print)
    t0 = time.perf_counter()
    Runner(cfg).run(args.name)
    print(f"experiment {args.name} done in {time.perf_counter() - t0:.0f} s; products in {args.work}")
    return 0


def cmd_report(args) -> int:
    from takead.experiments import ExperimentConfig
    from takead.report import Report

    seeds = tuple(int(x) for x in args.seeds.split(",") if x.strip())
    cfg = ExperimentConfig(args.work, seeds=seeds, rounds=args.rounds, table_round=args.table_round,
                           strategy_rounds=args.strategy_rounds)
    blocks = Report(cfg, args.out).write()
    missing = [k for k, v in blocks.items() if v.startswith("_Not run yet")]
    print(f"wrote {args.out}/README.md, results.json" + (f"; not run yet: {', '.join(missing)}" if missing else ""))
    return 0


class _ShadowTakeovers:
    """Wraps a learned policy for ``render --takeovers``: the privileged expert runs in shadow mode
    with the collection's takeover monitor (same triggers, 2 s holds), the policy keeps driving, and
    every step records whether the expert would be driving (what collection would have recorded)."""

    def __init__(self, policy):
        from actors.expert import Expert

        self.policy, self.expert, self.active, self.triggers = policy, Expert(), [], []
        self.name = getattr(policy, "name", "policy")

    def reset(self, env, tracker=None) -> None:
        from actors.takeover import TakeoverMonitor
        from takead.config import TakeoverConfig

        self.policy.reset(env, tracker)
        self.expert.reset(env, tracker)
        self.monitor = TakeoverMonitor(TakeoverConfig(), 1.0 / env.config["policy_frequency"])

    def act(self, env, obs):
        from actors.expert import PLAN_DT

        action = self.policy.act(env, obs)
        mine, e = self.policy.last, self.expert.act(env)
        driver, trigger, started = self.monitor.decide(
            mine.control.steer, e.control, lambda: self.expert.collision_risk(("trajectory", mine.plan, PLAN_DT)),
            float(env.vehicle.speed))
        self.active.append(driver == "expert")
        self.triggers.append(trigger if started else None)
        return action


def _mark(frame, trigger: str | None):
    """A red border (a takeover would be running), thicker on the step it starts."""
    import numpy as np

    f = np.array(frame, copy=True)
    w = 10 if trigger else 5
    f[:w], f[-w:], f[:, :w], f[:, -w:] = (220, 30, 30), (220, 30, 30), (220, 30, 30), (220, 30, 30)
    return f


def cmd_render(args) -> int:
    import imageio.v2 as imageio

    from takead.evaluate import ExternalSpec, run_route
    from takead.metrics import route_score
    from takead.policies import is_checkpoint, make_policy
    from takead.scenarios import RouteSpec, check_scenario

    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # "dummy" renders black frames
    if args.env:
        spec = ExternalSpec(args.env, args.seed)
    else:
        check_scenario(args.scenario)
        spec = RouteSpec(args.scenario, args.seed, args.split)
    if args.takeovers and (args.env or not is_checkpoint(args.policy.partition("?")[0])):
        raise UsageError("--takeovers needs a checkpoint --policy on a scenario route (the expert needs the route)")
    policy = _ShadowTakeovers(make_policy(args.policy)) if args.takeovers else args.policy
    frames: list = []
    log = run_route(policy, spec, render=True, frames=frames)
    if log.ended == "error":
        raise UsageError(f"the route failed to run: {log.error.splitlines()[0]}")
    note = ""
    if args.takeovers:  # frames[0] is the reset; frames[k + 1] follows step k
        frames = frames[:1] + [_mark(f, t) if a else f for f, a, t in zip(frames[1:], policy.active, policy.triggers)]
        note = f", shadow takeovers {sum(t is not None for t in policy.triggers)} ({sum(policy.active)} steps)"
    frames = [f for f in frames if f is not None][:: max(1, args.every)]
    imageio.mimsave(args.out, frames, duration=1000 * log.dt * max(1, args.every), loop=0)
    print(f"wrote {args.out}: {len(frames)} frames, ended {log.ended}, score {route_score(log):.1f}, "
          f"infractions {[i.kind for i in log.infractions]}{note}")
    return 0


def cmd_demo(args) -> int:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from actors.demo import collect_demos
    from takead.metrics import ABILITIES
    from takead.scenarios import SCENARIOS

    console = _console()
    t0 = time.perf_counter()
    start = {}
    with Progress(TextColumn("[bold]demo[/] {task.description}"), BarColumn(),
                  TextColumn("{task.completed:.0f}/{task.total:.0f} samples"), TextColumn("{task.fields[rate]}"),
                  TimeElapsedColumn(), console=console, disable=args.quiet) as bar:
        task = bar.add_task(args.out, total=args.samples, rate="")

        def progress(total, result):
            start.setdefault("samples", total)
            new = total - start["samples"]
            rate = new / max(time.perf_counter() - t0, 1e-9)
            desc = f"{result.scenario} #{result.seed} {result.status}" if result else "resuming"
            bar.update(task, completed=min(total, args.samples), description=desc, rate=f"{rate:.0f} samples/s")

        results = collect_demos(args.out, args.samples, args.workers, args.split, scene=not args.no_scene,
                                progress=progress)
    wall = time.perf_counter() - t0
    from rich.table import Table

    kept = [r for r in results if r.status == "kept"]
    t = Table(title=f"demonstrations in {args.out}")
    for col in ("scenario", "abilities", "routes kept", "discarded", "errors", "samples"):
        t.add_column(col, justify="left" if col in ("scenario", "abilities") else "right")
    per_ability = {a: 0 for a in ABILITIES}
    for name, spec in SCENARIOS.items():
        rs = [r for r in results if r.scenario == name]
        n = sum(r.samples for r in rs if r.status == "kept")
        for a in spec.abilities:
            per_ability[a] += n
        t.add_row(name, ", ".join(spec.abilities), str(sum(r.status == "kept" for r in rs)),
                  str(sum(r.status == "discarded" for r in rs)), str(sum(r.status == "error" for r in rs)), str(n))
    out = _stdout()
    out.print(t)
    total = sum(r.samples for r in kept)
    new = total - start.get("samples", 0)
    out.print("samples per ability: " + ", ".join(f"{a} {n}" for a, n in per_ability.items()))
    out.print(f"{total} samples in {len(kept)} shards; {new} new in {wall:.0f} s ({new / max(wall, 1e-9):.0f} samples/s "
              f"with {args.workers} worker(s))")
    errors = [r for r in results if r.status == "error"]
    if errors:
        console.print(f"[red]{len(errors)} route(s) failed to run; first: {errors[0].scenario} #{errors[0].seed}: "
                      f"{errors[0].detail}")
    return 0


def _collect_demos(out: str, samples: int, workers: int, quiet: bool) -> None:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from actors.demo import collect_demos

    with Progress(TextColumn("[bold]demo[/] {task.description}"), BarColumn(),
                  TextColumn("{task.completed:.0f}/{task.total:.0f} samples"), TimeElapsedColumn(),
                  console=_console(), disable=quiet) as bar:
        task = bar.add_task(out, total=samples)
        collect_demos(out, samples, workers, scene=False,
                      progress=lambda total, r: bar.update(task, completed=min(total, samples),
                                                           description=f"{r.scenario} #{r.seed} {r.status}" if r else "resuming"))


def cmd_pretrain(args) -> int:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
    from rich.table import Table
    from torch.utils.tensorboard import SummaryWriter

    from takead.config import ObservationConfig
    from takead.policy.checkpoint import Checkpoint, save_checkpoint
    from takead.policy.dataset import load_samples
    from takead.policy.train import STAGES, pretrain
    from takead.presets import load_preset
    from dataclasses import asdict

    preset = load_preset(args.preset, args.set)
    console = _console()
    t0 = time.perf_counter()
    if args.collect:
        _collect_demos(args.data, preset.demos.samples, args.workers, args.quiet)
    t_demo = time.perf_counter() - t0
    data = load_samples(args.data)
    console.print(f"{len(data)} samples from {len(set(data.routes))} routes in {args.data}")
    tb = args.tensorboard or os.path.join(args.out, "tensorboard")
    writer = SummaryWriter(tb)
    with Progress(TextColumn("[bold]pretrain[/] {task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                  console=console, disable=args.quiet) as bar:
        tasks = {}

        def progress(stage, step, total, m):
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total, info="")
            if step % 10 == 0 or step == total:
                info = f"loss {m['loss']:.3f}  {m['samples_per_s']:.0f} samples/s"
                bar.update(tasks[stage], completed=step, info=info)

        model, report = pretrain(data, preset.model, preset.pretrain, progress, writer, log=console.print)
    writer.close()
    report["demo_seconds"] = round(t_demo, 1)
    report["total_seconds"] = round(time.perf_counter() - t0, 1)
    report["data"] = os.path.abspath(args.data)
    report["preset"] = args.preset
    save_checkpoint(args.out, Checkpoint(model, ObservationConfig(), asdict(preset.policy), 0, report))
    t = Table(title=f"pre-training ({report['train_samples']} train / {report['val_samples']} val samples, "
                    f"{report['parameters']} parameters, {report['device']})")
    for col in ("stage", "epochs", "seconds", "val loss", "det pos err (m)", "pred minADE (m)", "traj acc",
                "L2 (m)", "L2@3s (m)", "throttle acc", "brake acc", "steer acc"):
        t.add_column(col, justify="right")
    for stage in STAGES:
        r = report["stages"][stage]
        v = r["val"]
        f = lambda k: f"{v[k]:.3f}" if k in v else "—"  # noqa: E731
        t.add_row(stage, str(r["epochs"]), f"{r['seconds']:.0f}", f("loss"), f("det/pos_err_m"), f("pred/minade_m"),
                  f("traj/acc"), f("l2/mean"), f("l2/3s"), f("ctrl/throttle_acc"), f("ctrl/brake_acc"),
                  f("ctrl/steer_acc"))
    _stdout().print(t)
    print(f"wrote {args.out} in {report['total_seconds']:.0f} s (demos {t_demo:.0f} s); TensorBoard logs in {tb}")
    return 0


ABLATIONS = (  # the paper's Table IV rows: (label, policy config overrides)
    ("trajectory only", "mode=trajectory&creeping=false"),
    ("control only", "mode=control&creeping=false"),
    ("hybrid", "mode=hybrid&creeping=false"),
    ("hybrid + creeping", "mode=hybrid&creeping=true"),
)


def cmd_ablate_policy(args) -> int:
    from rich.table import Table

    from takead.evaluate import evaluate, report
    from takead.policies import is_checkpoint

    if not is_checkpoint(args.policy):
        raise UsageError(f"--policy {args.policy!r} is not a checkpoint directory")
    specs = _specs(args)
    console = _console()
    rows = []
    for label, query in ABLATIONS:
        spec = f"{args.policy}?{query}"
        t0 = time.perf_counter()
        logs = evaluate(spec, specs, workers=args.workers)
        out = report(spec, logs, {"variant": label, "split": args.split})
        rows.append(out)
        console.print(f"{label}: DS {out['ds']:.2f}, SR {out['sr']:.2f} ({time.perf_counter() - t0:.0f} s)")
    t = Table(title=f"control branch and safety creeping ablation ({len(specs)} {args.split} routes)")
    for col in ("variant", "DS", "SR (%)", "RC", "IS", "time-outs", "collisions"):
        t.add_column(col, justify="left" if col == "variant" else "right")
    for r in rows:
        coll = sum(v for k, v in r["infractions"].items() if k.startswith("collision"))
        t.add_row(r["variant"], f"{r['ds']:.2f}", f"{r['sr']:.2f}", f"{r['rc']:.2f}", f"{r['is']:.3f}",
                  str(r["timeouts"]), str(coll))
    _stdout().print(t)
    if args.json:
        with open(args.json, "w") as f:
            json.dump([{k: v for k, v in r.items() if k != "routes"} for r in rows], f, indent=1)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="takead", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    e = sub.add_parser("eval", help="closed-loop evaluation with Bench2Drive-style metrics")
    e.add_argument("--policy", default="idm", help="idm | constant | expert | expert-binned | a checkpoint directory (DIR or DIR?mode=trajectory&creeping=false)")
    e.add_argument("--split", default="test", choices=["train", "test"])
    e.add_argument("--scenario", help="only this scenario type")
    e.add_argument("--routes", type=int, help="the first N routes of the split, spread over scenario types")
    e.add_argument("--workers", type=int, default=2, help="parallel route workers (Ray actors; 1 = in process)")
    e.add_argument("--json", help="write the report as JSON here")
    e.add_argument("--env", help="any highway-env id (zero-shot), instead of the suite")
    e.add_argument("--config", default="{}", help="JSON config for --env")
    e.add_argument("--episodes", type=int, default=10, help="episodes for --env")
    e.add_argument("--seed", type=int, default=0, help="first seed for --env")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(fn=cmd_eval)

    s = sub.add_parser("scenarios", help="list the scenario types, their abilities and split sizes")
    s.set_defaults(fn=cmd_scenarios)

    d = sub.add_parser("demo", help="record expert demonstrations on the training routes (MCAP, resumable)")
    d.add_argument("--split", default="train", choices=["train", "test"])
    d.add_argument("--samples", type=int, default=20000, help="stop once the directory holds this many samples")
    d.add_argument("--workers", type=int, default=2, help="parallel expert workers (Ray actors; 1 = in process)")
    d.add_argument("--out", required=True, help="directory of MCAP shards (rerun to resume)")
    d.add_argument("--no-scene", action="store_true", help="do not write the Foxglove scene channel")
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(fn=cmd_demo)

    pt = sub.add_parser("pretrain", help="3-stage imitation pre-training on demonstrations -> checkpoint directory")
    pt.add_argument("--data", required=True, help="directory of demonstration MCAP shards")
    pt.add_argument("--out", required=True, help="checkpoint directory to write")
    pt.add_argument("--preset", default="default", help="smoke | default | paper | path/to/preset.yaml")
    pt.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                    help="override a preset field, e.g. --set pretrain.batch_size=64 (repeatable)")
    pt.add_argument("--collect", action="store_true",
                    help="first record expert demos into --data until it holds the preset's demos.samples (resumable)")
    pt.add_argument("--workers", type=int, default=2, help="demo workers for --collect")
    pt.add_argument("--tensorboard", help="TensorBoard log directory (default OUT/tensorboard)")
    pt.add_argument("--quiet", action="store_true")
    pt.set_defaults(fn=cmd_pretrain)

    ab = sub.add_parser("ablate-policy", help="Table IV: trajectory only / control only / hybrid / hybrid + creeping")
    ab.add_argument("--policy", required=True, help="checkpoint directory")
    ab.add_argument("--split", default="test", choices=["train", "test"])
    ab.add_argument("--scenario", help="only this scenario type")
    ab.add_argument("--routes", type=int, help="the first N routes of the split")
    ab.add_argument("--workers", type=int, default=2)
    ab.add_argument("--json", help="write the rows as JSON here")
    ab.set_defaults(fn=cmd_ablate_policy, env=None)

    from takead.data.cli import add_data_parser

    add_data_parser(sub)

    from learner.cli import add_parsers

    add_parsers(sub)

    x = sub.add_parser("experiment", help="reproduce a table or figure of the paper (resumable; see results/README.md)")
    x.add_argument("name", help="baselines | il | takead | stall | constant-lr | strategies | ablation | zeroshot | videos | all")
    x.add_argument("--work", default="results/work", help="work directory (every product; rerun to resume)")
    x.add_argument("--preset", default="default")
    x.add_argument("--seeds", default="0,1,2", help="comma-separated seeds of the headline rows")
    x.add_argument("--rounds", type=int, default=5, help="post-optimisation rounds of the TakeAD runs")
    x.add_argument("--table-round", type=int, default=4, help="the round the tables report")
    x.add_argument("--strategy-rounds", type=int, default=1, help="rounds of each Table V variant (the paper: 1)")
    x.add_argument("--actors", type=int, default=2)
    x.add_argument("--workers", type=int, default=2, help="evaluation / demo workers")
    x.add_argument("--eval-routes", type=int, help="evaluate on the first N test routes only")
    x.add_argument("--episodes", type=int, default=20, help="episodes per zero-shot environment")
    x.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE", help="override for every run")
    x.set_defaults(fn=cmd_experiment)

    rp = sub.add_parser("report", help="results/README.md tables, results.json, figures, checkpoints from the work directory")
    rp.add_argument("--work", default="results/work")
    rp.add_argument("--out", default="results")
    rp.add_argument("--seeds", default="0,1,2")
    rp.add_argument("--table-round", type=int, default=4)
    rp.add_argument("--strategy-rounds", type=int, default=1)
    rp.add_argument("--rounds", type=int, default=5)
    rp.set_defaults(fn=cmd_report)

    r = sub.add_parser("render", help="write a short video (GIF) of one route")
    r.add_argument("--scenario", default="hard_brake")
    r.add_argument("--seed", type=int, default=1_000_000)
    r.add_argument("--split", default="test", choices=["train", "test"])
    r.add_argument("--env", help="any highway-env id instead of a scenario")
    r.add_argument("--policy", default="idm")
    r.add_argument("--every", type=int, default=1, help="keep every k-th frame")
    r.add_argument("--takeovers", action="store_true",
                   help="run the expert in shadow mode; red border while it would have taken over (checkpoint policies)")
    r.add_argument("--out", default="clip.gif")
    r.set_defaults(fn=cmd_render)
    return p


def main(argv: list[str] | None = None) -> int:
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", message=".*env.unwrapped.*")
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except (UsageError, ConfigError, KeyError, ValueError, FileExistsError, FileNotFoundError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
        print(f"takead {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
