"""The ``takead`` command line: one module per command group, the rich views in
:mod:`takead.app.cli.views`. The top layer (ARCHITECTURE.md): it imports everything, nothing imports it.

Bad input raises :class:`takead.errors.InputError`, printed here as one line with exit status 2;
any other exception keeps its traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
import textwrap
import warnings

from takead import __version__
from takead.app.cli import configs, data, evaluation, experiment, rounds, training
from takead.app.cli.common import Interrupted
from takead.errors import InputError, StopError, root_cause
from takead.run.roles.runtime import plain_worker_lines

GROUPS = (evaluation, training, data, rounds, experiment, configs)
# `takead --help` lists the commands by what a user does with them
COMMAND_GROUPS = {
    "run and inspect": ("run", "status", "eval", "breakdown", "triggers", "render", "scenarios", "config"),
    "data and training steps": ("demo", "pretrain", "collect", "learn", "data"),
    "cluster": ("scale",),
    "reproduce the paper": ("experiment", "report", "ablate-policy", "noise-floor"),
    "development": ("chaos",),
}


class _Help(argparse.HelpFormatter):
    """Each option's help ends with its default, where it has a meaningful one; a description or
    epilog written in lines keeps them (a list)."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if "\n" in text:
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if action.option_strings and "%(default)" not in text and d not in (None, False, [], argparse.SUPPRESS) \
                and not isinstance(action, argparse._VersionAction):
            text += " (default: %(default)s)"
        return text


class _Parser(argparse.ArgumentParser):
    """Every parser and subparser of the command line, with :class:`_Help`."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _Help)
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="takead", description="TakeAD on highway-env: imitation pre-training, takeover "
                                "collection on Ray and preference post-optimisation, closed-loop evaluation")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND",
                           help="one of the commands below (`takead COMMAND --help` says more)")
    for group in GROUPS:
        group.add_parsers(sub)
    helps = {a.dest: a.help for a in sub._choices_actions}
    listed = [c for cs in COMMAND_GROUPS.values() for c in cs]
    if sorted(listed) != sorted(helps):  # a new command must be placed in a group
        raise AssertionError(f"COMMAND_GROUPS lists {sorted(listed)}, the parsers are {sorted(helps)}")
    sub._choices_actions.clear()  # listed by group in the epilog instead
    width = max(map(len, helps)) + 4
    lines = []
    for title, commands in COMMAND_GROUPS.items():
        lines.append(f"{chr(10) if lines else ''}{title}:\n")
        for c in commands:
            text = textwrap.wrap(helps[c], 96 - width) or [""]
            lines.append(f"  {c:<{width - 2}}{text[0]}\n" + "".join(f"{' ' * width}{t}\n" for t in text[1:]))
    p.epilog = "".join(lines)
    return p


def main(argv: list[str] | None = None) -> int:
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", message=".*env.unwrapped.*")
    args = build_parser().parse_args(argv)
    plain_worker_lines()  # before any command imports Ray
    try:
        return args.fn(args)
    except InputError as exc:
        print(f"takead {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except StopError as exc:
        print(f"takead {args.command}: stopped: {root_cause(exc)}", file=sys.stderr)
        return 1
    except Interrupted as exc:  # Ctrl-C: one line saying how to go on, not a traceback
        print(f"takead {args.command}: interrupted; {exc}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print(f"takead {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader stopped reading (`takead scenarios | head -1`): not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # so the exit's flush cannot fail again
        return 0
