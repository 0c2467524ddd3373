"""Shared fixtures. Every Ray instance a test starts stays on loopback addresses."""

import os
import signal
import uuid
import warnings

import pytest
from support import RUN_MARK, stray_processes

pytest_plugins = ["pytester"]  # (test_benchmarks runs a plugin on a pytest of its own)

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
# Ray exports its metrics every 10 s by default; the tests that read them back wait for that
os.environ.setdefault("RAY_metrics_report_interval_ms", "1000")
os.environ.setdefault("TAKEAD_NODE_IP", "127.0.0.2")
os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # "dummy" renders black frames
# One torch/OpenMP thread per test process (and the processes it starts): xdist already runs one
# worker per core, and a second thread per worker oversubscribes the cores, where OpenMP's waiting
# threads spin (test_learner.py: 34.9 s of CPU with the default 2 threads, 13.3 s with 1, under load).
# A test that needs more threads sets them itself.
os.environ.setdefault("OMP_NUM_THREADS", "1")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


if os.environ.get("PYTEST_XDIST_WORKER"):  # each xdist worker has its own Ray instance, so its own port
    os.environ["TAKEAD_METRICS_PORT"] = str(_free_port())
else:
    os.environ.setdefault("TAKEAD_METRICS_PORT", str(_free_port()))
os.environ[RUN_MARK] = uuid.uuid4().hex
warnings.filterwarnings("ignore", category=DeprecationWarning)


def _terminated(signum, frame):
    raise KeyboardInterrupt(f"pytest got signal {signum}")


# A run ended by SIGTERM (a CI time-out, `kill`) still runs its fixtures' teardowns, which stop the
# Ray nodes and jobs the tests started (they live in sessions of their own and would outlive it).
signal.signal(signal.SIGTERM, _terminated)


def pytest_collection_modifyitems(config, items):
    """The end-to-end files first, wholly end-to-end ones (the longest) before the others: each
    such file is one worker's long job (``--dist loadfile``), so they start together on different
    workers and the short files fill in around them (xdist's own reordering is turned off)."""
    def weight(item) -> int:
        if item.getparent(pytest.Module).get_closest_marker("e2e"):
            return 0
        return 1 if item.get_closest_marker("e2e") else 2

    items.sort(key=weight)  # a stable sort: each file's own order is kept


@pytest.fixture(scope="module", autouse=True)
def no_process_outlives_its_module():
    """After each module: nothing a test started runs on detached from this process (a Ray node or
    job left by a `takead` subprocess or a cluster test). The session's own Ray instance is checked
    when it stops."""
    yield
    left = stray_processes(RUN_MARK, os.environ[RUN_MARK], descendants=False)
    assert not left, f"processes started by this module's tests outlived it (now killed):\n{left}"


@pytest.fixture(scope="session")
def ray_local():
    """One local Ray instance for the session, bound to 127.0.0.2, no dashboard."""
    import ray

    from takead.run.roles.runtime import init_ray

    init_ray(num_cpus=2)
    assert ray.util.get_node_ip_address().startswith("127."), "Ray must stay on loopback in tests"
    yield ray
    ray.shutdown()
    left = stray_processes(RUN_MARK, os.environ[RUN_MARK], descendants=True)
    assert not left, f"processes of the local Ray instance outlived ray.shutdown() (now killed):\n{left}"


@pytest.fixture(scope="session")
def tiny_ckpt(tmp_path_factory):
    """An untrained small checkpoint (a random policy: it triggers takeovers often)."""
    import numpy as np
    import torch

    from takead.config import ModelConfig, ObservationConfig
    from takead.policy.checkpoint import Checkpoint, save_checkpoint
    from takead.policy.model import DrivingModel

    torch.manual_seed(0)
    speeds = np.linspace(0, 25, 16)
    vocab = torch.tensor([[[v * 0.5 * j, 0.0] for j in range(1, 7)] for v in speeds], dtype=torch.float32)
    model = DrivingModel(ModelConfig(d_model=16, heads=2, encoder_layers=1, ffn=32, modes=3, vocab_size=16), vocab)
    return str(save_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny", Checkpoint(model.eval(), ObservationConfig())))
