"""Files appear whole or not at all: every file the system writes goes through :func:`atomic_path`.
And the one name of a round's directory, in a run and in its replay store."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (``NAME.tmp``) to write to; renamed onto ``path`` when the
    block ends without error, removed when it raises."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_json(path: str | Path, doc, indent: int | None = 1) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(doc, indent=indent, default=str))


def round_name(r: int) -> str:
    """A round's directory name, in the run and in its store (``round-01``)."""
    return f"round-{r:02d}"
