"""A pytest plugin: the CPU seconds each test costs, processes it starts included — what decides which
tests the inner loop (``pytest -m "not e2e"``) leaves to CI (pyproject.toml's ``e2e`` marker).

    python -m pytest -m "not e2e" -n 0 -p benchmarks.per_test_cpu   # writes per-test-cpu.jsonl

Per test and phase (``setup``: its fixtures, the module-scoped ones on the first test that asks for
them; ``call``; ``teardown``): the CPU that this process and every process carrying this session's run
mark (``TAKEAD_TEST_RUN``, which tests/conftest.py sets: Ray's daemons and workers, subprocesses) used
meanwhile — user + sys with reaped children: the growth of each process seen at both readings, all
of each one that started between them, less the share already counted of one that ended and was
reaped by a marked parent. What an unmarked process reaps (an orphan re-parented to init) is missed,
so a figure is a floor. ``-n 0``: one process, one Ray
instance, so each test's figure is its own. ``PER_TEST_CPU_OUT`` names the output file (rewritten
each session).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

TICKS = os.sysconf("SC_CLK_TCK")


def _mark() -> str:
    try:
        from support import RUN_MARK  # tests/support.py: every process a test starts inherits it
    except ImportError:
        return ""
    return os.environ.get(RUN_MARK, "")


def marked_processes(mark: str) -> dict[tuple[int, int], tuple[int, int]]:
    """``{(pid, start tick): (CPU ticks with reaped children, parent pid)}`` of this process and every
    live process whose environment holds ``mark`` (none but this one when ``mark`` is empty)."""
    me, out = os.getpid(), {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            if int(d.name) != me and not (mark and mark.encode() in (d / "environ").read_bytes()):
                continue
            stat = (d / "stat").read_text()
            fields = stat[stat.rindex(")") + 2:].split()
            out[(int(d.name), int(fields[19]))] = (sum(int(x) for x in fields[11:15]), int(fields[1]))
        except (OSError, ValueError, IndexError):  # ended meanwhile, or not ours to read
            continue
    return out


def grown(before: dict, after: dict) -> float:
    """CPU seconds between two readings: each live process's growth (a new one: all of it), less what
    a process that ended had used by the first reading when a marked parent reaped it (its whole time
    then reappears in the parent's reaped-children time)."""
    parents = {pid for pid, _ in after}
    ticks = sum(t - before.get(k, (0, 0))[0] for k, (t, _) in after.items())
    ticks -= sum(t for k, (t, ppid) in before.items() if k not in after and ppid in parents)
    return max(ticks, 0) / TICKS


def pytest_sessionstart(session):
    Path(os.environ.get("PER_TEST_CPU_OUT", "per-test-cpu.jsonl")).write_text("")


_PHASES = pytest.StashKey[dict]()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    phases = item.stash[_PHASES] = {}
    yield
    with Path(os.environ.get("PER_TEST_CPU_OUT", "per-test-cpu.jsonl")).open("a") as f:
        f.write(json.dumps({"test": item.nodeid, **phases, "cpu_s": round(sum(phases.values()), 2)}) + "\n")


def _phase(name: str):
    @pytest.hookimpl(hookwrapper=True)
    def hook(item):
        before = marked_processes(_mark())
        yield
        item.stash[_PHASES][name] = round(grown(before, marked_processes(_mark())), 2)
    return hook


pytest_runtest_setup = _phase("setup")
pytest_runtest_call = _phase("call")
pytest_runtest_teardown = _phase("teardown")
