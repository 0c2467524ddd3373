"""The one error type for bad input.

:class:`InputError` (a ``ValueError``) means the user gave something wrong — a command-line value,
a config field, a file — and its message names it. The CLI prints it as one line and exits 2;
every other exception is a bug or a failure of the system and keeps its traceback.
"""


class InputError(ValueError):
    """Bad input, named in the message (file, field, value)."""
