"""``takead run | collect | learn | status | scale``: the round loop, one collection round, one
learning round from a stored collection, and the running collection's figures and pool size."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from rich.live import Live

from takead.app.cli import views
from takead.app.cli.common import Interrupted, UsageError, add_preset_args, free_port
from takead.io import write_json


def cmd_run(args) -> int:
    from takead.run.directory import RunDir
    from takead.run.launch import RunRequest, run

    out = args.resume or args.out
    if not out:
        raise UsageError("give --out RUN_DIR (a new run) or --resume RUN_DIR")
    if args.resume and args.out and Path(args.out).resolve() != Path(args.resume).resolve():
        raise UsageError(f"--resume {args.resume} continues that run in place; --out {args.out} names another "
                         "directory (drop --out)")
    _live_view(args)
    request = RunRequest(out, args.preset, tuple(args.set), args.rounds, args.actors, args.demos, args.init,
                         args.collected)
    t0 = time.perf_counter()
    try:
        with Live(console=views.console(), refresh_per_second=2, transient=True) as live:
            rounds = run(request, resume=bool(args.resume), auto_resume=args.auto_resume, log=live.console.print,
                         on_status=None if args.quiet else lambda s: live.update(views.status_view(s.to_json())),
                         local=args.local)
    except KeyboardInterrupt:
        raise Interrupted(f"what is done is kept; continue with: takead run --resume {out}") from None
    split = rounds[0].get("split", "test") if rounds else "test"
    views.stdout().print(views.rounds_table(rounds, f"TakeAD rounds in {out}, {split} split "
                                                    f"({time.perf_counter() - t0:.0f} s)"))
    print(f"wrote {out}/{RunDir.SUMMARY} and {out}/{RunDir.PLOT}")
    c = RunDir(out).chosen()
    if c is not None:
        print(f"chosen: round {c['round']} ({c['chosen_by']}); on the test split DS {c['test']['ds']:.2f}, "
              f"SR {c['test']['sr']:.2f} ({c['checkpoint']}/eval.json)")
    return 0


def _live_view(args) -> None:
    """``--live-view PORT``: the ``rollout.live_view`` override (foxglove-sdk's server on loopback)."""
    if args.live_view is not None:
        free_port("--live-view", args.live_view)
        args.set = [*args.set, f"rollout.live_view={args.live_view}"]
        print(f"live view: open ws://127.0.0.1:{args.live_view} in Foxglove (the first actor's first env)")


def cmd_collect(args) -> int:
    from takead.actors.rollout import RolloutSpec
    from takead.policy.agent import policy_config
    from takead.policy.checkpoint import load_checkpoint
    from takead.presets import load_preset
    from takead.run.roles.ray_services import collect_round
    from takead.run.roles.runtime import init_ray

    _live_view(args)
    preset = load_preset(args.preset, args.set)
    ckpt = load_checkpoint(args.policy)
    if args.samples < 1 or args.actors < 1:
        raise UsageError(f"--samples and --actors must be >= 1, got {args.samples}, {args.actors}")
    rollout = preset.rollout if args.envs is None else dataclasses.replace(preset.rollout, envs=args.envs)
    init_ray(num_cpus=args.actors if args.num_cpus is None else args.num_cpus)
    spec = RolloutSpec(rollout, preset.takeover, policy_config(ckpt), preset.expert)
    t0 = time.perf_counter()
    with Live(console=views.console(), refresh_per_second=2, transient=False) as live:
        status = collect_round(ckpt, args.round, args.samples, args.actors, args.out, spec, demos=args.demos,
                         on_update=None if args.quiet else lambda s: live.update(views.status_view(s.to_json())))
    doc = status.to_json()
    print(json.dumps({"round": doc["round"], "stored": doc["stored"], "new": doc["new"],
                      "seconds": round(time.perf_counter() - t0, 1), "totals": doc["totals"],
                      "by_trigger": doc["store"].get("round", {}).get("by_trigger", {})}))
    return 0


def cmd_status(args) -> int:
    from rich.console import Console

    from takead.run.directory import RunDir
    from takead.run.status import read_status

    if args.address:
        from takead.run.roles.control_actor import live_figures
        from takead.run.roles.runtime import init_ray

        init_ray(address=args.address)
        doc = live_figures()
        if args.json:
            print(json.dumps(doc, indent=1, default=str))
        elif doc["status"]:
            Console(width=150).print(views.status_view(doc["status"]))
        else:
            print(f"target {doc['target']} rollout actors; no collection round has reported yet")
        return 0
    if not args.run_dir:
        raise UsageError("give a RUN_DIR, or --address auto for the collection running in this Ray cluster")
    stage = RunDir(args.run_dir).standing()
    doc = read_status(args.run_dir) if stage is None or (Path(args.run_dir) / RunDir.STATUS).is_file() else None
    if args.json:
        print(json.dumps({**(doc or {}), **({"run_stage": stage} if stage else {})}, indent=1))
        return 0
    if stage:
        now = f"now (or next): {stage['current']}" if stage["current"] else "finished"
        print(f"run {args.run_dir}: {len(stage['done'])} of {len(stage['stages'])} stages done; {now}")
        run_dir = RunDir(args.run_dir)
        rounds = run_dir.rounds()
        if rounds:  # every round so far, as the run prints them at its end
            split = rounds[0].get("split", "test")
            views.stdout().print(views.rounds_table(rounds, f"rounds of {args.run_dir}, {split} split"))
        chosen = run_dir.chosen()
        if chosen is not None:
            print(f"chosen: round {chosen['round']} ({chosen['chosen_by']}); on the test split DS "
                  f"{chosen['test']['ds']:.2f}, SR {chosen['test']['sr']:.2f}")
    if doc is None:
        print("no collection has run there yet" if not stage or stage["current"] else "")
        return 0
    Console(width=150).print(views.status_view(doc))
    age = time.time() - doc["updated"]
    print(f"collection updated {age:.0f} s ago" + ("" if doc["done"] else " (running)"))
    return 0


def cmd_learn(args) -> int:
    from takead.learner.offline import learn_offline
    from takead.presets import load_preset

    preset = load_preset(args.preset, args.set)
    if args.round < 1:
        raise UsageError(f"--round must be >= 1, got {args.round}")
    losses = learn_offline(args.init, args.store, args.round, preset.learner, args.out, args.demos)
    for stage, m in losses.stages():
        shown = {k: round(v, 4) for k, v in m.items() if isinstance(v, float) and ("/" in k or k in ("loss", "samples_per_s"))}
        print(f"{stage}: {json.dumps(shown)}")
    print(f"wrote {args.out} (evaluate it: takead eval --policy {args.out} --split val)")
    return 0


def cmd_scale(args) -> int:
    from takead.run.roles.control_actor import scale
    from takead.run.roles.runtime import init_ray

    if args.actors < 1:
        raise UsageError(f"--actors must be >= 1, got {args.actors}")
    init_ray(address=args.address)
    print(json.dumps({"actors": args.actors, "before": scale(args.actors)}))
    return 0


def cmd_chaos(args: argparse.Namespace) -> int:
    """takead run with each component SIGKILLed in turn; the invariants after (exit 1 if one broke)."""
    from takead.run.chaos import run_chaos

    run_args = args.run_args[1:] if args.run_args[:1] == ["--"] else args.run_args
    kills = [k.strip() for k in args.kill.split(",") if k.strip()]
    report = run_chaos(run_args, args.out, kills, timeout_s=args.timeout,
                       log=lambda line: print(line, file=sys.stderr, flush=True))
    if args.json:
        write_json(args.json, report.to_json())
    for k in report.kills:
        print(f"killed {k.what:<8} pid {k.pid:<7} at {k.at_s:7.1f} s  "
              + (f"round {k.stage} collection, {k.stored} samples stored" if k.stored is not None else f"after {k.stage}"))
    for what in report.missed:
        print(f"not killed: {what} (the run ended first)")
    for name, verdict in report.invariants.items():
        print(f"{'ok  ' if verdict == 'ok' else 'FAIL'} {name}" + ("" if verdict == "ok" else f": {verdict}"))
    print(f"chaos {'passed' if report.ok else 'FAILED'} in {report.seconds:.0f} s (exit codes {report.returncodes}); "
          f"the run's output: {args.out}.chaos.log")
    return 0 if report.ok else 1


def add_parsers(sub) -> None:
    ch = sub.add_parser("chaos", help="takead run while each component is SIGKILLed in turn (rollout actor, store, "
                        "pool control, learner, driver), then the checks that nothing was lost or stored twice")
    ch.add_argument("--out", required=True, help="the new run directory")
    ch.add_argument("--kill", default="rollout,store,control,learner,driver",
                    help="what to kill, in this order (comma-separated)")
    ch.add_argument("--timeout", type=float, default=3600, help="seconds before the run is given up")
    ch.add_argument("--json", help="also write the report (kills, invariants) to this JSON file")
    ch.add_argument("run_args", nargs=argparse.REMAINDER, help="takead run's options, after --: -- --preset smoke")
    ch.set_defaults(fn=cmd_chaos)

    r = sub.add_parser("run", help="everything: demos, pre-training, rounds of collect/DAgger/SimPO/eval (resumable)")
    r.add_argument("--rounds", type=int, help="post-optimisation rounds (default from the preset; with "
                   "--resume: extend the run to this many rounds)")
    r.add_argument("--actors", type=int, help="rollout actors (default from the preset)")
    r.add_argument("--out", help="new run directory")
    r.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its last completed stage")
    r.add_argument("--auto-resume", action="store_true",
                   help="with --out: continue the run there if it holds one with the same settings (job retries)")
    r.add_argument("--demos", help="demonstration directory: without --init the run records demos there (default "
                   "OUT/demos) until it holds demos.samples; with --init it records none, and DAgger replays these "
                   "(required then)")
    r.add_argument("--init", help="start from this checkpoint instead of pre-training")
    r.add_argument("--collected", metavar="RUN_DIR", help="take round 1's takeovers from this run (same --init, "
                   "config differing only in learner.*) instead of collecting them")
    add_preset_args(r)
    r.add_argument("--local", action="store_true", help="every service in this process, no Ray (the rollout "
                   "workers drive in turn)")
    r.add_argument("--quiet", action="store_true", help="no live collection view")
    r.add_argument("--live-view", type=int, metavar="PORT",
                   help="stream the first actor's first env to Foxglove (ws://127.0.0.1:PORT) as it drives")
    r.set_defaults(fn=cmd_run)

    c = sub.add_parser("collect", help="one round of takeover collection with Ray rollout actors -> RUN_DIR/store")
    c.add_argument("--policy", required=True, help="checkpoint directory driving the rollouts")
    c.add_argument("--round", type=int, default=1, help="round number (shards go to store/round-RR)")
    c.add_argument("--samples", type=int, default=2000,
                   help="stop once the round holds this many takeover samples (resumes a partial round)")
    c.add_argument("--actors", type=int, default=2, help="rollout actors (one CPU each)")
    c.add_argument("--envs", type=int, help="envs per actor (batched policy forward); default from the preset")
    c.add_argument("--out", required=True, help="run directory (store/, collect-status.json)")
    c.add_argument("--demos", help="demonstration directory (recorded in the store for DAgger)")
    add_preset_args(c)
    c.add_argument("--num-cpus", type=int, help="CPUs of the local Ray instance (default: --actors)")
    c.add_argument("--quiet", action="store_true", help="no live view")
    c.add_argument("--live-view", type=int, metavar="PORT",
                   help="stream the first actor's first env to Foxglove (ws://127.0.0.1:PORT) as it drives")
    c.set_defaults(fn=cmd_collect)

    lr = sub.add_parser("learn", help="one round of learning from a stored collection (DAgger, then SimPO, as the "
                        "preset's learner section says), in this process -> a checkpoint")
    lr.add_argument("--init", required=True, help="checkpoint to start from (its learner state too, if it has one)")
    lr.add_argument("--store", required=True, help="a replay store (a run's store/ directory)")
    lr.add_argument("--round", type=int, default=1, help="the store's round to learn (DAgger: every round up to it)")
    lr.add_argument("--demos", help="demonstration directory for DAgger (none: the store's rounds only)")
    lr.add_argument("--out", required=True, help="new checkpoint directory")
    add_preset_args(lr)
    lr.set_defaults(fn=cmd_learn)

    s = sub.add_parser("status", help="figures of a running or finished collection")
    s.add_argument("run_dir", nargs="?", help="run directory")
    s.add_argument("--address", help="ask the collection running in a Ray cluster instead (e.g. auto)")
    s.add_argument("--json", action="store_true", help="print the status as JSON (for scripts)")
    s.set_defaults(fn=cmd_status)

    k = sub.add_parser("scale", help="resize the rollout pool of the collection running in a Ray cluster")
    k.add_argument("--actors", type=int, required=True, help="rollout actors wanted (the autoscaler is asked for them)")
    k.add_argument("--address", default="auto", help="the cluster (auto: this node's cluster, or RAY_ADDRESS)")
    k.set_defaults(fn=cmd_scale)
