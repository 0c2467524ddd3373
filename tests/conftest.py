"""Shared fixtures. Every Ray instance a test starts stays on loopback addresses."""

import os
import warnings

import pytest

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("TAKEAD_NODE_IP", "127.0.0.2")
os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # "dummy" renders black frames
warnings.filterwarnings("ignore", category=DeprecationWarning)


@pytest.fixture(scope="session")
def ray_local():
    """One local Ray instance for the session, bound to 127.0.0.2, no dashboard."""
    import ray

    from takead.runtime import init_ray

    init_ray(num_cpus=2)
    assert ray.util.get_node_ip_address().startswith("127."), "Ray must stay on loopback in tests"
    yield ray
    ray.shutdown()
