"""Worker pools: many items through ``worker.run(item)``, in this process or on Ray.

A component that runs many independent items (routes to evaluate, demonstrations to record) is
written against :class:`WorkerPool` and given a :data:`PoolFactory`: :func:`local_pool` runs one
worker in this process; :class:`takead.run.roles.ray_pool.RayPool` runs one Ray actor per worker (Ray's
``ActorPool``). Results come back in completion order; each carries what identifies its item.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Protocol


class WorkerPool(Protocol):
    """Ray's ``ActorPool`` protocol, reduced to what the components use."""

    def submit(self, item: Any) -> None:
        """Queue ``worker.run(item)`` on the next free worker."""

    def has_next(self) -> bool:
        """Whether a submitted item has a result still to be taken."""

    def get_next_unordered(self) -> Any:
        """The next result to finish (waits for it)."""

    def close(self) -> None:
        """Stop the workers."""


PoolFactory = Callable[[type, Sequence[tuple]], WorkerPool]
"""``factory(worker_class, [args of worker 0, args of worker 1, ...])``: a pool of up to that many workers."""


class LocalPool:
    """One worker in this process; items run one by one as their results are taken."""

    def __init__(self, worker):
        self.worker, self.queue = worker, deque()

    def submit(self, item) -> None:
        self.queue.append(item)

    def has_next(self) -> bool:
        return bool(self.queue)

    def get_next_unordered(self):
        return self.worker.run(self.queue.popleft())

    def close(self) -> None:
        self.queue.clear()


def local_pool(worker_class: type, worker_args: Sequence[tuple]) -> LocalPool:
    """A :class:`LocalPool` of the first worker's arguments (the others are not started)."""
    return LocalPool(worker_class(*worker_args[0]))


def run_all(pool: WorkerPool, items, workers: int, on_result: Callable[[Any], bool] = lambda r: True) -> None:
    """Keep ``workers`` items in flight until ``items`` runs out or ``on_result`` (called with each
    result as it finishes) returns False; then stop the pool."""
    items = iter(items)
    try:
        for _ in range(workers):
            item = next(items, None)
            if item is None:
                break
            pool.submit(item)
        while pool.has_next():
            if on_result(pool.get_next_unordered()):
                item = next(items, None)
                if item is not None:
                    pool.submit(item)
    finally:
        pool.close()
