"""``takead eval | breakdown | triggers | scenarios | render | ablate-policy``: closed-loop evaluation and its views."""

from __future__ import annotations

import json
import time
from functools import partial
from pathlib import Path

from takead.app.cli import views
from takead.app.cli.common import UsageError, add_preset_args, at_least_one, free_port, output_file


def _emit(text: str, md: str | None) -> None:
    """Print a Markdown report, and write it to ``md`` too (atomically) if given."""
    print(text)
    if md:
        from takead.io import atomic_path

        with atomic_path(md) as tmp:
            tmp.write_text(text)


def _specs(args):
    from takead.evaluate import ExternalSpec, external_config
    from takead.scenarios import split_routes

    if getattr(args, "config", "{}") != "{}" and not args.env:
        raise UsageError("--config is the config of an --env (a highway-env id); the suite's routes take none")
    if args.env:
        try:
            config = json.loads(args.config)
        except json.JSONDecodeError as exc:
            raise UsageError(f"--config is not valid JSON ({exc.msg} at position {exc.pos}): {args.config!r}") from None
        if not isinstance(config, dict):
            raise UsageError(f"--config must be a JSON object, got {type(config).__name__}")
        external_config(args.env, config)  # validates the id and every key before any work
        at_least_one("--episodes", args.episodes)
        return [ExternalSpec(args.env, args.seed + k, json.dumps(config, sort_keys=True)) for k in range(args.episodes)]
    at_least_one("--routes", args.routes)
    return split_routes(args.split, args.scenario, args.routes)


def cmd_eval(args) -> int:
    from takead.actors.policies import policy_spec
    from takead.evaluate import evaluate, report
    from takead.io import write_json
    from takead.run.roles.ray_pool import pools

    policy = policy_spec(args.policy)
    specs = _specs(args)
    output_file("--json", args.json)
    at_least_one("--workers", args.workers)
    at_least_one("--batch", args.batch)
    console = views.console()
    view = None
    if args.live_view is not None:
        policy, view = _live(policy, args)
        console.print(f"live view: open ws://127.0.0.1:{view.port} in Foxglove")
    t0 = time.perf_counter()
    with views.count_progress("eval", args.policy, len(specs), args.quiet) as update:
        logs = evaluate(policy, specs, args.workers, pools(args.workers), batch=args.batch,
                        progress=lambda i, n, log: update(i, f"{args.policy} {log.scenario}"))
    wall = time.perf_counter() - t0
    out = report(args.policy, logs, {"split": "zero-shot" if args.env else args.split})
    errors = [r for r in out["routes"] if r["ended"] == "error"]
    stdout = views.stdout()
    stdout.print(views.eval_table(out, f"{args.policy} on {args.env or args.split} ({len(logs)} routes, {wall:.0f} s)"))
    stdout.print(views.per_type_table(out))
    if errors:
        console.print(f"[red]{len(errors)} route(s) failed to run (scored 0); first: {errors[0]['error'].splitlines()[0]}")
    if args.json:  # deterministic: the same routes and seeds give the same file, whatever --workers
        write_json(args.json, out)
        console.print(f"wrote {args.json} ({wall:.0f} s with {args.workers} worker(s))")
    if view is not None:
        view.close()
    return 0


def _live(policy, args):
    """``--live-view PORT``: the policy wrapped to stream every step to Foxglove (this process only)."""
    from takead.actors.live import LivePolicy, LiveView
    from takead.policy import PolicySpec

    if args.workers != 1:
        raise UsageError("--live-view shows the routes driven in this process: use it with --workers 1")
    free_port("--live-view", args.live_view)
    view = LiveView(args.live_view)
    make = policy.make
    return PolicySpec(policy.name, lambda: LivePolicy(make(), view, policy.name)), view


def _eval_doc(path: str) -> dict:
    from pathlib import Path

    p = Path(path)
    if not p.is_file():
        raise UsageError(f"{path}: no such evaluation file (write one with takead eval --json)")
    try:
        doc = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise UsageError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("routes"), list):
        raise UsageError(f"{path}: not a takead eval report (no 'routes' list)")
    return doc


def cmd_breakdown(args) -> int:
    from takead.breakdown import breakdown, markdown, paired_delta, paired_interval

    doc = _eval_doc(args.eval)
    delta = interval = None
    if args.vs:
        try:
            base = _eval_doc(args.vs)
            delta, interval = paired_delta(base, doc), paired_interval(base, doc)
        except ValueError as exc:
            raise UsageError(f"{args.eval} vs {args.vs}: {exc}") from None
    title = f"## Failures of {doc.get('policy', args.eval)} ({doc.get('split', '?')}, {len(doc['routes'])} routes)"
    if args.vs:
        title += f", Δ against {args.vs}"
    text = f"{title}\n\n{markdown(breakdown(doc), delta, interval=interval)}"
    _emit(text, args.md)
    return 0


def cmd_triggers(args) -> int:
    from dataclasses import asdict

    from takead.actors.takeover import TRIGGERS, enabled
    from takead.coverage import report
    from takead.io import write_json
    from takead.presets import load_preset

    preset = load_preset(args.preset, args.set)
    unions = {}
    for text in args.union or ():
        name, _, body = text.rpartition("=")
        members = tuple(t.strip() for t in body.split(",") if t.strip())
        unknown = [t for t in members if t not in TRIGGERS]
        if unknown or not members:
            raise UsageError(f"--union {text!r}: unknown trigger(s) {unknown or '(none)'}; known: {', '.join(TRIGGERS)}")
        unions[name or "+".join(members)] = members
    if not unions:
        unions[f"preset ({'+'.join(enabled(preset.takeover))})"] = enabled(preset.takeover)
    output_file("--json", args.json)
    output_file("--md", args.md)
    output_file("--summary", args.summary)
    if args.runs:
        docs = [_eval_doc(p) for p in args.runs]
        source = ", ".join(args.runs)
    else:
        if not args.policy:
            raise UsageError("give --policy CKPT to drive, or coverage runs to read (takead triggers --json's files)")
        docs = [_coverage_run(args, preset)]
        source = args.policy
    try:
        text, summary = report(docs, TRIGGERS, unions, preset.takeover.duration)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    split = {d.get("split", "?") for d in docs}
    title = (f"## What each takeover trigger catches: {source} ({', '.join(sorted(split))}), the expert in shadow, "
             f"every trigger evaluated on its own at every step\n\n")
    _emit(title + text, args.md)
    if args.summary:
        write_json(args.summary, {"source": source, "split": sorted(split), "takeover": asdict(preset.takeover), **summary})
    return 0


def _coverage_run(args, preset) -> dict:
    """Drive the routes with the policy, every trigger evaluated at every step (ShadowedPolicy's coverage)."""
    from dataclasses import asdict

    from takead.actors.shadow import shadowed_checkpoint
    from takead.evaluate import evaluate, evaluate_to_file, report
    from takead.policy import PolicySpec, is_checkpoint
    from takead.run.roles.ray_pool import pools

    if not is_checkpoint(args.policy):
        raise UsageError(f"--policy {args.policy!r} is not a checkpoint directory")
    spec = PolicySpec(args.policy, partial(shadowed_checkpoint, args.policy, asdict(preset.takeover),
                                           asdict(preset.expert), True))
    specs = _specs(args)
    extra = {"split": args.split, "takeover": asdict(preset.takeover)}
    if args.json:
        return evaluate_to_file(spec, specs, args.json, args.workers, pools(args.workers), extra)
    return report(spec.name, evaluate(spec, specs, args.workers, pools(args.workers)), extra)


def cmd_noise_floor(args) -> int:
    from takead.app.noise_floor import markdown, noise_floor
    from takead.policy import is_checkpoint
    from takead.run.roles.ray_pool import pools

    if not is_checkpoint(args.policy):
        raise UsageError(f"--policy {args.policy!r} is not a checkpoint directory")
    at_least_one("--copies", args.copies)
    if not args.scale > 0:
        raise UsageError(f"--scale must be > 0, got {args.scale}")
    specs = _specs(args)
    floor = noise_floor(args.policy, specs, args.out, args.copies, args.scale, args.workers, pools(args.workers),
                        args.split, log=views.console().print)
    _emit(markdown(floor), args.md)
    return 0


def cmd_scenarios(args) -> int:
    from takead.scenarios import SCENARIOS, env_id

    views.stdout().print(views.scenarios_table(SCENARIOS, env_id))
    print(f"{len(SCENARIOS)} types, {sum(s.test_routes for s in SCENARIOS.values())} test routes, "
          f"{sum(s.val_routes for s in SCENARIOS.values())} val routes")
    return 0


def cmd_render(args) -> int:
    from takead.actors.render import render_gif
    from takead.evaluate import ExternalSpec
    from takead.metrics import route_score
    from takead.scenarios import RouteSpec, check_scenario

    output_file("--out", args.out)
    at_least_one("--every", args.every)
    if args.env:
        spec = ExternalSpec(args.env, args.seed)
    else:
        check_scenario(args.scenario)
        spec = RouteSpec(args.scenario, args.seed, args.split)
    replaced = Path(args.out).exists()
    r = render_gif(args.policy, spec, args.out, args.every, args.takeovers)
    note = f", shadow takeovers {r.takeovers} ({r.takeover_steps} steps)" if args.takeovers else ""
    print(f"{'replaced' if replaced else 'wrote'} {args.out}: {r.frames} frames, ended {r.log.ended}, "
          f"score {route_score(r.log):.1f}, infractions {[i.kind for i in r.log.infractions]}{note}")
    return 0


def cmd_ablate_policy(args) -> int:
    from takead.app.paper import ablate
    from takead.io import write_json
    from takead.run.roles.ray_pool import pools

    specs = _specs(args)
    output_file("--json", args.json)
    rows = ablate(args.policy, specs, args.workers, pools(args.workers), args.split, log=views.console().print,
                  paper_only=args.paper_only)
    views.stdout().print(views.ablation_table(
        rows, f"control branch and safety creeping ablation ({len(specs)} {args.split} routes)"))
    if args.json:
        write_json(args.json, rows)
    return 0


def _route_args(p, split: str) -> None:
    """The routes a command drives and its workers (eval, triggers, ablate-policy)."""
    p.add_argument("--split", default=split, choices=["train", "val", "test", "ext"],
                   help="route split (ext: the extended evaluation split, 448 routes drawn like test)")
    p.add_argument("--scenario", help="only this scenario type")
    p.add_argument("--routes", type=int, help="the first N routes of the split, spread over scenario types")
    p.add_argument("--workers", type=int, default=2, help="parallel route workers (Ray actors; 1 = in process)")


def add_parsers(sub) -> None:
    e = sub.add_parser("eval", help="closed-loop evaluation with Bench2Drive-style metrics")
    e.add_argument("--policy", default="idm", help="idm | constant | expert | expert-binned | a checkpoint directory "
                   "(DIR or DIR?mode=trajectory&creeping=false) | module.path:factory | an installed plugin's name")
    _route_args(e, "test")
    e.add_argument("--batch", type=int, default=8, help="routes each worker drives side by side with a learned "
                   "policy, one batched forward per step (1 = one after the other; the results are the same)")
    e.add_argument("--live-view", type=int, metavar="PORT",
                   help="stream every route to Foxglove (ws://127.0.0.1:PORT) as it is driven (with --workers 1)")
    e.add_argument("--json", help="write the report as JSON here")
    e.add_argument("--env", help="any highway-env id (zero-shot), instead of the suite")
    e.add_argument("--config", default="{}", help="JSON config for --env")
    e.add_argument("--episodes", type=int, default=10, help="episodes for --env")
    e.add_argument("--seed", type=int, default=0, help="first seed for --env")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(fn=cmd_eval)

    b = sub.add_parser("breakdown", help="why routes fail: per scenario type, how failed routes ended, their "
                       "infractions and what the policy's branches did (from takead eval --json)")
    b.add_argument("eval", help="an evaluation JSON (takead eval --json)")
    b.add_argument("--vs", help="a baseline evaluation of the same routes: adds the paired ΔDS / ΔSR per type")
    b.add_argument("--md", help="also write the table here (Markdown)")
    b.set_defaults(fn=cmd_breakdown)

    t = sub.add_parser("triggers", help="which takeover triggers are worth their labels: the policy keeps driving "
                       "with the expert in shadow, every trigger evaluated at every step; failure recall, false "
                       "alarms per km and expert samples per km, per trigger, union and scenario type")
    t.add_argument("runs", nargs="*", metavar="COVERAGE.json",
                   help="read these coverage runs (an earlier --json; several pool their routes) instead of driving")
    t.add_argument("--policy", help="checkpoint directory to drive")
    _route_args(t, "val")
    t.add_argument("--union", action="append", metavar="[NAME=]T1,T2,...",
                   help="also report the union of these triggers (repeatable; default: the preset's triggers); "
                        "the failures the last one misses are listed")
    t.add_argument("--json", help="also write the coverage run (per-route trigger_steps) here")
    t.add_argument("--md", help="also write the tables here (Markdown)")
    t.add_argument("--summary", help="also write the figures here (JSON)")
    add_preset_args(t)
    t.set_defaults(fn=cmd_triggers, env=None)

    n = sub.add_parser("noise-floor", help="the evaluation's noise floor: DS of a checkpoint and of copies whose "
                       "weights moved by a negligible amount (× (1 + scale·ε)), on the same routes (resumable)")
    n.add_argument("--policy", required=True, help="checkpoint directory")
    _route_args(n, "val")
    n.add_argument("--copies", type=int, default=5, help="perturbed copies")
    n.add_argument("--scale", type=float, default=1e-6, help="relative size of each weight's perturbation")
    n.add_argument("--out", required=True, help="directory for the copies, their evaluations and floor.json")
    n.add_argument("--md", help="also write the table here (Markdown)")
    n.set_defaults(fn=cmd_noise_floor, env=None)

    s = sub.add_parser("scenarios", help="list the scenario types, their abilities and split sizes")
    s.set_defaults(fn=cmd_scenarios)

    ab = sub.add_parser("ablate-policy", help="Table IV: trajectory only / control only / hybrid (Eq. 10) / "
                        "hybrid + creeping, then the control-layer options (ensemble arbitration, graded brake, v1 steer)")
    ab.add_argument("--policy", required=True, help="checkpoint directory")
    _route_args(ab, "test")
    ab.add_argument("--json", help="write the rows as JSON here")
    ab.add_argument("--paper-only", action="store_true", help="only the paper's four rows")
    ab.set_defaults(fn=cmd_ablate_policy, env=None)

    r = sub.add_parser("render", help="write a short video (GIF) of one route")
    r.add_argument("--scenario", default="hard_brake", help="scenario type (takead scenarios lists them)")
    r.add_argument("--seed", type=int, default=1_000_000, help="route seed (it must belong to --split)")
    r.add_argument("--split", default="test", choices=["train", "val", "test"], help="route split")
    r.add_argument("--env", help="any highway-env id instead of a scenario")
    r.add_argument("--policy", default="idm", help="a baseline's name, a checkpoint directory or module.path:factory")
    r.add_argument("--every", type=int, default=1, help="keep every k-th frame")
    r.add_argument("--takeovers", action="store_true",
                   help="run the expert in shadow mode; red border while it would have taken over (checkpoint policies)")
    r.add_argument("--out", default="clip.gif", help="GIF file to write")
    r.set_defaults(fn=cmd_render)
