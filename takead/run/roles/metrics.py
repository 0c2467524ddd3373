"""The project's metrics as ``ray.util.metrics`` objects (their names and help: :data:`takead.telemetry.METRICS`),
and gauges that stay exported while their process lives."""

from __future__ import annotations

import threading
import time

from ray.util import metrics

from takead.telemetry import METRICS


def metric(name: str):
    """The ``ray.util.metrics`` object for ``name`` (which must be in :data:`METRICS`)."""
    spec = METRICS[name]
    if spec.kind == "counter":
        return metrics.Counter(name, spec.help, tag_keys=spec.tags)
    if spec.kind == "gauge":
        return metrics.Gauge(name, spec.help, tag_keys=spec.tags)
    return metrics.Histogram(name, spec.help, boundaries=list(spec.boundaries), tag_keys=spec.tags)


class LiveGauges:
    """Gauges that stay exported while their process lives.

    Ray's metrics agent drops a gauge series that was not set within two report intervals (2 s at
    the tests' 1 s interval; measured: a gauge set once is gone from the export a second later).
    A gauge that describes state (the pool's target, the policy version an actor drives) would
    vanish between two chunks and after a round. :meth:`set` sets the gauge and keeps its value; a
    daemon thread re-sets every kept value each ``refresh_s``.
    """

    def __init__(self, refresh_s: float = 1.0):
        self.refresh_s = refresh_s
        self._values: dict[tuple, tuple] = {}  # (id(gauge), tags) -> (gauge, value, tags)
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def set(self, gauge, value: float, tags: dict[str, str] | None = None) -> None:
        key = (id(gauge), tuple(sorted((tags or {}).items())))
        with self._lock:
            self._values[key] = (gauge, value, tags)
            if self._thread is None:
                self._thread = threading.Thread(target=self._refresh, name="takead-live-gauges", daemon=True)
                self._thread.start()
        gauge.set(value, tags)

    def _refresh(self) -> None:
        while True:
            time.sleep(self.refresh_s)
            with self._lock:
                values = list(self._values.values())
            for gauge, value, tags in values:
                gauge.set(value, tags)
