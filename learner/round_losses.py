"""What one round's learning reports: :class:`RoundLosses`, the record the learner returns to the
round loop (and that a checkpoint's ``meta.losses`` stores)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace

STAGES = ("dagger", "simpo", "blend")
"""The stages of a round's learning, in the order they run (each switched by the learner config)."""


@dataclass(frozen=True)
class RoundLosses:
    """A round's learning, one entry per stage that ran (:data:`STAGES`; a stage the config switches
    off, or that had no data — SimPO in a round without takeover samples — is ``None``). A stage's
    metrics are its loss function's ``(loss, metrics)`` scalars averaged over its steps, with
    ``samples``, ``samples_per_s`` and, where the round has takeover samples, the per-head agreement
    and margin on them ``before/…`` → ``after/…`` the stage.

    ``threads`` and ``processes``: how the learner ran (``None``: not given), stored with each stage
    that reports a rate."""

    dagger: Mapping[str, float] | None = None
    simpo: Mapping[str, float] | None = None
    blend: Mapping[str, float] | None = None
    threads: int | None = None
    processes: int | None = None

    def stages(self) -> Iterator[tuple[str, Mapping[str, float]]]:
        """``(stage, metrics)`` for every stage that ran, in the order they ran."""
        for name in STAGES:
            metrics = getattr(self, name)
            if metrics is not None:
                yield name, metrics

    def ran(self, threads: int, processes: int) -> RoundLosses:
        """The same record, with how the learner ran."""
        return replace(self, threads=threads, processes=processes)

    def to_json(self) -> dict[str, dict[str, float]]:
        """``{stage: metrics}`` (``meta.losses``); a rate's stage also holds ``threads`` and ``processes``."""
        out = {}
        for name, metrics in self.stages():
            m = dict(metrics)
            if "samples_per_s" in m and self.threads is not None:
                m["threads"], m["processes"] = self.threads, self.processes
            out[name] = m
        return out

    @classmethod
    def from_json(cls, doc: Mapping[str, Mapping[str, float]]) -> RoundLosses:
        """The record of a checkpoint's ``meta.losses``, as stored (how the learner ran stays in each
        stage's metrics, so ``to_json`` gives ``doc`` back); unknown stages are refused by name."""
        unknown = sorted(set(doc) - set(STAGES))
        if unknown:
            raise ValueError(f"meta.losses: unknown stage(s) {unknown}; the stages are {list(STAGES)}")
        return cls(**{name: dict(doc[name]) for name in STAGES if name in doc})

