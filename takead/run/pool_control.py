"""The rollout pool's size, changed while it runs: ``takead scale --actors N``.

:class:`PoolControl` is one small named actor (``takead-control``) holding the number of rollout
actors asked for and the live collection figures. The collecting driver reads the target after
every chunk and starts or retires actors to meet it; it also asks the autoscaler for exactly the
resources of that many actors (``ray.autoscaler.sdk.request_resources``), so that scaling up brings
nodes and scaling down lets idle ones go (after the cluster's idle timeout). A plain class:
:mod:`takead.run.roles` runs it as that actor and asks it from anywhere in the cluster.
"""

from __future__ import annotations

import json
from pathlib import Path

from takead.errors import InputError
from takead.io import write_json
from takead.run.roles.metrics import LiveGauges, metric

CONTROL_NAME = "takead-control"
CONTROL_STATE = "control.json"  # in the run directory: the target, for a restarted control


class PoolControl:
    """Target pool size + the latest collection status (a Ray actor; plain class).

    ``state``: a JSON file holding the target (written by :meth:`scale`); a control started again
    on it (Ray restarting a killed one) resumes that target instead of ``actors``. The status comes
    back with the driver's next report."""

    def __init__(self, actors: int, slots: int, state: str | None = None):
        self.slots, self.state = slots, Path(state) if state else None
        self.target = _checked(actors, slots)
        if self.state is not None and self.state.is_file():
            self.target = _checked(json.loads(self.state.read_text())["target"], slots)
        self.status: dict = {}
        self.m_actors, self.m_target = metric("takead_rollout_actors"), metric("takead_rollout_target")
        self.m_rate, self.m_samples = metric("takead_collect_env_steps_per_s"), metric("takead_collect_samples_per_s")
        self.m_round = metric("takead_collect_round")
        self.gauges = LiveGauges()  # the pool's size and rate are state: kept exported while the control lives
        self.gauges.set(self.m_target, self.target)

    def scale(self, actors: int) -> int:
        """Ask for ``actors`` rollout actors; returns the previous target."""
        before, self.target = self.target, _checked(actors, self.slots)
        if self.state is not None:
            write_json(self.state, {"target": self.target})
        self.gauges.set(self.m_target, self.target)
        return before

    def target_actors(self) -> int:
        return self.target

    def report(self, doc: dict) -> None:
        """The driver's latest collection status (collect-status JSON)."""
        self.status = doc
        tot = doc["totals"]
        self.gauges.set(self.m_actors, doc["pool"]["running"] if not doc.get("done") else 0)
        self.gauges.set(self.m_rate, tot["env_steps_per_s"] if not doc.get("done") else 0.0)
        self.gauges.set(self.m_samples, tot["samples_per_s"])
        self.gauges.set(self.m_round, doc["round"])

    def figures(self) -> dict:
        return {"target": self.target, "status": self.status}


def _checked(actors: int, slots: int) -> int:
    if not isinstance(actors, int) or isinstance(actors, bool) or not 1 <= actors <= slots:
        raise InputError(f"rollout actors must be an integer in 1..{slots} (rollout.slots), got {actors!r}")
    return actors
