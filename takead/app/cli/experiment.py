"""``takead experiment | report``: the paper's experiments (resumable) and the results report."""

from __future__ import annotations

import time
from pathlib import Path

from takead.app.cli import views
from takead.app.cli.common import Interrupted, UsageError


def _seeds(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise UsageError(f"--seeds must be comma-separated integers, got {text!r}") from None


def cmd_experiment(args) -> int:
    from takead.app.experiments import Runner
    from takead.app.workdir import ExperimentConfig

    cfg = ExperimentConfig(work=args.work, preset=args.preset, seeds=_seeds(args.seeds), rounds=args.rounds,
                           strategy_rounds=args.strategy_rounds, actors=args.actors,
                           workers=args.workers, zero_shot_episodes=args.episodes, zero_shot_envs=args.zero_shot_envs,
                           videos=args.videos, overrides=tuple(args.set),
                           eval_routes=args.eval_routes, local=args.local, screen_seeds=args.screen_seeds,
                           log=views.console().print)
    t0 = time.perf_counter()
    try:
        Runner(cfg).run(args.name)
    except KeyboardInterrupt:
        raise Interrupted(f"every finished product is kept in {args.work}; the same command continues") from None
    print(f"experiment {args.name} done in {time.perf_counter() - t0:.0f} s; products in {args.work}")
    return 0


def cmd_report(args) -> int:
    from takead.app.headline import fill, shown
    from takead.app.report import Report
    from takead.app.workdir import ExperimentConfig

    if not Path(args.work).is_dir():
        raise UsageError(f"--work {args.work}: no such directory (the products of takead experiment)")
    if args.readme and not Path(args.readme).is_file():
        raise UsageError(f"--readme {args.readme}: no such file")
    if args.readme and shown(Path(args.readme).read_text()) is None:  # before anything is written
        raise UsageError(f"--readme {args.readme}: no <!-- BEGIN headline --> ... <!-- END headline --> block")
    if (Path(args.out) / "results.json").is_file() and not args.force:
        raise UsageError(f"{args.out} holds a report already ({args.out}/results.json, e.g. the committed results): "
                         "pass --force to rewrite it (blocks with no products in --work keep what they show), "
                         "or --out another directory")
    cfg = ExperimentConfig(args.work, seeds=_seeds(args.seeds), strategy_rounds=args.strategy_rounds)
    report = Report(cfg, args.out, args.before)
    blocks = report.write()
    if args.readme:
        if not fill(Path(args.readme), report.records):
            raise UsageError(f"--readme {args.readme}: no <!-- BEGIN headline --> ... <!-- END headline --> block")
        print(f"updated {args.readme}'s results table")
    missing = [k for k, v in blocks.items() if v.startswith("_Not run yet")]
    print(f"wrote {args.out}/README.md, results.json" + (f"; not run yet: {', '.join(missing)}" if missing else "")
          + (f"; kept as they were (no products in {args.work}): {', '.join(report.kept)}" if report.kept else ""))
    for name, src in report.no_weights.items():
        print(f"{args.out}/checkpoints/{name}: not copied, {src} holds no weights (a run kept without them)")
    for name, same in report.same_checkpoint.items():
        print(f"{args.out}/checkpoints/{name}: not copied, its run chose the checkpoint of checkpoints/{same}")
    return 0


def _envs(text: str) -> tuple[str, ...]:
    """``a,b`` → ``("a", "b")`` (argparse applies it to a string default too)."""
    return tuple(x.strip() for x in text.split(",") if x.strip())


def add_parsers(sub) -> None:
    from takead.app.definitions import EXPERIMENTS, ZERO_SHOT

    x = sub.add_parser("experiment", help="reproduce a table or figure of the paper (resumable; see results/README.md)")
    x.add_argument("name", metavar="NAME", help=" | ".join(EXPERIMENTS))
    x.add_argument("--work", default="results/work", help="work directory (every product; rerun to resume)")
    x.add_argument("--preset", default="default", help="preset of every run (a name or a YAML path)")
    x.add_argument("--seeds", default="0,1,2", help="comma-separated seeds of the headline rows")
    x.add_argument("--rounds", type=int, help="post-optimisation rounds of the TakeAD runs (default: the preset's "
                   "run.rounds); the tables report the round each run chose on val")
    x.add_argument("--strategy-rounds", type=int, default=1, help="rounds of each Table V variant (the paper: 1)")
    x.add_argument("--actors", type=int, default=2, help="rollout actors of every run")
    x.add_argument("--workers", type=int, default=2, help="evaluation / demo workers")
    x.add_argument("--eval-routes", type=int, help="evaluate on the first N test routes only")
    x.add_argument("--episodes", type=int, default=20, help="episodes per zero-shot environment")
    x.add_argument("--zero-shot-envs", type=_envs, default=",".join(ZERO_SHOT), metavar="ENV,...",
                   help="Table III's highway-env environments, comma-separated")
    x.add_argument("--videos", type=int, help="render the first N of Fig. 5's routes only (default: all)")
    x.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE", help="override for every run")
    x.add_argument("--local", action="store_true", help="every run's services in this process (takead run --local)")
    x.add_argument("--screen-seeds", type=int, default=2, help="simpo-arms: seeds screened on val before a setting "
                   "is chosen and tested")
    x.set_defaults(fn=cmd_experiment)

    rp = sub.add_parser("report", help="results/README.md tables, results.json, figures, checkpoints from the work directory")
    rp.add_argument("--work", default="results/work", help="work directory of takead experiment (read only)")
    rp.add_argument("--out", default="results", help="directory of README.md, results.json, figures and checkpoints")
    rp.add_argument("--seeds", default="0,1,2", help="comma-separated seeds of the headline rows")
    rp.add_argument("--strategy-rounds", type=int, default=1, help="the round Table V reads (its runs' last)")
    rp.add_argument("--force", action="store_true", help="rewrite an OUT that holds a report already")
    rp.add_argument("--before", help="rows of an earlier generation shown below Tables I/II and IV "
                    "(default OUT/before.json, if present)")
    rp.add_argument("--readme", help="also write the headline results table into this file's headline block "
                    "(the project's README.md)")
    rp.set_defaults(fn=cmd_report)
