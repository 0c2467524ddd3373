"""CPU time of a process tree that the kernel's own accounting loses: a sampler of ``/proc``.

A parent's ``RUSAGE_CHILDREN`` holds a child's CPU only once the parent *waits* for it. A parent that
ignores ``SIGCHLD`` (Ray's raylet, for every worker and actor it starts) has its children reaped by
the kernel with nothing added anywhere: their CPU is gone when they exit. :class:`CPUSampler` reads,
every ``interval`` seconds, user + sys of every process whose environment holds a mark (every
descendant of a process started with it inherits it), and keeps each one's last reading, so:

* :meth:`CPUSampler.seen` — the CPU of every marked process seen, each up to its last reading (a
  process that lived less than ``interval`` may be missed; each misses its last ``interval``);
* :meth:`CPUSampler.lost` — the part of that which no ``RUSAGE_CHILDREN`` will ever hold: processes
  gone whose parent ignored ``SIGCHLD`` when last read.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

TICKS = os.sysconf("SC_CLK_TCK")
SIGCHLD_BIT = 1 << (17 - 1)  # SigIgn's bit for SIGCHLD (17 on Linux)


def _ignores_sigchld(pid: int) -> bool:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigIgn:"):
                return bool(int(line.split()[1], 16) & SIGCHLD_BIT)
    except (OSError, ValueError):
        pass
    return False


class CPUSampler:
    """Samples the processes carrying ``mark`` in their environment (and those in ``pids``)."""

    def __init__(self, mark: str, pids: tuple[int, ...] = (), interval: float = 0.1):
        self.mark, self.pids, self.interval = mark.encode(), set(pids), interval
        self._marked: dict[tuple[int, int], bool] = {}  # (pid, start tick) -> carries the mark
        self._last: dict[tuple[int, int], int] = {}  # marked process -> its last user + sys ticks
        self._orphaned: dict[tuple[int, int], bool] = {}  # -> its parent ignored SIGCHLD when last read
        self._lock, self._sampling = threading.Lock(), threading.Lock()
        self._stop, self._thread, self._gone = threading.Event(), None, set()

    def sample(self) -> None:
        """Read every marked process once (the sampling thread and a caller may both ask)."""
        with self._sampling:
            self._sample()

    def _sample(self) -> None:
        live = set()
        for d in Path("/proc").iterdir():
            if not d.name.isdigit():
                continue
            try:
                stat = (d / "stat").read_text()
                f = stat[stat.rindex(")") + 2:].split()
                key = (int(d.name), int(f[19]))
                if key not in self._marked:
                    self._marked[key] = int(d.name) in self.pids or bool(self.mark) and \
                        self.mark in (d / "environ").read_bytes()
                if self._marked[key]:
                    live.add(key)
                    with self._lock:
                        self._last[key] = int(f[11]) + int(f[12])  # utime + stime
                        self._orphaned[key] = _ignores_sigchld(int(f[1]))
            except (OSError, ValueError, IndexError):  # ended meanwhile, or not ours to read
                continue
        with self._lock:
            self._gone = set(self._last) - live

    def seen(self) -> float:
        with self._lock:
            return sum(self._last.values()) / TICKS

    def lost(self) -> float:
        with self._lock:
            return sum(self._last[k] for k in self._gone if self._orphaned.get(k)) / TICKS

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            self.sample()

    def __enter__(self) -> CPUSampler:
        self.sample()
        self._thread = threading.Thread(target=self._run, name="cpu-sampler", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self.sample()
