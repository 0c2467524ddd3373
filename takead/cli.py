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


def cmd_render(args) -> int:
    import imageio.v2 as imageio

    from takead.evaluate import ExternalSpec, run_route
    from takead.metrics import route_score
    from takead.scenarios import RouteSpec, check_scenario

    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # "dummy" renders black frames
    if args.env:
        spec = ExternalSpec(args.env, args.seed)
    else:
        check_scenario(args.scenario)
        spec = RouteSpec(args.scenario, args.seed, args.split)
    frames: list = []
    log = run_route(args.policy, spec, render=True, frames=frames)
    if log.ended == "error":
        raise UsageError(f"the route failed to run: {log.error.splitlines()[0]}")
    frames = [f for f in frames if f is not None][:: max(1, args.every)]
    imageio.mimsave(args.out, frames, duration=1000 * log.dt * max(1, args.every), loop=0)
    print(f"wrote {args.out}: {len(frames)} frames, ended {log.ended}, score {route_score(log):.1f}, "
          f"infractions {[i.kind for i in log.infractions]}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="takead", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    e = sub.add_parser("eval", help="closed-loop evaluation with Bench2Drive-style metrics")
    e.add_argument("--policy", default="idm", help="idm | constant (learned checkpoints later)")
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

    r = sub.add_parser("render", help="write a short video (GIF) of one route")
    r.add_argument("--scenario", default="hard_brake")
    r.add_argument("--seed", type=int, default=1_000_000)
    r.add_argument("--split", default="test", choices=["train", "test"])
    r.add_argument("--env", help="any highway-env id instead of a scenario")
    r.add_argument("--policy", default="idm")
    r.add_argument("--every", type=int, default=1, help="keep every k-th frame")
    r.add_argument("--out", default="clip.gif")
    r.set_defaults(fn=cmd_render)
    return p


def main(argv: list[str] | None = None) -> int:
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", message=".*env.unwrapped.*")
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except (UsageError, ConfigError, KeyError, ValueError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
        print(f"takead {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
