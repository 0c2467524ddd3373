"""The pool control as a named Ray actor (``takead scale``), the autoscaler's requests, and the
running collection's figures asked through the cluster (``takead status --address``)."""

from __future__ import annotations

import ray
from ray.autoscaler.sdk import request_resources
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from takead.errors import InputError
from takead.run.pool_control import CONTROL_NAME, PoolControl
from takead.run.roles.placement import NAMESPACE, driver_node
from takead.run.roles.store_actor import STORE_NAME


def start_control(actors: int, slots: int, state: str | None = None):
    """The named control actor on the driver's node; owned by the driver (it goes when the driver
    does), so a second collection in the same cluster is refused by name. Killed, Ray starts it
    again (its calls wait and are retried) on ``state``: the target ``takead scale`` last set."""
    try:
        return ray.remote(PoolControl).options(
            name=CONTROL_NAME, namespace=NAMESPACE, num_cpus=0, max_restarts=-1, max_task_retries=-1,
            scheduling_strategy=NodeAffinitySchedulingStrategy(driver_node(), soft=False)).remote(actors, slots, state)
    except ValueError as exc:
        raise RuntimeError(f"another collection already runs in this Ray cluster ({CONTROL_NAME} exists): {exc}") from None


def get_control():
    """The running collection's control actor (``ValueError`` naming the problem if none runs)."""
    try:
        return ray.get_actor(CONTROL_NAME, namespace=NAMESPACE)
    except ValueError:
        raise InputError(f"no {CONTROL_NAME} actor in this Ray cluster: is `takead run` or `takead collect` "
                         "running there?") from None


def request_rollout_resources(actors: int, bundle: dict) -> None:
    """Ask the autoscaler for ``actors`` rollout bundles (replaces any earlier request; 0 clears it)."""
    request_resources(bundles=[dict(bundle) for _ in range(actors)])


def scale(actors: int) -> int:
    """Resize the running collection's pool (``takead scale``); returns the previous target."""
    return ray.get(get_control().scale.remote(actors))


def live_figures() -> dict:
    """The running collection's figures, asked through the cluster (``takead status --address``):
    the control's target and status, and the store's figures (None if no store runs)."""
    doc = ray.get(get_control().figures.remote())
    try:
        doc["store"] = ray.get(ray.get_actor(STORE_NAME, namespace=NAMESPACE).figures.remote()).to_json()
    except ValueError:
        doc["store"] = None
    return doc
