"""Earlier commits as git worktrees beside this checkout, and the check that a process run from one
imports that tree's code (through ``PYTHONPATH``) and not this checkout's editable install."""

from __future__ import annotations

import json
import re
import subprocess
import sys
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
