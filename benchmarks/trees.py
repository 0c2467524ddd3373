"""Earlier commits as git worktrees beside this checkout, and the check that a process run from one
imports that tree's code (through ``PYTHONPATH``) and not this checkout's editable install."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from benchmarks.common import ROOT


def has_commit(rev: str) -> bool:
    """Whether this checkout has ``rev`` (a shallow clone may not)."""
    return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
                          capture_output=True).returncode == 0


def worktree(rev: str, where: Path) -> Path:
    """A detached git worktree of ``rev`` at ``where`` (removed by :func:`drop_worktree`)."""
    done = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(where), rev],
                          capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"git worktree add {where} {rev}: {done.stderr.strip()}")
    return where


def drop_worktree(where: Path) -> None:
    subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(where)], capture_output=True)


@contextmanager
def scratch_with_worktree(rev: str, keep: str | None, prefix: str) -> Iterator[tuple[Path, Path]]:
    """A scratch directory (``keep`` if given: absent or empty, else refused) and a worktree of ``rev``
    in it (``old-tree``); the worktree is removed after, the directory too unless kept."""
    if keep and Path(keep).exists() and any(Path(keep).iterdir()):
        raise RuntimeError(f"--keep {keep}: exists and is not empty (choose another directory)")
    tmp = Path(keep) if keep else Path(tempfile.mkdtemp(prefix=prefix))
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        yield tmp, worktree(rev, tmp / "old-tree")
    finally:
        drop_worktree(tmp / "old-tree")
        if not keep:
            shutil.rmtree(tmp, ignore_errors=True)


def interleaved(old, new, repeats: int) -> Iterator[tuple[int, str, object]]:
    """(repeat, "old" or "new", tree) in the order a run measures them: which goes first alternates by
    repeat, so a machine that slows down mid-run slows both."""
    for rep in range(repeats):
        for name, tree in ((("old", old), ("new", new)) if rep % 2 == 0 else (("new", new), ("old", old))):
            print(f"  repeat {rep + 1}/{repeats}: {tree.label} …", flush=True)
            yield rep, name, tree


IMPORTS = ("takead", "takead.learner", "takead.actors", "learner", "actors")
"""The packages a tree's code may import: each one it does import must come from that tree (the old
layout has top-level ``learner``/``actors``; the new one installs them as ``takead.*``)."""


def imported(root: Path) -> list[str]:
    """The names of :data:`IMPORTS` that some Python file of the tree imports."""
    names = "|".join(re.escape(n) for n in sorted(IMPORTS, key=len, reverse=True))  # the longest first
    pattern = re.compile(r"^\s*(?:from|import)\s+(" + names + r")\b", re.M)
    found = set()
    for d in ("takead", "actors", "learner", "tests", "benchmarks"):
        for f in (root / d).rglob("*.py"):
            found.update(pattern.findall(f.read_text(errors="replace")))
    return [n for n in IMPORTS if n in found]


def check_imports(label: str, root: Path, env: dict) -> None:
    """Refuse a tree whose code would import another tree's (e.g. this checkout's editable install)."""
    probe = ("import importlib.util, json\n"
             f"names = {['takead', *imported(root)]!r}\n"
             "out = {}\n"
             "for n in names:\n"
             "    try:\n"
             "        spec = importlib.util.find_spec(n)\n"
             "    except ModuleNotFoundError:\n"
             "        spec = None\n"
             "    out[n] = spec.origin if spec else None\n"
             "print(json.dumps(out))\n")
    done = subprocess.run([sys.executable, "-c", probe], cwd=root, env=env, capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"{label}: cannot import its packages: {done.stderr.strip()[-500:]}")
    found = json.loads(done.stdout)
    if found["takead"] is None:
        raise RuntimeError(f"{label}: no takead package under {root}")
    elsewhere = {n: p for n, p in found.items() if p and not Path(p).resolve().is_relative_to(root.resolve())}
    if elsewhere:
        raise RuntimeError(f"{label}: would import {elsewhere} from outside {root}")
