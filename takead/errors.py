"""The error types a user sees as one line: bad input, and work that cannot go on, and the one
line that says why something died.

:class:`InputError` (a ``ValueError``) means the user gave something wrong — a command-line value,
a config field, a file — and its message names it. The CLI prints it as one line and exits 2.
:class:`StopError` is work that cannot go on for a reason it names: one line, exit 1. Every other
exception is a bug or a failure of the system and keeps its traceback.
"""


class InputError(ValueError):
    """Bad input, named in the message (file, field, value)."""


class DataError(InputError):
    """A sample, schema or file that does not match what it claims to be."""


class StopError(RuntimeError):
    """Work that cannot go on, for a reason the message names (e.g. every rollout actor dying as it
    starts): the CLI prints it as one line with exit status 1."""


def root_cause(exc: BaseException) -> BaseException:
    """The error itself where Ray wrapped it (a ``RayTaskError`` of a remote one, maybe twice:
    raised in a store call made by a rollout actor), whose text is a remote traceback."""
    while isinstance(getattr(exc, "cause", None), BaseException):
        exc = exc.cause
    return exc


def cause_line(exc: BaseException) -> str:
    """One line for why something died: the last line naming an error in the text of
    :func:`root_cause` (an actor's creation-task exception, as Ray reports it, is a traceback)."""
    exc = root_cause(exc)
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    named = [line for line in lines if ("Error" in line or "Exception" in line) and ":" in line]
    return (named or lines or [type(exc).__name__])[-1][:500]
