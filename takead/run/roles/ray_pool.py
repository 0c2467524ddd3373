"""Worker pools (evaluation routes, demonstrations) of Ray actors."""

from __future__ import annotations

from collections.abc import Sequence

import ray
from ray.util import ActorPool

from takead.run.roles.runtime import init_ray, local_instance
from takead.workers import PoolFactory, local_pool


class RayPool:
    """A :class:`takead.workers.WorkerPool` of Ray actors, one CPU each (Ray's ``ActorPool``).

    On a local instance that an earlier stage started with fewer CPUs than the pool has workers
    (``init_ray`` keeps the first size), the workers share its CPUs: a worker that could never be
    placed would leave the pool waiting on it for ever. A joined cluster may grow, so there each
    worker asks for a whole CPU."""

    def __init__(self, worker_class: type, worker_args: Sequence[tuple]):
        init_ray(num_cpus=len(worker_args))
        cpus = 1.0
        if local_instance():
            cpus = min(1.0, ray.cluster_resources().get("CPU", 0.0) / len(worker_args))
        remote = ray.remote(num_cpus=cpus)(worker_class)
        self.actors = [remote.remote(*args) for args in worker_args]
        self.pool = ActorPool(self.actors)

    def submit(self, item) -> None:
        self.pool.submit(lambda actor, value: actor.run.remote(value), item)

    def has_next(self) -> bool:
        return self.pool.has_next()

    def get_next_unordered(self):
        return self.pool.get_next_unordered()

    def close(self) -> None:
        for a in self.actors:
            ray.kill(a)


def pools(workers: int) -> PoolFactory:
    """Ray actors for ``workers`` > 1, this process otherwise (what every ``--workers`` means)."""
    return RayPool if workers > 1 else local_pool
