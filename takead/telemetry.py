"""Every Ray metric the project exports, in one place.

Components create their metrics with :func:`metric` (``ray.util.metrics``: Ray's metrics agent on
each node serves them to Prometheus). The Grafana dashboard in ``deploy/grafana/`` is checked
against this table (``tests/test_deploy.py``), and ``tests/test_telemetry.py`` checks on a live Ray
instance that every name the dashboard and ``deploy/README.md`` query is exported exactly so (the
names depend on the installed OpenTelemetry pair: install through ``deploy/constraints.txt``).

Ray prefixes every name with ``ray_`` on the Prometheus endpoint; a counter gets ``_total`` and a
histogram ``_bucket``/``_sum``/``_count`` (see :func:`prometheus_names`).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass


@dataclass(frozen=True)
class MetricSpec:
    name: str
    kind: str  # counter | gauge | histogram
    help: str
    tags: tuple[str, ...] = ()
    boundaries: tuple[float, ...] = ()


_LATENCY = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)

METRICS: dict[str, MetricSpec] = {m.name: m for m in (
    # rollout actors (takead/run/roles/rollout_actor.py: RolloutActor)
    MetricSpec("takead_env_steps", "counter", "env steps driven", ("actor",)),
    MetricSpec("takead_episodes", "counter", "episodes finished", ("actor",)),
    MetricSpec("takead_takeovers", "counter", "takeovers started", ("actor", "trigger")),
    MetricSpec("takead_env_steps_per_s", "gauge", "env steps per second of one actor (last chunk)", ("actor",)),
    MetricSpec("takead_inflight_segments", "gauge", "segments awaiting the store's acknowledgement", ("actor",)),
    MetricSpec("takead_policy_version", "gauge", "policy version an actor drives", ("actor",)),
    # the replay store (StoreActor)
    MetricSpec("takead_segments_stored", "counter", "takeover segments stored", ("trigger",)),
    MetricSpec("takead_samples_stored", "counter", "takeover samples stored", ("trigger",)),
    MetricSpec("takead_segments_discarded", "counter", "segments discarded", ("reason",)),
    MetricSpec("takead_store_write_seconds", "histogram", "store write latency per segment", (), _LATENCY),
    MetricSpec("takead_policy_version_lag", "gauge", "latest policy version minus the stored data's", ("actor",)),
    # the rollout pool (PoolControl)
    MetricSpec("takead_rollout_actors", "gauge", "rollout actors running"),
    MetricSpec("takead_rollout_target", "gauge", "rollout actors asked for (takead scale)"),
    MetricSpec("takead_collect_env_steps_per_s", "gauge", "env steps per second of the whole pool"),
    MetricSpec("takead_collect_samples_per_s", "gauge", "takeover samples stored per second this round"),
    MetricSpec("takead_collect_round", "gauge", "round being collected"),
    # the learner (LearnerActor)
    MetricSpec("takead_learner_loss", "gauge", "learner loss (running, per logged step)", ("stage",)),
    MetricSpec("takead_learner_samples_per_s", "gauge", "learner training samples per second", ("stage",)),
    MetricSpec("takead_learner_version_lag", "gauge", "policy version minus the trained samples' (mean)", ("stage",)),
    MetricSpec("takead_learner_version", "gauge", "latest published policy version"),
)}


def metric(name: str):
    """The ``ray.util.metrics`` object for ``name`` (which must be in :data:`METRICS`)."""
    from ray.util import metrics  # lazy: the metric names are read without Ray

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


def prometheus_names(spec: MetricSpec) -> tuple[str, ...]:
    """The series names Ray's exporter gives ``spec`` on the Prometheus endpoint."""
    base = "ray_" + spec.name
    if spec.kind == "counter":
        return (base + "_total",)
    if spec.kind == "histogram":
        return (base + "_bucket", base + "_sum", base + "_count")
    return (base,)
