"""The rollout pool's size, changed while it runs: ``takead scale --actors N``.

:class:`PoolControl` is one small named actor (``takead-control``) holding the number of rollout
actors asked for and the live collection figures. The collecting driver reads the target after
every chunk and starts or retires actors to meet it; it also asks the autoscaler for exactly the
resources of that many actors (``ray.autoscaler.sdk.request_resources``), so that scaling up brings
nodes and scaling down lets idle ones go (after the cluster's idle timeout).
"""

from __future__ import annotations

import ray

from takead.errors import InputError
from takead.telemetry import metric

CONTROL_NAME = "takead-control"


class PoolControl:
    """Target pool size + the latest collection status (a Ray actor; plain class)."""

    def __init__(self, actors: int, slots: int):
        self.slots = slots
        self.target = _checked(actors, slots)
        self.status: dict = {}
        self.m_actors, self.m_target = metric("takead_rollout_actors"), metric("takead_rollout_target")
        self.m_rate, self.m_samples = metric("takead_collect_env_steps_per_s"), metric("takead_collect_samples_per_s")
        self.m_round = metric("takead_collect_round")
        self.m_target.set(self.target)

    def scale(self, actors: int) -> int:
        """Ask for ``actors`` rollout actors; returns the previous target."""
        before, self.target = self.target, _checked(actors, self.slots)
        self.m_target.set(self.target)
        return before

    def target_actors(self) -> int:
        return self.target

    def report(self, doc: dict) -> None:
        """The driver's latest collection status (collect-status JSON)."""
        self.status = doc
        tot = doc["totals"]
        self.m_actors.set(doc["pool"]["running"] if not doc.get("done") else 0)
        self.m_rate.set(tot["env_steps_per_s"] if not doc.get("done") else 0.0)
        self.m_samples.set(tot["samples_per_s"])
        self.m_round.set(doc["round"])

    def figures(self) -> dict:
        return {"target": self.target, "status": self.status}


def _checked(actors: int, slots: int) -> int:
    if not isinstance(actors, int) or isinstance(actors, bool) or not 1 <= actors <= slots:
        raise InputError(f"rollout actors must be an integer in 1..{slots} (rollout.slots), got {actors!r}")
    return actors


def start_control(actors: int, slots: int):
    """The named control actor on the driver's node; owned by the driver (it goes when the driver
    does), so a second collection in the same cluster is refused by name."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    from learner.system import NAMESPACE, driver_node

    try:
        return ray.remote(PoolControl).options(
            name=CONTROL_NAME, namespace=NAMESPACE, num_cpus=0, max_restarts=0,
            scheduling_strategy=NodeAffinitySchedulingStrategy(driver_node(), soft=False)).remote(actors, slots)
    except ValueError as exc:
        raise RuntimeError(f"another collection already runs in this Ray cluster ({CONTROL_NAME} exists): {exc}") from None


def get_control():
    """The running collection's control actor (``ValueError`` naming the problem if none runs)."""
    from learner.system import NAMESPACE

    try:
        return ray.get_actor(CONTROL_NAME, namespace=NAMESPACE)
    except ValueError:
        raise InputError(f"no {CONTROL_NAME} actor in this Ray cluster: is `takead run` or `takead collect` "
                         "running there?") from None


def request_rollout_resources(actors: int, bundle: dict) -> None:
    """Ask the autoscaler for ``actors`` rollout bundles (replaces any earlier request; 0 clears it)."""
    from ray.autoscaler.sdk import request_resources

    request_resources(bundles=[dict(bundle) for _ in range(actors)])


def scale(actors: int) -> int:
    """Resize the running collection's pool (``takead scale``); returns the previous target."""
    return ray.get(get_control().scale.remote(actors))


def live_figures() -> dict:
    """The running collection's figures, asked through the cluster (``takead status --address``):
    the control's target and status, and the store's figures (None if no store runs)."""
    from learner.system import NAMESPACE, STORE_NAME

    doc = ray.get(get_control().figures.remote())
    try:
        doc["store"] = ray.get(ray.get_actor(STORE_NAME, namespace=NAMESPACE).figures.remote())
    except ValueError:
        doc["store"] = None
    return doc
