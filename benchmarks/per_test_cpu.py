"""A pytest plugin: the CPU seconds each test costs, processes it starts included — what decides which
tests the inner loop (``pytest -m "not e2e"``) leaves to CI (pyproject.toml's ``e2e`` marker).

    python -m pytest -m "not e2e" -n 0 -p benchmarks.per_test_cpu   # writes per-test-cpu.jsonl

Per test and phase (``setup``: its fixtures, the module-scoped ones on the first test that asks for
them; ``call``; ``teardown``): user + sys time of this process and of every process carrying this
session's run mark (``TAKEAD_TEST_RUN``, which tests/conftest.py sets: Ray's daemons, workers and
actors, subprocesses), sampled (:class:`benchmarks.cpu_sampler.CPUSampler`), so the CPU of Ray's
workers counts although nothing reaps it. A process that lives less than the sampling interval may be
missed; the sampling thread's own CPU is charged to the test it runs beside. ``-n 0``: one process,
one Ray instance, so each test's figure is its own. ``PER_TEST_CPU_OUT`` names the output file
(rewritten each session).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from benchmarks.cpu_sampler import CPUSampler

_PHASES = pytest.StashKey[dict]()
_SAMPLER: list[CPUSampler] = []


def _out() -> Path:
    return Path(os.environ.get("PER_TEST_CPU_OUT", "per-test-cpu.jsonl"))


def pytest_sessionstart(session):
    try:
        from support import RUN_MARK  # tests/support.py: every process a test starts inherits it
        mark = os.environ.get(RUN_MARK, "")
    except ImportError:  # another project's tests: this process alone
        mark = ""
    _out().write_text("")
    _SAMPLER.append(CPUSampler(mark, (os.getpid(),)).__enter__())


def pytest_sessionfinish(session):
    if _SAMPLER:
        _SAMPLER.pop().__exit__(None, None, None)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    phases = item.stash[_PHASES] = {}
    yield
    with _out().open("a") as f:
        f.write(json.dumps({"test": item.nodeid, **phases, "cpu_s": round(sum(phases.values()), 2)}) + "\n")


def _phase(name: str):
    @pytest.hookimpl(hookwrapper=True)
    def hook(item):
        sampler = _SAMPLER[0]
        sampler.sample()
        before = sampler.seen()
        yield
        sampler.sample()
        item.stash[_PHASES][name] = round(sampler.seen() - before, 2)
    return hook


pytest_runtest_setup = _phase("setup")
pytest_runtest_call = _phase("call")
pytest_runtest_teardown = _phase("teardown")
