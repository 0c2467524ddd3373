"""``takead demo | pretrain``: expert demonstrations and imitation pre-training."""

from __future__ import annotations

import os
import time
from dataclasses import asdict, replace

from takead.app.cli import views
from takead.app.cli.common import add_preset_args


def record_demos(out: str, cfg, workers: int, quiet: bool, split: str = "train", expert=None) -> tuple[list, int]:
    """``collect_demos`` behind the demo progress bar; returns every route and the samples ``out``
    held before (it resumes)."""
    from takead.actors.demo import collect_demos
    from takead.run.roles.ray_pool import pools

    with views.demo_progress(out, cfg.samples, quiet) as bar:
        results = collect_demos(out, cfg, workers, split, expert=expert, pools=pools(workers), progress=bar)
    return results, bar.held or 0


def cmd_demo(args) -> int:
    from takead.scenarios import SCENARIOS

    t0 = time.perf_counter()
    from takead.config import DemoConfig, NoiseConfig

    cfg = DemoConfig(samples=args.samples, noise=NoiseConfig(share=args.noise_share), scene=not args.no_scene)
    results, held = record_demos(args.out, cfg, args.workers, args.quiet, args.split)
    wall = time.perf_counter() - t0
    kept = [r for r in results if r.status == "kept"]
    table, per_ability = views.demo_table(results, SCENARIOS, args.out)
    out = views.stdout()
    out.print(table)
    total = sum(r.samples for r in kept)
    new = total - held
    out.print("samples per ability: " + ", ".join(f"{a} {n}" for a, n in per_ability.items()))
    out.print(f"{total} samples in {len(kept)} shards; {new} new in {wall:.0f} s ({new / max(wall, 1e-9):.0f} samples/s "
              f"with {args.workers} worker(s))")
    errors = [r for r in results if r.status == "error"]
    if errors:
        views.console().print(f"[red]{len(errors)} route(s) failed to run; first: {errors[0].scenario} "
                              f"#{errors[0].seed}: {errors[0].detail}")
    return 0


def cmd_pretrain(args) -> int:
    from takead.policy.train import STAGES, pretrain_checkpoint
    from takead.presets import load_preset

    preset = load_preset(args.preset, args.set)
    console = views.console()
    t0 = time.perf_counter()
    if args.collect:
        record_demos(args.data, replace(preset.demos, scene=False), args.workers, args.quiet, expert=preset.expert)
    t_demo = time.perf_counter() - t0
    tb = args.tensorboard or os.path.join(args.out, "tensorboard")
    # the checkpoint names its demos relative to itself: no path of this machine in its metadata
    with views.pretrain_progress(args.quiet) as progress:
        report = pretrain_checkpoint(args.data, args.out, preset.model, preset.pretrain, asdict(preset.policy), tb,
                                     progress, log=console.print,
                                     meta={"demo_seconds": round(t_demo, 1), "data": os.path.relpath(args.data, args.out),
                                           "preset": args.preset, "overrides": list(args.set)})
    views.stdout().print(views.pretrain_table(report, STAGES))
    print(f"wrote {args.out} in {report['total_seconds']:.0f} s (demos {t_demo:.0f} s); TensorBoard logs in {tb}")
    return 0


def add_parsers(sub) -> None:
    d = sub.add_parser("demo", help="record expert demonstrations on the training routes (MCAP, resumable)")
    d.add_argument("--split", default="train", choices=["train", "test"],
                   help="val is never recorded: it stays unseen by training")
    d.add_argument("--samples", type=int, default=20000, help="stop once the directory holds this many samples")
    d.add_argument("--workers", type=int, default=2, help="parallel expert workers (Ray actors; 1 = in process)")
    d.add_argument("--out", required=True, help="directory of MCAP shards (rerun to resume)")
    d.add_argument("--no-scene", action="store_true", help="do not write the Foxglove scene channel")
    d.add_argument("--noise-share", type=float, default=0.0,
                   help="DART recovery data: share of routes driven with perturbed actions (labels stay the expert's)")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.set_defaults(fn=cmd_demo)

    pt = sub.add_parser("pretrain", help="3-stage imitation pre-training on demonstrations -> checkpoint directory")
    pt.add_argument("--data", required=True, help="directory of demonstration MCAP shards")
    pt.add_argument("--out", required=True, help="checkpoint directory to write")
    add_preset_args(pt)
    pt.add_argument("--collect", action="store_true",
                    help="first record expert demos into --data until it holds the preset's demos.samples (resumable)")
    pt.add_argument("--workers", type=int, default=2, help="demo workers for --collect")
    pt.add_argument("--tensorboard", help="TensorBoard log directory (default OUT/tensorboard)")
    pt.add_argument("--quiet", action="store_true", help="no progress bars")
    pt.set_defaults(fn=cmd_pretrain)
