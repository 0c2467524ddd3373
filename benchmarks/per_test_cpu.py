"""A pytest plugin: the CPU seconds each test costs, processes it starts included — what decides which
tests the inner loop (``pytest -m "not e2e"``) leaves to CI (pyproject.toml's ``e2e`` marker).

    python -m pytest -m "not e2e" -n 0 -p benchmarks.per_test_cpu   # writes per-test-cpu.jsonl

Per test (setup, call and teardown): the growth of user + sys time, reaped children's included, summed
over this process and every live process that carries this session's run mark (``TAKEAD_TEST_RUN``,
which tests/conftest.py sets: Ray's daemons and workers, subprocesses). A process that ends and is reaped outside the marked ones
takes its time with it, so a figure is a floor. ``-n 0``: one process, one Ray instance, so each
test's figure is its own. ``PER_TEST_CPU_OUT`` names the output file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

TICKS = os.sysconf("SC_CLK_TCK")
RUN_MARK = "TAKEAD_TEST_RUN"  # tests/support.py's: every process a test starts inherits it


def marked_cpu_seconds(mark: str) -> float:
    """User + sys (with reaped children) of this process and every live process whose environment
    holds ``mark``."""
    me, ticks = os.getpid(), 0
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            if int(d.name) != me and mark.encode() not in (d / "environ").read_bytes():
                continue
            stat = (d / "stat").read_text()
            ticks += sum(int(x) for x in stat[stat.rindex(")") + 2:].split()[11:15])  # utime stime cutime cstime
        except (OSError, ValueError):  # ended meanwhile, or not ours to read
            continue
    return ticks / TICKS


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    mark = os.environ.get(RUN_MARK) or f"{RUN_MARK}=unset-{os.getpid()}"  # unset: this process alone
    before = marked_cpu_seconds(mark)
    yield
    out = Path(os.environ.get("PER_TEST_CPU_OUT", "per-test-cpu.jsonl"))
    with out.open("a") as f:
        f.write(json.dumps({"test": item.nodeid, "cpu_s": round(marked_cpu_seconds(mark) - before, 2)}) + "\n")
