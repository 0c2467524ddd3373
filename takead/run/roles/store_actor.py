"""The replay store as one named Ray actor on the driver's node, with its metrics."""

from __future__ import annotations

import ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from takead.actors.rollout import Segment
from takead.data import SampleSchema
from takead.learner.store import ReplayStore
from takead.run.roles.metrics import metric
from takead.run.roles.placement import NAMESPACE, driver_node

STORE_NAME = "takead-store"


class StoreActor(ReplayStore):
    """The replay store with its metrics (a Ray actor)."""

    def __init__(self, root: str, schema_json: bytes, demos: str | None = None, shard_samples: int = 5000,
                 info: dict | None = None):
        super().__init__(root, SampleSchema.from_json(schema_json, "store schema"), demos, shard_samples, info=info)
        self.latest_version = 0
        self.m_stored = metric("takead_segments_stored")
        self.m_samples = metric("takead_samples_stored")
        self.m_discarded = metric("takead_segments_discarded")
        self.m_latency = metric("takead_store_write_seconds")
        self.m_lag = metric("takead_policy_version_lag")

    def location(self) -> str:
        return self.uri or str(self.root)

    def set_latest_version(self, version: int) -> None:
        self.latest_version = version

    def add(self, seg: Segment) -> dict:
        ack = super().add(seg)
        if seg.discarded:
            self.m_discarded.inc(1, {"reason": seg.discarded})
        else:
            self.m_stored.inc(1, {"trigger": seg.trigger})
            self.m_samples.inc(len(seg.samples), {"trigger": seg.trigger})
        self.m_latency.observe(ack["seconds"])
        self.m_lag.set(self.latest_version - seg.policy_version, {"actor": seg.actor})
        return ack


def start_store(root: str, schema: SampleSchema, demos: str | None = None, shard_samples: int = 5000,
                info: dict | None = None):
    """The named store actor on the driver's node; reused if it already runs."""
    store = ray.remote(StoreActor).options(
        name=STORE_NAME, namespace=NAMESPACE, get_if_exists=True, num_cpus=0, max_restarts=-1, max_task_retries=-1,
        scheduling_strategy=NodeAffinitySchedulingStrategy(driver_node(), soft=False),
    ).remote(root, schema.to_json(), demos, shard_samples, info)
    running = ray.get(store.location.remote())
    if running != str(root):
        raise RuntimeError(f"a store for {running} already runs in this Ray cluster; stop it or use that run directory")
    return store
