"""The ``takead`` command line: one module per command group, the rich views in
:mod:`takead.cli.views`. The top layer (ARCHITECTURE.md): it imports everything, nothing imports it.

Bad input raises :class:`takead.errors.InputError`, printed here as one line with exit status 2;
any other exception keeps its traceback.
"""

from __future__ import annotations

import argparse
import sys
import warnings

from takead import __version__
from takead.cli import configs, data, evaluation, experiment, rounds, training
from takead.errors import InputError

GROUPS = (evaluation, training, data, rounds, experiment, configs)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="takead", description="TakeAD on highway-env: imitation pre-training, takeover "
                                "collection on Ray and preference post-optimisation, closed-loop evaluation")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for group in GROUPS:
        group.add_parsers(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", message=".*env.unwrapped.*")
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except InputError as exc:
        print(f"takead {args.command}: error: {exc}", file=sys.stderr)
        return 2
