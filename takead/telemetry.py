"""Every Ray metric the project exports, in one place.

Components create their metrics with :func:`takead.run.roles.metrics.metric` (``ray.util.metrics``:
Ray's metrics agent on each node serves them to Prometheus). The Grafana dashboard in ``deploy/grafana/`` is checked
against this table (``tests/test_deploy.py``), and ``tests/test_telemetry.py`` checks on a live Ray
instance that every name the dashboard and ``deploy/README.md`` query is exported exactly so (the
names depend on the installed OpenTelemetry pair: install through ``deploy/constraints.txt``).

Ray prefixes every name with ``ray_`` on the Prometheus endpoint; a counter gets ``_total`` and a
histogram ``_bucket``/``_sum``/``_count`` (see :func:`prometheus_names`).
"""

from __future__ import annotations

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


def prometheus_names(spec: MetricSpec) -> tuple[str, ...]:
    """The series names Ray's exporter gives ``spec`` on the Prometheus endpoint."""
    base = "ray_" + spec.name
    if spec.kind == "counter":
        return (base + "_total",)
    if spec.kind == "histogram":
        return (base + "_bucket", base + "_sum", base + "_count")
    return (base,)
