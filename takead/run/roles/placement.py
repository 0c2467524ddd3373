"""Where learner work runs: the driver's node (beside the store and the run directory), with its GPU when it has one."""

from __future__ import annotations

import ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

NAMESPACE = "takead"


def driver_node() -> str:
    return ray.get_runtime_context().get_node_id()


def node_resources(node_id: str) -> dict:
    """The resources one node of the cluster declares."""
    for n in ray.nodes():
        if n["NodeID"] == node_id:
            return n.get("Resources", {})
    return {}


def learner_options(device: str = "auto") -> tuple[dict, int]:
    """Ray options for learner work and its torch threads: on the driver's node (next to the store
    and the run directory), with one of its GPUs when it has one and ``device`` allows it. It
    reserves one CPU but, on the CPU, uses one thread per CPU of the node: nothing else runs then."""
    node = driver_node()
    res = node_resources(node)
    gpus = 1 if device != "cpu" and res.get("GPU", 0) >= 1 else 0
    threads = 1 if gpus else max(1, int(res.get("CPU", 1)))
    return {"num_cpus": 1, "num_gpus": gpus, "scheduling_strategy": NodeAffinitySchedulingStrategy(node, soft=False)}, threads
