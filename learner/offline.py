"""``takead learn``: one round of learning from a stored collection, in this process, no Ray.

What a fleet does with its disengagement logs: the store of a finished collection (a run's
``store/``, any round), the demonstrations, and a checkpoint to start from → the learner's round
(DAgger on the demos and every round up to ``round``, then SimPO on that round, as the config
switches them) → a new checkpoint, with the learner's metrics in its ``meta``. The same
:class:`takead.learner.learning.Learner` the round loop runs; its state (optimiser, RNG) is taken from the
start checkpoint's directory when it holds one, as a run's next round would.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from takead.config import LearnerConfig
from takead.errors import InputError
from takead.learner.round_learner import RoundLearner, learner_threads
from takead.learner.round_losses import RoundLosses
from takead.learner.store import ReplayStore
from takead.policy.checkpoint import load_checkpoint


def learn_offline(init: str, store: str, round_: int, cfg: LearnerConfig, out: str, demos: str | None = None,
                  progress=None) -> RoundLosses:
    """Learn round ``round_`` of ``store`` from the checkpoint ``init`` into ``out``; returns the metrics."""
    if Path(out).exists() and any(Path(out).iterdir()):
        raise InputError(f"{out}: exists and is not empty (choose another --out)")
    if not (Path(store) / "index.jsonl").is_file():
        raise InputError(f"{store}: not a replay store (no index.jsonl)")
    ckpt = load_checkpoint(init)
    replay = ReplayStore(store, ckpt.replay_schema(), demos, readonly=True)  # a collection may be writing there
    if not replay.shards([round_]):
        raise InputError(f"{store}: no shards of round {round_} (rounds there: {sorted(replay.stats())})")
    learner = RoundLearner(ckpt, cfg, learner_threads(cfg), state_dir=init if (Path(init) / "learner.json").is_file()
                           else None, progress=progress)
    try:
        losses = learner.train_round(replay.dagger_sources(round_), replay.simpo_sources(round_))
        meta = {"round": round_, "offline": {"init": str(init), "store": str(store), "demos": demos},
                "learner": asdict(cfg), "losses": losses.to_json(), "store": replay.stats()}
        learner.checkpoint(out, meta)
    finally:
        learner.close()  # its gradient processes (learner.processes > 1) and TensorBoard writer
    return losses
