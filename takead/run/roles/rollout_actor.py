"""Rollout actors: a :class:`~takead.actors.rollout.RolloutWorker` per Ray actor, each sending its segments
to the store through a :class:`BoundedSink` (back-pressure, bounded memory), with its metrics."""

from __future__ import annotations

from dataclasses import asdict

import ray
import torch

from takead.actors.rollout import RolloutSpec, RolloutWorker, Segment, slot_routes
from takead.config import RolloutConfig
from takead.policy.checkpoint import unpack_checkpoint
from takead.run.roles.metrics import LiveGauges, metric
from takead.run.roles.placement import NAMESPACE


class BoundedSink:
    """Send segments to the store with at most ``max_inflight`` awaiting acknowledgement."""

    def __init__(self, store, max_inflight: int):
        self.store, self.max_inflight = store, max_inflight
        self.inflight: list = []
        self.acked = 0
        self.waits = 0

    def __call__(self, seg: Segment) -> None:
        self.inflight.append(self.store.add.remote(seg))
        while len(self.inflight) >= self.max_inflight:
            ready, self.inflight = ray.wait(self.inflight, num_returns=1)
            ray.get(ready)  # a store failure surfaces here, in the actor that sent the segment
            self.acked += 1
            self.waits += 1

    def drain(self) -> None:
        ray.get(self.inflight)
        self.acked += len(self.inflight)
        self.inflight = []


class RolloutActor:
    """A :class:`RolloutWorker` with its sink and metrics (a Ray actor)."""

    def __init__(self, store, packed: dict, actor: str, slot: int, round_: int, spec: RolloutSpec):
        torch.set_num_threads(1)  # actors run side by side (``policy.threads`` may say otherwise)
        self.sink = BoundedSink(store, spec.rollout.max_inflight)
        self.worker = RolloutWorker(actor, unpack_checkpoint(packed), spec, round_,
                                    slot_routes(slot, round_, spec.rollout), self.sink)
        self.m_steps = metric("takead_env_steps")
        self.m_episodes = metric("takead_episodes")
        self.m_takeovers = metric("takead_takeovers")
        self.m_rate = metric("takead_env_steps_per_s")
        self.m_inflight = metric("takead_inflight_segments")
        self.m_version = metric("takead_policy_version")
        self.gauges = LiveGauges()  # per-chunk state: kept exported between chunks (and after, while the actor lives)
        self._last = asdict(self.worker.stats)

    def set_weights(self, version: int, blob: bytes) -> int:
        return self.worker.set_weights(version, blob)

    def run(self, steps: int | None = None) -> dict:
        st = self.worker.run(steps)
        cur, tag = asdict(st), {"actor": st.actor}
        self.m_steps.inc(max(cur["env_steps"] - self._last["env_steps"], 0), tag)
        if cur["episodes"] > self._last["episodes"]:
            self.m_episodes.inc(cur["episodes"] - self._last["episodes"], tag)
        for trig, n in cur["takeovers"].items():
            d = n - self._last["takeovers"].get(trig, 0)
            if d:
                self.m_takeovers.inc(d, {"actor": st.actor, "trigger": trig})
        self.gauges.set(self.m_rate, st.steps_per_s, tag)
        self.gauges.set(self.m_inflight, len(self.sink.inflight), tag)
        self.gauges.set(self.m_version, st.policy_version, tag)
        self._last = cur
        return {**cur, "steps_per_s": st.steps_per_s, "inflight": len(self.sink.inflight), "sink_waits": self.sink.waits}

    def drain(self) -> None:
        self.sink.drain()

    def retire(self) -> None:
        """Leaving the pool: everything sent is acknowledged, the rate gauge reads 0."""
        self.sink.drain()
        self.gauges.set(self.m_rate, 0.0, {"actor": self.worker.stats.actor})
        self.gauges.set(self.m_inflight, 0.0, {"actor": self.worker.stats.actor})


def rollout_resources(rollout: RolloutConfig) -> dict:
    """One rollout actor's resource bundle (what the autoscaler is asked for per actor)."""
    bundle = {"CPU": rollout.num_cpus}
    if rollout.resource:
        bundle[rollout.resource] = 1
    return bundle


def start_rollout_actor(store, packed_ref, name: str, slot: int, round_: int, spec: RolloutSpec):
    """One rollout actor. ``packed_ref`` is one object-store reference shared by all actors (never
    a copy per actor). A failed actor is replaced by the driver (a new slot)."""
    custom = rollout_resources(spec.rollout)
    cpus = custom.pop("CPU")
    return ray.remote(RolloutActor).options(name=f"takead-rollout-r{round_}-{name}", namespace=NAMESPACE,
                                            num_cpus=cpus, resources=custom, max_restarts=0).remote(
        store, packed_ref, name, slot, round_, spec)
