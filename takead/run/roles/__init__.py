"""The Ray roles of the system: who runs where and talks to whom. ``ray.remote`` is applied in this
package and nowhere else; every role is a plain class or function elsewhere, so each also runs in one
process (ARCHITECTURE.md).

* the driver (``takead run``, or a ``ray job submit`` entrypoint) owns the run directory; the
  replay store (one named actor, ``takead-store``) and the learner are pinned to the driver's node,
  so the store's disk is the learner's; the learner takes that node's GPU when it has one (submit
  the job with ``--entrypoint-resources '{"learner": 1}'`` to run the driver on the GPU node);
* rollout actors: ``rollout.num_cpus`` each (plus one unit of ``rollout.resource`` if set, so they
  land on rollout nodes), each with a :class:`BoundedSink` to the store (at most ``max_inflight``
  unacknowledged segments, then it waits: back-pressure, bounded memory);
* weights: ``(version, safetensors bytes)`` put once in the object store, the same reference
  handed to every actor.

Metrics are the ones in :mod:`takead.telemetry` (``ray.util.metrics``; Prometheus scrapes each
node's metrics agent).
"""
