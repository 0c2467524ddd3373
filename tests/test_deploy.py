"""The deploy/ configs, checked statically: the cluster launcher YAML against the schema Ray ships,
the KubeRay manifests against KubeRay's CRD schemas (unknown fields refused), the Grafana dashboard
against the metrics the code really exports, the runtime envs against Ray's parser and pyproject."""

from __future__ import annotations

import copy
import gzip
import importlib.util
import json
import os
import re
import tomllib
from pathlib import Path

import jsonschema
import pytest
import ray
import yaml

from takead.telemetry import METRICS, prometheus_names

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"


def load_yaml_docs(path: Path) -> list[dict]:
    return [d for d in yaml.safe_load_all(path.read_text()) if d]


# -- the cluster launcher YAML -------------------------------------------------------------------------
def ray_schema() -> dict:
    return json.loads((Path(ray.__file__).parent / "autoscaler" / "ray-schema.json").read_text())


def check_cluster(cfg: dict) -> None:
    """Ray's schema, then what this project needs of the node types."""
    jsonschema.validate(cfg, ray_schema())
    types = cfg["available_node_types"]
    assert cfg["head_node_type"] in types, f"head_node_type {cfg['head_node_type']!r} is not a node type"
    learners = [n for n, t in types.items() if t["resources"].get("learner")]
    assert len(learners) == 1, f"exactly one node type must declare the `learner` resource, got {learners}"
    lt = types[learners[0]]  # the driver's node must always be there: the head, or one always-on worker
    always_on = learners[0] == cfg["head_node_type"] or lt["min_workers"] == lt["max_workers"] == 1
    assert lt["resources"].get("GPU", 0) >= 1 and always_on, lt
    rollout = [t for t in types.values() if t["resources"].get("rollout")]
    assert rollout and all(t["min_workers"] < t["max_workers"] for t in rollout), "rollout nodes must autoscale"
    for t in rollout:
        assert t["resources"]["rollout"] <= t["resources"]["CPU"], "each rollout actor needs a CPU too"
    assert cfg["max_workers"] >= sum(t.get("max_workers", 0) for n, t in types.items() if n != cfg["head_node_type"])
    head = " ".join(cfg["head_start_ray_commands"])
    assert "--dashboard-host=127.0.0.1" in head, "the dashboard/job API must listen on localhost"
    for cmds in (cfg["head_start_ray_commands"], cfg["worker_start_ray_commands"]):
        starts = [c for c in cmds if "ray start" in c]
        assert starts and all("RAY_AUTH_MODE=token" in c for c in starts), "token authentication on every node"


def test_cluster_yaml_is_valid_for_ray_and_places_the_project():
    cfg = yaml.safe_load((DEPLOY / "cluster.yaml").read_text())
    check_cluster(cfg)
    from ray.autoscaler._private.util import prepare_config, validate_config

    validate_config(prepare_config(cfg))  # what `ray up` does: the provider's defaults filled in, then checked


@pytest.mark.parametrize("breakage", ["unknown_key", "bad_type", "no_dashboard_guard", "no_learner"])
def test_cluster_yaml_checks_catch_breakage(breakage):
    cfg = yaml.safe_load((DEPLOY / "cluster.yaml").read_text())
    bad = copy.deepcopy(cfg)
    if breakage == "unknown_key":
        bad["max_worker"] = 3
    elif breakage == "bad_type":
        bad["available_node_types"]["rollout"]["min_workers"] = "none"
    elif breakage == "no_dashboard_guard":
        bad["head_start_ray_commands"] = [c.replace("--dashboard-host=127.0.0.1", "--dashboard-host=0.0.0.0")
                                          for c in bad["head_start_ray_commands"]]
    else:
        del bad["available_node_types"]["head"]["resources"]["learner"]
    with pytest.raises((jsonschema.ValidationError, AssertionError)):
        check_cluster(bad)


# -- KubeRay -----------------------------------------------------------------------------------------
def crd_schema(kind: str) -> dict:
    (path,) = sorted((DEPLOY / "schemas").glob(f"{kind}.v*.json.gz"))
    return json.loads(gzip.decompress(path.read_bytes()))["schema"]


def unknown_fields(doc, schema: dict, path: str = "") -> list[str]:
    """Fields the CRD does not define (the API server would prune or, with strict field validation,
    refuse them). Walks ``properties``/``items``/``additionalProperties`` alongside the document."""
    out = []
    if schema.get("x-kubernetes-preserve-unknown-fields"):
        return out
    if isinstance(doc, dict):
        props = schema.get("properties")
        extra = schema.get("additionalProperties")
        for k, v in doc.items():
            if props is not None and k in props:
                out += unknown_fields(v, props[k], f"{path}.{k}")
            elif isinstance(extra, dict):
                out += unknown_fields(v, extra, f"{path}.{k}")
            elif props is not None or extra is False:
                out.append(f"{path}.{k}")
    elif isinstance(doc, list) and isinstance(schema.get("items"), dict):
        for i, v in enumerate(doc):
            out += unknown_fields(v, schema["items"], f"{path}[{i}]")
    return out


def check_crd(doc: dict) -> None:
    schema = crd_schema(doc["kind"].lower())
    body = {k: v for k, v in doc.items() if k != "metadata"}  # metadata is ObjectMeta, checked below
    jsonschema.validate(body, schema)
    bad = unknown_fields(body, schema)
    assert not bad, f"{doc['kind']} {doc['metadata']['name']}: fields KubeRay does not define: {bad}"
    assert re.fullmatch(r"[a-z0-9]([-a-z0-9]*[a-z0-9])?", doc["metadata"]["name"]), doc["metadata"]["name"]


def _groups(cluster: dict) -> dict:
    return {g["groupName"]: g for g in cluster["spec"]["workerGroupSpecs"]}


def test_kuberay_raycluster_matches_the_crd_and_the_project():
    docs = load_yaml_docs(DEPLOY / "kuberay" / "raycluster.yaml")
    (cluster,) = [d for d in docs if d["kind"] == "RayCluster"]
    check_crd(cluster)
    spec = cluster["spec"]
    assert spec["rayVersion"] == ray.__version__, "the cluster's Ray must be the one the project pins"
    assert spec["enableInTreeAutoscaling"] and spec["authOptions"]["mode"] == "token"
    assert spec["headGroupSpec"].get("serviceType", "ClusterIP") == "ClusterIP", "never expose the head"
    assert spec["headGroupSpec"]["rayStartParams"]["num-cpus"] == "0"
    for params in [spec["headGroupSpec"]["rayStartParams"], *(g["rayStartParams"] for g in spec["workerGroupSpecs"])]:
        assert all(isinstance(v, str) for v in params.values()), f"rayStartParams values are strings: {params}"
    groups = _groups(cluster)
    learner, rollout = groups["learner"], groups["rollout"]
    res = lambda g: json.loads(json.loads(g["rayStartParams"]["resources"]))  # noqa: E731 (KubeRay quotes it)
    assert res(learner) == {"learner": 1} and learner["minReplicas"] == learner["maxReplicas"] == 1
    gpu = learner["template"]["spec"]["containers"][0]["resources"]["limits"]["nvidia.com/gpu"]
    assert int(gpu) == 1 and learner["rayStartParams"]["num-gpus"] == "1"
    assert "rollout" in res(rollout) and rollout["minReplicas"] == 0 < rollout["maxReplicas"]
    assert res(rollout)["rollout"] <= int(rollout["rayStartParams"]["num-cpus"])
    claims = {v["persistentVolumeClaim"]["claimName"] for v in learner["template"]["spec"]["volumes"]}
    (pvc,) = [d for d in docs if d["kind"] == "PersistentVolumeClaim"]
    assert pvc["metadata"]["name"] in claims, "the learner pod mounts the run-directory volume"
    for g in [spec["headGroupSpec"], *spec["workerGroupSpecs"]]:  # every pod serves metrics on `metrics`
        ports = {p["name"]: p["containerPort"] for c in g["template"]["spec"]["containers"] for p in c.get("ports", [])}
        assert str(ports["metrics"]) == g["rayStartParams"]["metrics-export-port"]


def test_kuberay_rayjob_matches_the_crd_and_runs_takead_on_the_learner_node():
    (job,) = load_yaml_docs(DEPLOY / "kuberay" / "rayjob.yaml")
    check_crd(job)
    (cluster,) = [d for d in load_yaml_docs(DEPLOY / "kuberay" / "raycluster.yaml") if d["kind"] == "RayCluster"]
    spec = job["spec"]
    assert spec["clusterSelector"]["ray.io/cluster"] == cluster["metadata"]["name"]
    assert json.loads(spec["entrypointResources"]) == {"learner": 1}
    argv = spec["entrypoint"].split()
    from takead.app.cli import build_parser

    args = build_parser().parse_args(argv[1:])  # the entrypoint is a valid takead command line
    assert argv[0] == "takead" and args.command == "run" and args.auto_resume and args.out.startswith("/data/")
    from takead.presets import load_preset

    assert load_preset(args.preset, args.set).rollout.resource in json.loads(
        json.loads(_groups(cluster)["rollout"]["rayStartParams"]["resources"]))
    yaml.safe_load(spec["runtimeEnvYAML"])


@pytest.mark.parametrize("breakage", ["typo", "wrong_type", "typo_in_pod"])
def test_kuberay_checks_catch_breakage(breakage):
    (cluster,) = [d for d in load_yaml_docs(DEPLOY / "kuberay" / "raycluster.yaml") if d["kind"] == "RayCluster"]
    bad = copy.deepcopy(cluster)
    g = bad["spec"]["workerGroupSpecs"][1]
    if breakage == "typo":
        g["maxReplica"] = g.pop("maxReplicas")
    elif breakage == "wrong_type":
        g["minReplicas"] = "zero"
    else:
        g["template"]["spec"]["containers"][0]["imagePullPolicyy"] = "Always"
    with pytest.raises((jsonschema.ValidationError, AssertionError)) as err:
        check_crd(bad)
    assert any(w in str(err.value) for w in ("maxReplica", "zero", "containers[0].imagePullPolicyy"))


# -- Grafana / Prometheus ------------------------------------------------------------------------------
def _dashboard_module():
    spec = importlib.util.spec_from_file_location("build_dashboard", DEPLOY / "grafana" / "build_dashboard.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def dashboard_queries(doc: dict) -> list[str]:
    return [t["expr"] for p in doc["panels"] for t in p.get("targets", [])]


def test_grafana_dashboard_is_the_generated_one():
    committed = json.loads((DEPLOY / "grafana" / "takead_dashboard.json").read_text())
    assert committed == _dashboard_module().dashboard(), "run python deploy/grafana/build_dashboard.py"


def test_grafana_dashboard_queries_only_exported_metrics_and_covers_them_all():
    doc = json.loads((DEPLOY / "grafana" / "takead_dashboard.json").read_text())
    series = {n: spec for spec in METRICS.values() for n in prometheus_names(spec)}
    used = set()
    for expr in dashboard_queries(doc):
        names = re.findall(r"\bray_[a-z_]+", expr)
        assert names, expr
        for n in names:
            assert n in series, f"dashboard query {expr!r} uses {n}, which the code does not export"
            used.add(series[n].name)
        labels = {lab.strip() for group in re.findall(r"by \(([^)]*)\)", expr) for lab in group.split(",")}
        allowed = {t for n in names for t in series[n].tags} | {"le"}
        assert labels <= allowed, f"{expr!r} groups by {labels - allowed}, not a tag of {names}"
    assert used == set(METRICS), f"metrics without a panel: {sorted(set(METRICS) - used)}"


def test_every_metric_the_code_creates_is_registered():
    created = set()
    for path in [*ROOT.glob("takead/**/*.py"), *ROOT.glob("actors/*.py"), *ROOT.glob("learner/*.py")]:
        text = path.read_text()
        made_here = path.relative_to(ROOT).as_posix() == "takead/run/roles/metrics.py"  # metric(): the one maker
        assert "metrics.Counter(" not in text and "metrics.Gauge(" not in text or made_here, path
        created |= set(re.findall(r'\bmetric\("([a-z_]+)"\)', text))
    assert created == set(METRICS), f"registered but never created: {set(METRICS) - created}; " \
                                    f"created but unregistered: {created - set(METRICS)}"


def test_prometheus_scrapes_rays_service_discovery_file():
    from ray._private import ray_constants

    cfg = yaml.safe_load((DEPLOY / "prometheus" / "prometheus.yml").read_text())
    (job,) = cfg["scrape_configs"]
    (files,) = [sd["files"] for sd in job["file_sd_configs"]]
    assert files == [f"/tmp/ray/{ray_constants.PROMETHEUS_SERVICE_DISCOVERY_FILE}"]


# -- runtime environments ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["runtime_env.yaml", "runtime_env.pip.yaml"])
def test_runtime_envs_parse_and_ship_the_code_without_bulk(name):
    from ray.runtime_env import RuntimeEnv

    env = yaml.safe_load((DEPLOY / name).read_text())
    RuntimeEnv(**env)  # Ray's own validation
    assert env["working_dir"] == "." and {".git", ".venv", "runs"} <= set(env["excludes"])
    if "pip" in env:
        deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
        # Ray itself and its metrics exporter come with the node (its Ray install serves the metrics)
        job_deps = [d for d in deps if not d.startswith(("ray", "opentelemetry"))]
        assert env["pip"] == job_deps, "keep in step with pyproject.toml"


def test_the_dockerfile_installs_the_packages_pyproject_declares():
    text = (DEPLOY / "Dockerfile").read_text()
    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = {"takead", *setup["package-dir"].values()}  # the package's own folder and those mapped into it
    assert {p.split(".")[0] for p in setup["packages"]} == {"takead"} and folders == {"takead", "actors", "learner"}
    for folder in folders:
        assert f"COPY --chown=ray:users {folder} /home/ray/takead/{folder}" in text, folder
    assert "pip install --no-cache-dir -c /home/ray/takead/deploy/constraints.txt" in text, "install through the lock"
    base = re.search(r"ARG BASE=rayproject/ray:([\d.]+)-py(\d+)", text)
    assert base and base.group(1) == ray.__version__ and base.group(2) == "311"
    assert os.path.exists(ROOT / "README.md")
