"""What the replay store's index and its readers speak: one segment's index line, DAgger's sources,
the kinds of expert labels, the store's write error, and its fault hook for the crash tests."""

from __future__ import annotations

import os
import signal
from dataclasses import asdict, dataclass, field
from pathlib import Path

from takead.errors import StopError

FAULT_ENV = "TAKEAD_STORE_FAULT"


def fault_point() -> None:
    """Fault injection (tests, ``takead chaos``): with ``TAKEAD_STORE_FAULT=MARKER`` set, the store's
    process is killed right after a segment's samples are flushed and before they are indexed, once:
    it creates MARKER first, and a store that finds MARKER goes on."""
    marker = os.environ.get(FAULT_ENV)
    if marker and not os.path.exists(marker):
        Path(marker).touch()
        os.kill(os.getpid(), signal.SIGKILL)


@dataclass(frozen=True)
class DaggerSources:
    """DAgger's data, by kind: demonstration directories and the store's shards of every round so far
    (MCAP paths; their samples are takeover segments, pre-trigger states and policy samples, by
    ``meta.kind``)."""

    demos: list[str]
    rollouts: list[str]


class StoreWriteError(StopError):
    """The store could not write (a full disk, a file-size limit); what it acknowledged is safe."""


@dataclass
class SegmentRecord:
    """One index line."""

    round: int
    actor: str
    trigger: str
    scenario: str
    seed: int
    segment: int
    policy_version: int
    samples: int
    shard: str = ""  # relative path; empty when discarded
    discarded: str = ""  # the reason, when discarded
    time: float = 0.0
    kind: str = "takeover"  # or "policy": the policy's own steps (takeover.record_policy)
    pre: int | None = None
    """Of ``samples``, the policy's steps before the trigger (kind ``pre``); None in an index line
    written before the store counted them."""


LABEL_KINDS = ("takeover", "pre", "policy")
"""Where a round's expert labels sit (``ReplayStore.stats``'s ``labels``): at the states of the
segments the expert drove (from the trigger on: the disengagement log), at the policy's states
before a trigger (a hindsight relabel), at any other state the policy drove (full DAgger)."""


@dataclass(frozen=True)
class StoreFigures:
    """What a collection shows of the replay store (:meth:`takead.learner.store.ReplayStore.figures`)."""

    stats: dict[int, dict]
    """Per round: :meth:`~takead.learner.store.ReplayStore.stats` (samples, segments, by trigger, labels …)."""
    write_p50_ms: float = 0.0
    write_max_ms: float = 0.0
    """Median and longest segment write, flush and fsync included [ms]."""
    recovered: list[str] = field(default_factory=list)
    """Shards the store recovered when it opened (a crash left them unfinished)."""

    def round(self, round_: int) -> dict:
        """Round ``round_``'s stats (empty before it stored anything)."""
        return self.stats.get(round_, {})

    def samples(self, round_: int) -> int:
        return self.round(round_).get("samples", 0)

    def to_json(self) -> dict:
        return asdict(self)
