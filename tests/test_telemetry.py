"""The metric names Ray really exports are part of the contract.

Every name the Grafana dashboard and ``deploy/README.md`` query must appear on a node's Prometheus
endpoint exactly so, with the labels the queries filter and group by. Ray's exporter is
OpenTelemetry's: with a mismatched ``opentelemetry-sdk`` / ``opentelemetry-exporter-prometheus``
pair it exports every name with a unit suffix (``ray_takead_env_steps_1_total``) and every query
of the dashboard silently finds nothing; this test then fails naming both names.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import pytest
from support import local_metrics_url, wait_for_metrics

from takead.run.roles.metrics import LiveGauges, metric
from takead.telemetry import METRICS, prometheus_names

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"


def queried_names() -> set[str]:
    """Every ``ray_…`` series name in the dashboard's queries and variables and in deploy/README.md."""
    def names(text: str) -> set[str]:
        return set(re.findall(r"\bray_takead_[a-z_]+\b", text))

    doc = json.loads((DEPLOY / "grafana" / "takead_dashboard.json").read_text())
    found = {n for p in doc["panels"] for t in p.get("targets", []) for n in names(t["expr"])}
    found |= {n for v in doc["templating"]["list"] for n in names(json.dumps(v))}
    return found | names((DEPLOY / "README.md").read_text())


def test_the_queried_names_are_the_ones_the_table_promises():
    promised = {n for spec in METRICS.values() for n in prometheus_names(spec)}
    queried = queried_names()
    assert len(queried) >= len(METRICS), "the dashboard queries every metric (tests/test_deploy.py)"
    assert queried <= promised, f"queried but not in takead/telemetry.py: {sorted(queried - promised)}"


@pytest.mark.e2e
@pytest.mark.ray
def test_every_queried_name_is_exported_exactly_so(ray_local):
    @ray_local.remote(num_cpus=0)
    class Recorder:  # a Ray actor, as the rollout actors and the learner record them
        def record_each(self) -> None:
            self.live = LiveGauges()  # Ray drops a gauge not set within two report intervals: kept set, as ours are
            for spec in METRICS.values():
                m = metric(spec.name)
                tags = {t: "contract-probe" for t in spec.tags}
                if spec.kind == "counter":
                    m.inc(1.0, tags=tags)
                elif spec.kind == "gauge":
                    self.live.set(m, 1.0, tags)
                else:
                    m.observe(0.003, tags=tags)

    # an actor, alive until the names are read back: a task's idle worker can be ended by Ray before
    # it exports what it recorded (seen once in a full suite, where the pool holds many idle workers)
    recorder = Recorder.remote()
    ray_local.get(recorder.record_each.remote())
    queried = sorted(queried_names())
    try:
        exported = wait_for_metrics(local_metrics_url(), queried, timeout=90)
    finally:
        ray_local.kill(recorder)
    by_name = {n: spec for spec in METRICS.values() for n in prometheus_names(spec)}
    for name in queried:  # the dashboard filters by SessionName and groups by the metric's tags
        probes = [labels for labels in exported[name] if set(by_name[name].tags) <= set(labels)]
        assert probes and all("SessionName" in labels for labels in probes), (name, exported[name])


def test_live_gauges_re_set_every_kept_value_until_the_process_ends():
    """Ray drops a gauge series not set within two report intervals: a state gauge is re-set."""
    class Gauge:
        def __init__(self):
            self.calls = []

        def set(self, value, tags=None):
            self.calls.append((value, tags))

    target, rate = Gauge(), Gauge()
    live = LiveGauges(refresh_s=0.01)
    live.set(target, 2)
    live.set(rate, 5.0, {"actor": "a-0"})
    live.set(rate, 7.0, {"actor": "a-1"})
    live.set(target, 3)  # replaces the kept value
    deadline = time.time() + 30
    while time.time() < deadline and len(target.calls) < 5:
        time.sleep(0.01)
    assert target.calls[:2] == [(2, None), (3, None)] and set(target.calls[2:]) == {(3, None)} and len(target.calls) >= 5
    assert all(c in [(5.0, {"actor": "a-0"}), (7.0, {"actor": "a-1"})] for c in rate.calls) and len(rate.calls) >= 4
