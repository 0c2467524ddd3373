"""What every command module shares: the usage error and the repeated arguments."""

from __future__ import annotations

import os
import socket
from pathlib import Path

from takead.errors import InputError


class UsageError(InputError):
    """A bad command-line value: printed as one line, exit status 2."""


class Interrupted(Exception):
    """Ctrl-C in a resumable command; the message says how to go on (printed as one line, exit 130)."""


def output_file(flag: str, path: str | None) -> None:
    """Refuse an output file that cannot be written, before any work: a directory, or one in a
    directory that does not exist or is not writable (the results of a long run are not lost at the end)."""
    if path is None:
        return
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{flag} {path}: is a directory, not a file")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{flag} {path}: no such directory {parent}")
    if not os.access(parent, os.W_OK):
        raise UsageError(f"{flag} {path}: directory {parent} is not writable")


def free_port(flag: str, port: int, host: str = "127.0.0.1") -> None:
    """Refuse a port number out of range or one something already listens on, before any work."""
    if not 0 < port < 65536:
        raise UsageError(f"{flag} must be a port number, got {port}")
    with socket.socket() as s:
        try:
            s.bind((host, port))
        except OSError as exc:
            raise UsageError(f"{flag} {port}: {host}:{port} is taken ({exc.strerror}); choose another port") from None


def at_least_one(flag: str, value: int | None) -> None:
    if value is not None and value < 1:
        raise UsageError(f"{flag} must be >= 1, got {value}")


def add_preset_args(p, default: str = "default") -> None:
    from takead.presets import preset_names, preset_summary

    p.add_argument("--preset", default=default, help="a preset (listed below) or path/to/preset.yaml")
    width = max(map(len, preset_names()))
    p.epilog = "presets:\n" + "".join(f"  {n:<{width}}  {preset_summary(n)}\n" for n in preset_names())
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="override a preset field, e.g. --set pretrain.batch_size=64 (repeatable); "
                        "`takead config show` lists every field with its help")
