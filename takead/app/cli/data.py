"""``takead data inspect|check|scene|frame|export``: look into, repair, add Foxglove scenes to,
draw and export sample files."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from takead.app.cli import views
from takead.data.mcap_check import check_file, inspect
from takead.data.mcap_read import mcap_files
from takead.data.schema import DataError
from takead.errors import InputError


def _error(cmd: str, msg: str) -> None:
    print(f"takead data {cmd}: error: {msg}", file=sys.stderr)


def cmd_inspect(args: argparse.Namespace) -> int:
    """Print per-file channels, schema, time range, field statistics; 2 if a file is unreadable."""
    if not Path(args.path).exists():
        _error("inspect", f"{args.path}: no such file or directory")
        return 2
    result = inspect(args.path)  # a DataError: one line, exit 2 (the command's handler)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        out = views.stdout()
        for info in result["files"]:
            views.print_sample_file(out, info)
    return 0


def _recordings(cmd: str, path: str) -> list[Path] | int:
    """The recordings in or below ``path`` (recovered copies left out), or the exit status of an error."""
    if not Path(path).exists():
        _error(cmd, f"{path}: no such file or directory")
        return 2
    files = mcap_files(path, recursive=True)
    if not files:
        _error(cmd, f"{path}: no *.mcap files in it or below")
        return 2
    return files


def cmd_check(args: argparse.Namespace) -> int:
    """One line per file: ok / recovered N of M messages into X / failed. 0 only if all are ok."""
    files = _recordings("check", args.path)
    if isinstance(files, int):
        return files
    all_ok = True
    for f in files:
        r = check_file(f, recover=not args.no_recover)
        all_ok &= r.ok
        if r.ok:
            print(f"ok: {r.path} ({r.messages} messages)")
        elif r.recovered_path is not None:
            n, total = r.recovered_messages, r.messages
            lost = f"lost {total - n}" if total >= 0 else "how many were lost is unknown (its summary is unreadable)"
            print(f"recovered {r.path}: kept {n}{f' of {total}' if total >= 0 else ''} messages, {lost} "
                  f"→ {r.recovered_path}")
            print(f"  damage: {r.error}")
        else:
            print(f"failed: {r.error}")
            if not args.no_recover:
                print(f"  nothing in it could be kept: move {r.path} out of its directory (every reader then skips "
                      "it) or restore it from a copy")
    return 0 if all_ok else 1


def cmd_scene(args: argparse.Namespace) -> int:
    """Add scene (and scalars) channels to every recording under PATH that has none."""
    from takead.data.mcap_check import add_scenes

    files = _recordings("scene", args.path)
    if isinstance(files, int):
        return files
    for f in files:
        n = add_scenes(f)
        print(f"{f}: {f'added {n} scenes (frame ego)' if n else 'has a scene channel already, left as it is'}")
    return 0


def cmd_frame(args: argparse.Namespace) -> int:
    """Draw one frame of a recording's scene channel to a PNG."""
    from takead.data.scene_frame import draw_frame

    if not Path(args.path).is_file():
        _error("frame", f"{args.path}: no such file")
        return 2
    n = draw_frame(args.path, args.out, args.index)
    print(f"wrote {args.out} ({n} entities)")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """Export a demo directory, a run's store or rounds of it as a parquet dataset with its card, or
    as Minari datasets (one per split and scenario type)."""
    from takead.data.export import export_parquet
    from takead.data.minari_export import export_minari

    def progress(n: int, total: int, f: Path) -> None:
        print(f"  [{n}/{total}] {f}", file=sys.stderr, flush=True)

    shown = None if args.quiet else progress
    try:
        if args.format == "minari":
            report = export_minari(args.source, args.out, args.round, args.name, progress=shown)
        else:
            if args.name is not None:
                raise InputError("--name names Minari datasets (--format minari); a parquet dataset is its directory")
            report = export_parquet(args.source, args.out, args.round, progress=shown)
    except (InputError, DataError) as exc:
        _error("export", str(exc))
        return 2
    if args.format == "minari":
        for did, d in sorted(report.datasets.items()):
            print(f"{did}: {d['episodes']} episodes, {d['steps']} steps ({d['samples']} samples)")
        if report.single:
            print(f"{report.single} stretch(es) of one recorded step left out (a Minari episode needs a step)",
                  file=sys.stderr)
        if report.assumed_default:
            print(f"{len(report.assumed_default)} file(s) of format 1 record no perception config: their env spec "
                  "uses the default one (their observation shapes match it)", file=sys.stderr)
        print(f"wrote {len(report.datasets)} Minari datasets ({report.samples} samples) under {args.out}; load one with "
              f"MINARI_DATASETS_PATH={Path(args.out).resolve()} and minari.load_dataset(ID)")
        return 0
    splits = ", ".join(f"{s} {n}" for s, n in sorted(report.splits.items()))
    kinds = ", ".join(f"{k} {n}" for k, n in sorted(report.kinds.items()))
    print(f"wrote {report.samples} samples ({splits}; by kind: {kinds}) in {len(report.files)} parquet files "
          f"and the dataset card {Path(args.out) / 'README.md'}")
    return 0


def add_parsers(subparsers) -> None:
    """``data inspect PATH [--json]``, ``data check PATH [--no-recover]`` and ``data scene PATH``."""
    p = subparsers.add_parser("data", help="inspect and check/recover MCAP sample files")
    sub = p.add_subparsers(dest="data_command", title="subcommands", required=True)
    i = sub.add_parser("inspect", help="channels, schema, time range and per-field statistics")
    i.add_argument("path", help="an .mcap file or a directory of them")
    i.add_argument("--json", action="store_true", help="print JSON instead of tables")
    i.set_defaults(fn=cmd_inspect, command="data inspect")
    c = sub.add_parser("check", help="verify files; save the complete chunks of damaged ones as <stem>.recovered.mcap "
                       "(exit 1 if any file is damaged, 2 on bad input)")
    c.add_argument("path", help="an .mcap file or a directory of them")
    c.add_argument("--no-recover", action="store_true", help="only report, write no recovered file")
    c.set_defaults(fn=cmd_check, command="data check")
    sc = sub.add_parser("scene", help="add Foxglove scene (and scalars) channels to recordings made without them")
    sc.add_argument("path", help="an .mcap file or a directory of them (searched below too)")
    sc.set_defaults(fn=cmd_scene, command="data scene")
    fr = sub.add_parser("frame", help="draw one frame of a recording's scene channel (seen from above) to a PNG")
    fr.add_argument("path", help="an .mcap file with a /takead/scene channel")
    fr.add_argument("--index", type=int, default=-1, help="which scene message (negative: from the end)")
    fr.add_argument("--out", default="frame.png", help="the PNG to write")
    fr.set_defaults(fn=cmd_frame, command="data frame")
    ex = sub.add_parser("export", help="a demo directory, a run's store or rounds of it as a parquet dataset "
                        "(pandas, pyarrow, Hugging Face datasets) with a dataset card, or as Minari datasets")
    ex.add_argument("source", help="a demo directory, a run's store (RUN_DIR/store) or one round's directory")
    ex.add_argument("--out", required=True, help="the dataset directory to write (must not exist or be empty)")
    ex.add_argument("--format", choices=["parquet", "minari"], default="parquet",
                    help="parquet: one row per sample, loadable with datasets/pandas; minari: one Minari dataset per "
                         "split and scenario type, episodes = recorded stretches of a route")
    ex.add_argument("--name", default=None, help="--format minari: the datasets' name, takead/<scenario>/NAME-<split>-v0 "
                    "(default: demos, or takeover for a store)")
    ex.add_argument("--round", type=int, action="append", default=None,
                    help="only this round of a store (repeat for several; default: every round)")
    ex.add_argument("--quiet", action="store_true", help="no per-file progress on stderr")
    ex.set_defaults(fn=cmd_export)
    sub.metavar = "{" + ",".join(sub.choices) + "}"  # what a missing subcommand error names
