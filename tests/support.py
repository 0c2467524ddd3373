"""Helpers the tests share: the processes a test started (found by an environment marker, which
every child inherits even when it starts its own session), and a node's Prometheus endpoint read
exactly (sample names parsed, not searched for as substrings)."""

from __future__ import annotations

import os
import time
import urllib.request
from collections.abc import Callable

import psutil
from prometheus_client.parser import text_string_to_metric_families

RUN_MARK = "TAKEAD_TEST_RUN"  # conftest.py sets it to a fresh id: every process a test starts inherits it


def processes_with(key: str, value: str, where: Callable[[psutil.Process], bool] = lambda p: True
                   ) -> list[psutil.Process]:
    """Live processes whose environment holds ``key=value`` (this process excluded)."""
    me, found = psutil.Process().pid, []
    for p in psutil.process_iter():
        try:
            if p.pid != me and p.status() != psutil.STATUS_ZOMBIE and p.environ().get(key) == value and where(p):
                found.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            pass
    return found


def stray_processes(key: str, value: str, descendants: bool, grace: float = 15.0) -> str:
    """Kill what is left of the processes marked ``key=value`` — those descending from this process
    (``descendants``) or the orphans that do not — waiting ``grace`` seconds for them to exit first.
    Returns a description of what had to be killed ("" when nothing was left)."""
    def left() -> list[psutil.Process]:
        mine = {p.pid for p in psutil.Process().children(recursive=True)}
        return processes_with(key, value, lambda p: (p.pid in mine) == descendants)

    deadline = time.time() + grace
    while (procs := left()) and time.time() < deadline:
        time.sleep(1)
    if not procs:
        return ""
    text = describe(procs)
    alive = kill_all(procs)
    return text + (f"\n  (still alive after SIGKILL: {[p.pid for p in alive]})" if alive else "")


def describe(procs: list[psutil.Process]) -> str:
    lines = []
    for p in procs:
        try:
            lines.append(f"  pid {p.pid}: {' '.join(p.cmdline())[:160]}")
        except psutil.Error:
            pass
    return "\n".join(lines)


def kill_all(procs: list[psutil.Process], grace: float = 10.0) -> list[psutil.Process]:
    """SIGTERM, then SIGKILL after ``grace`` seconds; returns those still alive after that."""
    for p in procs:
        try:
            p.terminate()
        except psutil.NoSuchProcess:
            pass
    _, alive = psutil.wait_procs(procs, timeout=grace)
    for p in alive:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass
    return psutil.wait_procs(alive, timeout=5)[1]


def local_metrics_url() -> str:
    """The Prometheus endpoint of the tests' local Ray node (``conftest.py`` chooses its port)."""
    return f"http://{os.environ['TAKEAD_NODE_IP']}:{os.environ['TAKEAD_METRICS_PORT']}/metrics"


def exported_samples(url: str) -> dict[str, list[dict[str, str]]]:
    """Every sample name on a Prometheus endpoint with the label sets it is exported with
    (empty when the endpoint cannot be read yet)."""
    try:
        text = urllib.request.urlopen(url, timeout=5).read().decode()
    except OSError:
        return {}
    out: dict[str, list[dict[str, str]]] = {}
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            out.setdefault(s.name, []).append(s.labels)
    return out


def wait_for_metrics(url: str, names: list[str], timeout: float = 60.0) -> dict[str, list[dict[str, str]]]:
    """Poll ``url`` until every name in ``names`` is exported exactly so; on time-out, fail naming each
    missing name and the names exported in its place (those sharing its stem)."""
    deadline, exported = time.time() + timeout, {}
    while time.time() < deadline:
        exported = exported_samples(url)
        if all(n in exported for n in names):
            return exported
        time.sleep(2)
    missing = [n for n in names if n not in exported]
    lines = []
    for n in missing:
        stem = n.removesuffix("_total").removesuffix("_bucket").removesuffix("_sum").removesuffix("_count")
        near = sorted(e for e in exported if e.startswith(stem))
        lines.append(f"  expected {n}; exported instead: {near or 'nothing like it'}")
    raise AssertionError(f"{len(missing)} of {len(names)} metric names are not exported by {url}:\n"
                         + "\n".join(lines))


def scene_messages(path) -> list:
    """Every ``/takead/scene`` message of an MCAP file, decoded as Foxglove does: with the protobuf
    FileDescriptorSet the file itself carries for ``foxglove.SceneUpdate`` (read with the mcap reader)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schema = next(s for s in summary.schemas.values() if s.name == "foxglove.SceneUpdate")
        assert schema.encoding == "protobuf"
        pool = descriptor_pool.DescriptorPool()
        for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
            pool.Add(fd)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.SceneUpdate"))
        return [cls.FromString(m.data) for _, _, m in reader.iter_messages(topics=["/takead/scene"])]


def wandb_offline_history(run_dir) -> dict[str, list[dict]]:
    """Every history row W&B recorded offline under ``run_dir/wandb``, by run id, in the order
    logged (read with W&B's own record reader)."""
    import json
    from pathlib import Path

    from wandb.proto import wandb_internal_pb2
    from wandb.sdk.internal import datastore

    rows: dict[str, list[dict]] = {}
    for path in sorted(Path(run_dir, "wandb").glob("offline-run-*/run-*.wandb")):
        store = datastore.DataStore()
        store.open_for_scan(str(path))
        while (data := store.scan_data()) is not None:
            rec = wandb_internal_pb2.Record()
            rec.ParseFromString(data)
            if rec.WhichOneof("record_type") == "history":
                item = {i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in rec.history.item}
                rows.setdefault(path.stem.removeprefix("run-").removesuffix(".wandb"), []).append(item)
    return rows
