"""A real multi-process Ray cluster on loopback: ``ray start --head`` (127.0.0.2, the `learner`
resource) plus a second ``ray start --address`` node (127.0.0.3, the `rollout` resource), token
authentication on, every port chosen here. ``ray job submit`` runs ``takead run --preset smoke``;
a collection is scaled 1 → 2 → 1 actors with ``takead scale`` while Prometheus-style scrapes of
Ray's service-discovery targets and ``takead status`` follow it."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
import uuid
from pathlib import Path

import pytest
from support import RUN_MARK, processes_with, stray_processes

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
pytestmark = [pytest.mark.ray, pytest.mark.e2e, pytest.mark.timeout(1500)]


def _free_port(host: str) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def _ports(host: str, names: list[str]) -> dict[str, int]:
    """Free ports on ``host``, all different: each socket stays bound until every port is chosen (one
    at a time, the kernel may hand out a port just released again: metrics_export and
    dashboard_agent_grpc once got the same one, and the node refused to start)."""
    socks = []
    try:
        for _ in names:
            socks.append(s := socket.socket())
            s.bind((host, 0))
        return {n: s.getsockname()[1] for n, s in zip(names, socks)}
    finally:
        for s in socks:
            s.close()


class LocalCluster:
    """Two Ray nodes as separate process trees; stopped by their own processes, never `ray stop`.
    Every process of the cluster (nodes, workers, job drivers in their own sessions) carries
    ``TAKEAD_TEST_CLUSTER`` in its environment, which is how :meth:`stop` finds what is left."""

    NODE_PORTS = ["metrics-export-port", "dashboard-agent-listen-port", "dashboard-agent-grpc-port",
                  "runtime-env-agent-port", "node-manager-port", "object-manager-port"]

    def __init__(self):
        self.temp = Path(tempfile.mkdtemp(prefix="takead-rt-", dir="/tmp"))  # short: unix socket paths
        self.env = {k: v for k, v in os.environ.items() if not k.startswith(("RAY_", "TAKEAD_")) or k == RUN_MARK}
        self.mark = uuid.uuid4().hex
        self.env.update(RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=uuid.uuid4().hex, RAY_USAGE_STATS_ENABLED="0",
                        PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}", PYTHONUNBUFFERED="1",
                        TAKEAD_TEST_CLUSTER=self.mark)
        self.jobs: list[str] = []  # every job submitted, stopped after each test
        self.gcs_port, self.dash_port = _free_port("127.0.0.2"), _free_port("127.0.0.1")
        self.gcs = f"127.0.0.2:{self.gcs_port}"
        self.dashboard = f"http://127.0.0.1:{self.dash_port}"
        self.procs: list[subprocess.Popen] = []
        self.logs: list[Path] = []

    def _start(self, name: str, args: list[str], host: str, worker_ports: int) -> None:
        ports = _ports(host, self.NODE_PORTS)
        cmd = [str(BIN / "ray"), "start", "--block", "--node-ip-address", host, "--disable-usage-stats",
               "--min-worker-port", str(worker_ports), "--max-worker-port", str(worker_ports + 99), *args]
        for k, v in ports.items():
            cmd += [f"--{k}", str(v)]
        log = self.temp / f"{name}.log"
        self.logs.append(log)
        self.procs.append(subprocess.Popen(cmd, stdout=open(log, "w"), stderr=subprocess.STDOUT, env=self.env,
                                           start_new_session=True, cwd=self.temp))

    def start(self) -> LocalCluster:
        lo = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
        base = max(lo - 12000, 10000) + (os.getpid() % 50) * 200  # below the kernel's ephemeral ports
        self._start("head", ["--head", "--port", str(self.gcs_port), "--dashboard-host", "127.0.0.1",
                             "--dashboard-port", str(self.dash_port), "--num-cpus", "2", "--resources",
                             '{"learner": 1}', "--temp-dir", str(self.temp / "ray"),
                             "--ray-client-server-port", str(_free_port("127.0.0.2"))], "127.0.0.2", base)
        self.wait(lambda: self.ray("status", "--address", self.gcs, check=False).returncode == 0, 60, "head up")
        self._start("worker", ["--address", self.gcs, "--num-cpus", "2", "--resources", '{"rollout": 2}'],
                    "127.0.0.3", base + 100)
        self.wait(lambda: self.nodes() == 2, 60, "second node joined")
        return self

    def nodes(self) -> int:
        out = self.ray("status", "--address", self.gcs, check=False).stdout
        active = out.split("Active:")[1].split("Pending:")[0] if "Active:" in out else ""
        return sum(line.strip().startswith("1 node_") for line in active.splitlines())

    def run(self, *args: str, check: bool = True, timeout: float = 120, env: dict | None = None
            ) -> subprocess.CompletedProcess:
        p = subprocess.run(list(args), cwd=ROOT, env={**self.env, **(env or {})}, capture_output=True, text=True,
                           timeout=timeout)
        if check and p.returncode != 0:
            raise AssertionError(f"{' '.join(args)} exited {p.returncode}:\n{p.stdout[-4000:]}\n{p.stderr[-4000:]}")
        return p

    def ray(self, *args: str, **kw) -> subprocess.CompletedProcess:
        return self.run(str(BIN / "ray"), *args, **kw)

    def takead(self, *args: str, **kw) -> subprocess.CompletedProcess:
        """A takead command joining the cluster from this machine as the head node's peer."""
        return self.run(str(BIN / "takead"), *args, env={"TAKEAD_NODE_IP": "127.0.0.2"}, **kw)

    def wait(self, cond, timeout: float, what: str, every: float = 1.0):
        deadline = time.time() + timeout
        while time.time() < deadline:
            value = cond()
            if value:
                return value
            time.sleep(every)
        what = what() if callable(what) else what
        raise AssertionError(f"timed out after {timeout:.0f} s waiting for: {what}\n" + self.tail())

    def tail(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-2000:]}" for p in self.logs if p.exists())

    def scrape(self, name: str) -> list[float]:
        """Values of one metric over every target Ray lists for Prometheus (its file_sd file)."""
        sd = json.loads((self.temp / "ray" / "prom_metrics_service_discovery.json").read_text())
        values = []
        for target in (t for group in sd for t in group["targets"]):
            try:
                text = urllib.request.urlopen(f"http://{target}/metrics", timeout=5).read().decode()
            except OSError:
                continue
            values += [float(line.rsplit(" ", 1)[1]) for line in text.splitlines()
                       if line.startswith(name + "{") or line.startswith(name + " ")]
        return values

    def stop_jobs(self) -> None:
        """`ray job stop` every job submitted that is still running (it waits for each to stop)."""
        for job in self.jobs:
            status = self.ray("job", "status", "--address", self.dashboard, job, check=False)
            if any(w in status.stdout + status.stderr for w in ("RUNNING", "PENDING")):
                self.ray("job", "stop", "--address", self.dashboard, job, check=False, timeout=120)
        self.jobs.clear()

    def stop(self) -> None:
        """Stop the nodes, then anything of the cluster still running; fail naming what was left."""
        for p in reversed(self.procs):  # worker first, then head
            p.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        for p in self.procs:  # anything left in their sessions (raylet, agents, workers)
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        left = stray_processes("TAKEAD_TEST_CLUSTER", self.mark, descendants=False, grace=10)
        left += stray_processes("TAKEAD_TEST_CLUSTER", self.mark, descendants=True, grace=0)
        shutil.rmtree(self.temp, ignore_errors=True)
        assert not left, f"processes of the test cluster outlived its nodes (now killed):\n{left}"


@pytest.fixture(scope="module")
def cluster():
    c = LocalCluster()
    try:
        yield c.start()
    finally:
        c.stop()


@pytest.fixture(autouse=True)
def stop_jobs_after_each_test(cluster):
    """A test that fails mid-way leaves no job behind to hold the next test's resources."""
    yield
    cluster.stop_jobs()


def _submit(cluster: LocalCluster, job_id: str, *entrypoint: str, wait: bool = True) -> subprocess.CompletedProcess:
    cluster.jobs.append(job_id)
    return cluster.ray("job", "submit", "--address", cluster.dashboard, "--submission-id", job_id,
                       "--runtime-env", "deploy/runtime_env.yaml", "--entrypoint-resources", '{"learner": 1}',
                       *([] if wait else ["--no-wait"]), "--", *entrypoint, timeout=1200)


def _job_status(cluster: LocalCluster, job_id: str) -> str:
    p = cluster.ray("job", "status", "--address", cluster.dashboard, job_id)
    return p.stdout + p.stderr


def _actors(cluster: LocalCluster) -> list[dict]:
    out = cluster.ray("list", "actors", "--address", cluster.dashboard, "--detail", "--format", "json",
                      "--limit", "1000").stdout
    return json.loads(out)


def _node_ips(cluster: LocalCluster) -> dict[str, str]:
    out = cluster.ray("list", "nodes", "--address", cluster.dashboard, "--format", "json").stdout
    return {n["node_id"]: n["node_ip"] for n in json.loads(out)}


def test_scale_the_rollout_pool_one_two_one_while_collecting(cluster, tiny_ckpt, tmp_path):
    out = tmp_path / "collect"
    _submit(cluster, "takead-scale", "takead", "collect", "--policy", tiny_ckpt, "--samples", "1000000",
            "--actors", "1", "--out", str(out), "--preset", "smoke", "--quiet",
            "--set", "rollout.resource=rollout", "--set", "rollout.chunk_steps=20", wait=False)

    def status() -> dict:
        p = cluster.takead("status", "--address", cluster.gcs, "--json", check=False)
        return json.loads(p.stdout)["status"] if p.returncode == 0 else {}

    def running(n: int):
        def check():
            s = status()
            live = {k: a for k, a in s.get("actors", {}).items() if a["state"] == "running"}
            metric = cluster.scrape("ray_takead_rollout_actors")
            rate = cluster.scrape("ray_takead_collect_env_steps_per_s")
            ok = (len(live) == n == s["pool"]["running"] and all(a["steps_per_s"] > 0 for a in live.values())
                  and metric and max(metric) == n and rate and max(rate) > 0)
            return (s, live) if ok else None
        return cluster.wait(check, 240, f"{n} rollout actor(s) running and reported", every=2)

    s1, live1 = running(1)
    assert set(live1) == {"actor-0"} and s1["pool"]["target"] == 1
    marked = [" ".join(p.cmdline()) for p in processes_with("TAKEAD_TEST_CLUSTER", cluster.mark)]
    assert any("takead collect" in c for c in marked) and any("ray::RolloutActor" in c for c in marked), \
        "the job's driver and the actors carry the cluster's marker (how the teardown finds what is left)"

    assert json.loads(cluster.takead("scale", "--address", cluster.gcs, "--actors", "2").stdout)["before"] == 1
    s2, live2 = running(2)
    assert set(live2) == {"actor-0", "actor-1"}
    assert s2["totals"]["env_steps_per_s"] == pytest.approx(sum(a["steps_per_s"] for a in live2.values()))
    seen = [""]

    def requested() -> bool:  # what the driver asked of the autoscaler
        seen.append(cluster.ray("status", "--address", cluster.gcs).stdout)
        return any("'CPU': 1.0" in line and "'rollout': 1" in line and line.endswith("}: 2 from request_resources()")
                   for line in seen[-1].splitlines())

    cluster.wait(requested, 60, lambda: f"2 rollout bundles requested; ray status says:\n{seen[-1]}", every=3)
    placed = {a["name"]: _node_ips(cluster)[a["node_id"]] for a in _actors(cluster)
              if a["state"] == "ALIVE" and a.get("name")}
    assert placed["takead-rollout-r1-actor-0"] == placed["takead-rollout-r1-actor-1"] == "127.0.0.3"  # rollout node
    assert placed["takead-store"] == placed["takead-control"] == "127.0.0.2"  # with the driver (learner resource)

    cluster.takead("scale", "--address", cluster.gcs, "--actors", "1")
    s3, live3 = running(1)
    assert set(live3) == {"actor-0"} and s3["actors"]["actor-1"]["state"] == "retired"
    assert s3["totals"]["env_steps_per_s"] == pytest.approx(live3["actor-0"]["steps_per_s"])
    assert s3["stored"] > 0 and s3["totals"]["env_steps"] > s2["totals"]["env_steps"]

    bad = cluster.takead("scale", "--address", cluster.gcs, "--actors", "0", check=False)
    assert bad.returncode == 2 and "--actors must be >= 1" in bad.stderr

    stop = cluster.ray("job", "stop", "--address", cluster.dashboard, "takead-scale", timeout=120)  # waits for it
    assert "Job 'takead-scale' was stopped" in stop.stdout + stop.stderr
    doc = json.loads((out / "collect-status.json").read_text())  # the driver's file, on the driver's node
    assert doc["stored"] >= s3["stored"] and (out / "store" / "index.jsonl").is_file()


SMALL = ("--set", "run.eval_routes=2", "--set", "run.rounds=1", "--set", "demos.samples=250", "--set", "run.samples=40",
         "--set", "demos.scene=false", "--set", "rollout.scene=false")


def test_ray_job_submit_runs_takead_run_smoke(cluster, tmp_path):
    out = tmp_path / "run"
    args = ("takead", "run", "--preset", "smoke", "--out", str(out), "--quiet", "--auto-resume", "--set",
            "rollout.resource=rollout", *SMALL)
    p = _submit(cluster, "takead-smoke", *args)
    assert "Job 'takead-smoke' succeeded" in p.stdout + p.stderr, p.stdout[-3000:] + p.stderr[-3000:]
    assert "Job 'takead-smoke' succeeded" in _job_status(cluster, "takead-smoke")
    logs = cluster.ray("job", "logs", "--address", cluster.dashboard, "takead-smoke").stdout
    for line in ("pretrain", "r1/collect", "r1/learn", "round 1: DS", "wrote"):
        assert line in logs, f"{line!r} not in the job's logs:\n{logs[-3000:]}"
    rounds = json.loads((out / "summary.json").read_text())
    assert [r["round"] for r in rounds] == [0, 1] and all(0 <= r["ds"] <= 100 for r in rounds)
    assert (out / "round-01" / "model.safetensors").is_file() and (out / "rounds.png").is_file()
    placed = {}
    nodes = _node_ips(cluster)
    for a in _actors(cluster):
        if a.get("name", "").startswith("takead-rollout-r1") or a["class_name"] in ("LearnerActor", "StoreActor"):
            placed.setdefault(a["class_name"], set()).add(nodes[a["node_id"]])
    assert placed["RolloutActor"] == {"127.0.0.3"}, placed  # rollout actors only where `rollout` is
    assert placed["LearnerActor"] == placed["StoreActor"] == {"127.0.0.2"}, placed  # with the driver
    tasks = json.loads(cluster.ray("list", "tasks", "--address", cluster.dashboard, "--detail", "--format", "json",
                                   "--limit", "10000").stdout)
    assert {nodes[t["node_id"]] for t in tasks if t["name"] == "pretrain"} == {"127.0.0.2"}  # pre-training too
    # a retried job with the same command continues the finished run instead of starting over
    again = _submit(cluster, "takead-smoke-retry", *args)
    assert "done before, skipped" in again.stdout + again.stderr
    assert json.loads((out / "summary.json").read_text()) == rounds
