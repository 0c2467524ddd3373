"""Write ``takead_dashboard.json``, the Grafana dashboard of the project's Ray metrics.

    python deploy/grafana/build_dashboard.py      # rewrites deploy/grafana/takead_dashboard.json

Every query uses the names of :mod:`takead.telemetry` as Ray exports them (``tests/test_deploy.py``
checks both ways: every query's metric is exported, every exported metric has a panel). Ray's own
dashboards filter by the ``SessionName`` label; so does this one.
"""

from __future__ import annotations

import json
from pathlib import Path

S = '{SessionName=~"$SessionName"}'

# (title, unit, [(legend, PromQL)], width)
PANELS = [
    ("Rollout pool: actors running / asked for", "short",
     [("running", f"max(ray_takead_rollout_actors{S})"), ("target", f"max(ray_takead_rollout_target{S})")], 8),
    ("Collection throughput (whole pool)", "short",
     [("env steps/s", f"max(ray_takead_collect_env_steps_per_s{S})"),
      ("stored samples/s", f"max(ray_takead_collect_samples_per_s{S})")], 8),
    ("Round being collected", "short", [("round", f"max(ray_takead_collect_round{S})")], 8),
    ("Env steps/s per actor", "short",
     [("{{actor}}", f"sum by (actor) (rate(ray_takead_env_steps_total{S}[1m]))")], 12),
    ("Env steps/s per actor (actor's own gauge)", "short",
     [("{{actor}}", f"max by (actor) (ray_takead_env_steps_per_s{S})")], 12),
    ("Takeovers per minute by trigger", "short",
     [("{{trigger}}", f"60 * sum by (trigger) (rate(ray_takead_takeovers_total{S}[5m]))")], 8),
    ("Episodes per minute", "short", [("episodes", f"60 * sum(rate(ray_takead_episodes_total{S}[5m]))")], 8),
    ("Takeover samples stored (total) by trigger", "short",
     [("{{trigger}}", f"sum by (trigger) (ray_takead_samples_stored_total{S})")], 8),
    ("Segments stored / discarded per minute", "short",
     [("stored {{trigger}}", f"60 * sum by (trigger) (rate(ray_takead_segments_stored_total{S}[5m]))"),
      ("discarded {{reason}}", f"60 * sum by (reason) (rate(ray_takead_segments_discarded_total{S}[5m]))")], 12),
    ("Store write latency per segment", "s",
     [("p50", f"histogram_quantile(0.5, sum by (le) (rate(ray_takead_store_write_seconds_bucket{S}[5m])))"),
      ("p99", f"histogram_quantile(0.99, sum by (le) (rate(ray_takead_store_write_seconds_bucket{S}[5m])))"),
      ("mean", f"sum(rate(ray_takead_store_write_seconds_sum{S}[5m])) / "
               f"sum(rate(ray_takead_store_write_seconds_count{S}[5m]))")], 12),
    ("Queue depth: segments awaiting the store", "short",
     [("{{actor}}", f"max by (actor) (ray_takead_inflight_segments{S})")], 8),
    ("Policy version lag", "short",
     [("data of {{actor}}", f"max by (actor) (ray_takead_policy_version_lag{S})"),
      ("learner, {{stage}}", f"max by (stage) (ray_takead_learner_version_lag{S})")], 8),
    ("Policy versions", "short",
     [("published", f"max(ray_takead_learner_version{S})"),
      ("driving {{actor}}", f"max by (actor) (ray_takead_policy_version{S})")], 8),
    ("Learner loss", "short", [("{{stage}}", f"max by (stage) (ray_takead_learner_loss{S})")], 12),
    ("Learner samples/s", "short", [("{{stage}}", f"max by (stage) (ray_takead_learner_samples_per_s{S})")], 12),
]


def panel(i: int, title: str, unit: str, targets: list[tuple[str, str]], x: int, y: int, w: int) -> dict:
    return {
        "id": i + 1, "type": "timeseries", "title": title, "datasource": "${datasource}",
        "gridPos": {"h": 8, "w": w, "x": x, "y": y},
        "fieldConfig": {"defaults": {"unit": unit}, "overrides": []},
        "options": {"legend": {"displayMode": "list", "placement": "bottom"}, "tooltip": {"mode": "multi"}},
        "targets": [{"expr": expr, "legendFormat": legend, "refId": chr(ord("A") + k), "datasource": "${datasource}"}
                    for k, (legend, expr) in enumerate(targets)],
    }


def dashboard() -> dict:
    panels, x, y = [], 0, 0
    for i, (title, unit, targets, w) in enumerate(PANELS):
        if x + w > 24:
            x, y = 0, y + 8
        panels.append(panel(i, title, unit, targets, x, y, w))
        x += w
    return {
        "title": "TakeAD: takeover collection and learner", "uid": "takead", "tags": ["takead", "ray"],
        "editable": True, "schemaVersion": 39, "version": 1, "refresh": "10s",
        "time": {"from": "now-30m", "to": "now"}, "timezone": "", "panels": panels,
        "templating": {"list": [
            {"name": "datasource", "type": "datasource", "query": "prometheus", "hide": 0, "current": {}},
            {"name": "SessionName", "type": "query", "datasource": "${datasource}", "includeAll": True,
             "allValue": ".+", "multi": False, "refresh": 2, "current": {},
             "definition": "label_values(ray_takead_rollout_target, SessionName)",
             "query": {"query": "label_values(ray_takead_rollout_target, SessionName)", "refId": "SessionName"}},
        ]},
        "annotations": {"list": []},
    }


OUT = Path(__file__).with_name("takead_dashboard.json")

if __name__ == "__main__":
    OUT.write_text(json.dumps(dashboard(), indent=1) + "\n")
    print(f"wrote {OUT} ({len(PANELS)} panels)")
