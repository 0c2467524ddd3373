"""The round loop's services (:class:`takead.run.services.Services`) on Ray, and ``takead collect``'s
one collection round with a store and control of its own."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path

import ray

from takead.actors.rollout import RolloutSpec
from takead.data import SampleSchema
from takead.errors import InputError
from takead.policy.checkpoint import Checkpoint, pack_checkpoint
from takead.run.pool_control import CONTROL_STATE
from takead.run.roles.control_actor import request_rollout_resources, start_control
from takead.run.roles.learner_actor import RelaunchingLearner, pretrain_remote, start_learner
from takead.run.roles.ray_collection import RayCollection
from takead.run.roles.ray_pool import pools
from takead.run.roles.rollout_actor import rollout_resources
from takead.run.roles.runtime import init_ray
from takead.run.roles.store_actor import start_store
from takead.run.services import SimulatorWork
from takead.run.status import CollectStatus
from takead.workers import PoolFactory


class Remote:
    """A Ray actor handle whose methods answer synchronously (what the services' protocols say)."""

    def __init__(self, handle):
        self.handle = handle

    def __getattr__(self, name: str):
        method = getattr(self.handle, name)
        return lambda *args: ray.get(method.remote(*args))


class RayServices(SimulatorWork):
    """The round loop's services (:class:`takead.run.services.Services`) as Ray actors and tasks on a
    local instance of ``cpus`` CPUs or the cluster ``RAY_ADDRESS`` names: the named store and pool
    control on the driver's node, ``actors`` rollout actors (the control's target, ``takead
    scale``), the learner and pre-training beside the store, worker pools of Ray actors."""

    def __init__(self, cpus: int, actors: int, slots: int):
        init_ray(num_cpus=cpus)
        self.actors, self.slots = actors, slots
        self.store = self.control = None
        self.bundle: dict = {}

    def pools(self, workers: int) -> PoolFactory:
        return pools(workers)

    def pretrain(self, job) -> None:
        pretrain_remote(job)

    def open_store(self, root: str, schema: SampleSchema, demos: str | None, info: dict | None = None) -> Remote:
        if self.store is None:
            self.store = start_store(root, schema, demos, info=info)
        return Remote(self.store)

    def collect(self, ckpt, round_, samples, run_dir, spec, on_update) -> CollectStatus:
        if self.control is None:
            # `takead scale` resizes the pool; its target survives the control's restart (control.json)
            self.control = start_control(self.actors, self.slots, str(Path(run_dir) / CONTROL_STATE))
        self.bundle = rollout_resources(spec.rollout)
        return RayCollection(ckpt, round_, samples, Path(run_dir), spec, self.store, self.control, on_update).run()

    @contextmanager
    def learner(self, ckpt, cfg, tensorboard, state_dir) -> Iterator[RelaunchingLearner]:
        packed = ray.put(pack_checkpoint(ckpt))  # held here: a learner started again reads it too
        learner = RelaunchingLearner(lambda: start_learner(packed, cfg, tensorboard, state_dir))
        try:
            yield learner
            ray.get(learner.handle.close.remote())  # its gradient processes stop (killed with it otherwise: they see it go)
        finally:
            ray.kill(learner.handle)

    def close(self) -> None:
        if self.control is not None:
            request_rollout_resources(0, self.bundle)
            try:
                ray.get(self.control.target_actors.remote(), timeout=30)  # after the reports sent before it
            except Exception:  # noqa: BLE001 - closing after a failure: the control may be gone with it
                pass
            ray.kill(self.control, no_restart=True)
            self.control = None
        if self.store is not None:
            ray.kill(self.store)
            self.store = None


def collect_round(ckpt: Checkpoint, round_: int, samples: int, actors: int, run_dir: str, spec: RolloutSpec,
            demos: str | None = None, on_update: Callable[[CollectStatus], None] | None = None) -> CollectStatus:
    """One collection round on Ray with a store and pool control of its own (``takead collect``):
    until ``run_dir/store`` holds ``samples`` samples of ``round_`` (what an interrupted collection
    there already stored counts)."""
    if samples < 1 or actors < 1:
        raise InputError(f"samples and actors must be >= 1, got {samples}, {actors}")
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    services = RayServices(actors, actors, spec.rollout.slots)
    try:
        services.open_store(str(Path(run_dir) / "store"), ckpt.replay_schema(), demos,
                            {"perception": asdict(ckpt.observation), "rollout": asdict(spec.rollout),
                             "takeover": asdict(spec.takeover)})
        return services.collect(ckpt, round_, samples, run_dir, spec, on_update)
    finally:
        services.close()
