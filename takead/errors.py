"""The error types a user sees as one line: bad input, and work that cannot go on.

:class:`InputError` (a ``ValueError``) means the user gave something wrong — a command-line value,
a config field, a file — and its message names it. The CLI prints it as one line and exits 2.
:class:`StopError` is work that cannot go on for a reason it names: one line, exit 1. Every other
exception is a bug or a failure of the system and keeps its traceback.
"""


class InputError(ValueError):
    """Bad input, named in the message (file, field, value)."""


class StopError(RuntimeError):
    """Work that cannot go on, for a reason the message names (e.g. every rollout actor dying as it
    starts): the CLI prints it as one line with exit status 1."""
