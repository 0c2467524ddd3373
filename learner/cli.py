"""``takead collect`` and ``takead status``: one round of takeover collection and its figures."""

from __future__ import annotations

import dataclasses
import json
import time

from rich.console import Group
from rich.table import Table


def status_view(doc: dict):
    """The live view: one row per actor, then totals and ETA (``doc`` = collect-status JSON)."""
    t = Table(title=f"round {doc['round']}: {doc['stored']}/{doc['target']} takeover samples"
                    + (" (done)" if doc.get("done") else ""))
    for col in ("actor", "state", "env steps/s", "env steps", "episodes", "takeovers (risk/steer/stall)", "segments",
                "samples", "discarded", "policy v", "in flight"):
        t.add_column(col, justify="left" if col in ("actor", "state") else "right")
    for name, a in sorted(doc["actors"].items()):
        tk = a["takeovers"]
        state = a.get("state", "running")
        t.add_row(name, state, f"{a['steps_per_s']:.1f}" if state == "running" else "—", str(a["env_steps"]), str(a["episodes"]),
                  f"{tk.get('collision_risk', 0)}/{tk.get('steer', 0)}/{tk.get('stall', 0)}", str(a["segments"]), str(a["samples"]),
                  str(sum(a["discarded"].values())), str(a["policy_version"]), str(a.get("inflight", 0)))
    tot = doc["totals"]
    eta = "—" if tot["eta_s"] is None else f"{tot['eta_s']:.0f} s"
    store = doc.get("store", {})
    by_trigger = store.get("round", {}).get("by_trigger", {})
    pool = doc.get("pool", {})
    lines = (f"pool: {pool.get('running', 0)} running, {pool.get('pending', 0)} starting, target {pool.get('target', '—')}; "
             f"total {tot['env_steps_per_s']:.1f} env steps/s (round mean {tot.get('mean_env_steps_per_s', 0):.1f}), "
             f"{tot['samples_per_s']:.1f} stored samples/s, "
             f"{tot['takeovers_per_km']:.2f} takeovers/km, ETA {eta}; stored by trigger {by_trigger}; "
             f"discarded {tot['discarded']}; store write p50 {store.get('write_p50_ms', 0):.1f} ms")
    return Group(t, lines)


def cmd_collect(args) -> int:
    from rich.console import Console
    from rich.live import Live

    from learner.collect import collect
    from takead.policy.agent import policy_config
    from takead.policy.checkpoint import load_checkpoint
    from takead.presets import load_preset
    from takead.runtime import init_ray

    preset = load_preset(args.preset, args.set)
    ckpt = load_checkpoint(args.policy)
    if args.samples < 1 or args.actors < 1:
        raise ValueError(f"--samples and --actors must be >= 1, got {args.samples}, {args.actors}")
    rollout = preset.rollout if args.envs is None else dataclasses.replace(preset.rollout, envs=args.envs)
    init_ray(num_cpus=args.actors if args.num_cpus is None else args.num_cpus)
    console = Console(stderr=True)
    t0 = time.perf_counter()
    with Live(console=console, refresh_per_second=2, transient=False) as live:
        status = collect(ckpt, args.round, args.samples, args.actors, args.out, rollout, preset.takeover,
                         policy_config(ckpt), demos=args.demos,
                         on_update=None if args.quiet else lambda s: live.update(status_view(s.to_json())))
    doc = status.to_json()
    print(json.dumps({"round": doc["round"], "stored": doc["stored"], "new": doc["new"], "seconds": round(time.perf_counter() - t0, 1),
                      "totals": doc["totals"], "by_trigger": doc["store"].get("round", {}).get("by_trigger", {})}))
    return 0


def cmd_status(args) -> int:
    from rich.console import Console

    from learner.collect import read_status

    if args.address:
        import ray

        from learner.pool import get_control
        from learner.system import NAMESPACE, STORE_NAME
        from takead.runtime import init_ray

        init_ray(address=args.address)
        control = get_control()
        doc = ray.get(control.figures.remote())
        try:
            doc["store"] = ray.get(ray.get_actor(STORE_NAME, namespace=NAMESPACE).figures.remote())
        except ValueError:
            doc["store"] = None
        if args.json:
            print(json.dumps(doc, indent=1, default=str))
        elif doc["status"]:
            Console(width=150).print(status_view(doc["status"]))
        else:
            print(f"target {doc['target']} rollout actors; no collection round has reported yet")
        return 0
    if not args.run_dir:
        raise ValueError("give a RUN_DIR, or --address auto for the collection running in this Ray cluster")
    doc = read_status(args.run_dir)
    if args.json:
        print(json.dumps(doc, indent=1))
    else:
        Console(width=150).print(status_view(doc))
        age = time.time() - doc["updated"]
        print(f"updated {age:.0f} s ago" + ("" if doc["done"] else " (running)"))
    return 0


def cmd_scale(args) -> int:
    import ray

    from learner.pool import get_control
    from takead.runtime import init_ray

    if args.actors < 1:
        raise ValueError(f"--actors must be >= 1, got {args.actors}")
    init_ray(address=args.address)
    before = ray.get(get_control().scale.remote(args.actors))
    print(json.dumps({"actors": args.actors, "before": before}))
    return 0


def cmd_run(args) -> int:
    from rich.console import Console
    from rich.live import Live
    from rich.table import Table

    from learner.run import run
    from takead.metrics import ABILITIES

    if args.resume:
        out = args.resume
    elif args.out:
        out = args.out
    else:
        raise ValueError("give --out RUN_DIR (a new run) or --resume RUN_DIR")
    console = Console(stderr=True)
    t0 = time.perf_counter()
    with Live(console=console, refresh_per_second=2, transient=True) as live:
        rounds = run(out, args.preset, args.set, args.rounds, args.actors, args.demos, args.init,
                     resume=bool(args.resume), auto_resume=args.auto_resume, log=live.console.print, live=None if args.quiet else live)
    t = Table(title=f"TakeAD rounds in {out} ({time.perf_counter() - t0:.0f} s)")
    for col in ("round", "DS", "SR (%)", "Efficiency", "Comfort", *[a.replace("_", " ").title() for a in ABILITIES],
                "Mean", "takeover samples", "takeovers/km (collection)"):
        t.add_column(col, justify="right")
    for r in rounds:
        ab = r["abilities"]
        cells = [r["ds"], r["sr"], r["efficiency"], r["comfort"], *[ab[a] for a in ABILITIES], ab["mean"]]
        t.add_row(str(r["round"]), *["—" if v is None else f"{v:.2f}" for v in cells],
                  str(r.get("takeover_samples", "—")), f"{r['collection_takeovers_per_km']:.2f}"
                  if "collection_takeovers_per_km" in r else "—")
    Console(width=160).print(t)
    print(f"wrote {out}/summary.json and {out}/rounds.png")
    return 0


def add_parsers(sub) -> None:
    r = sub.add_parser("run", help="everything: demos, pre-training, rounds of collect/DAgger/SimPO/eval (resumable)")
    r.add_argument("--preset", default="default", help="smoke | default | paper | path/to/preset.yaml")
    r.add_argument("--rounds", type=int, help="post-optimisation rounds (default from the preset)")
    r.add_argument("--actors", type=int, help="rollout actors (default from the preset)")
    r.add_argument("--out", help="new run directory")
    r.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its last completed stage")
    r.add_argument("--auto-resume", action="store_true",
                   help="with --out: continue the run there if it holds one with the same settings (job retries)")
    r.add_argument("--demos", help="use this demonstration directory (recorded there if short)")
    r.add_argument("--init", help="start from this checkpoint instead of pre-training")
    r.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    r.add_argument("--quiet", action="store_true", help="no live collection view")
    r.set_defaults(fn=cmd_run)

    c = sub.add_parser("collect", help="one round of takeover collection with Ray rollout actors -> RUN_DIR/store")
    c.add_argument("--policy", required=True, help="checkpoint directory driving the rollouts")
    c.add_argument("--round", type=int, default=1, help="round number (shards go to store/round-RRR)")
    c.add_argument("--samples", type=int, default=2000, help="stop once the round holds this many takeover samples (resumes a partial round)")
    c.add_argument("--actors", type=int, default=2, help="rollout actors (one CPU each)")
    c.add_argument("--envs", type=int, help="envs per actor (batched policy forward); default from the preset")
    c.add_argument("--out", required=True, help="run directory (store/, collect-status.json)")
    c.add_argument("--demos", help="demonstration directory (recorded in the store for DAgger)")
    c.add_argument("--preset", default="default")
    c.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    c.add_argument("--num-cpus", type=int, help="CPUs of the local Ray instance (default: --actors)")
    c.add_argument("--quiet", action="store_true", help="no live view")
    c.set_defaults(fn=cmd_collect)

    s = sub.add_parser("status", help="figures of a running or finished collection")
    s.add_argument("run_dir", nargs="?", help="run directory")
    s.add_argument("--address", help="ask the collection running in a Ray cluster instead (e.g. auto)")
    s.add_argument("--json", action="store_true")
    s.set_defaults(fn=cmd_status)

    k = sub.add_parser("scale", help="resize the rollout pool of the collection running in a Ray cluster")
    k.add_argument("--actors", type=int, required=True, help="rollout actors wanted (the autoscaler is asked for them)")
    k.add_argument("--address", default="auto", help="the cluster (default: auto, this node's cluster; or RAY_ADDRESS)")
    k.set_defaults(fn=cmd_scale)
