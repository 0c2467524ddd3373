"""One env's policy outputs packed into one float32 row, and back: the action RLlib's EnvRunner
hands the takeover env (the RL module packs, :class:`benchmarks.rllib.TakeoverEnv` unpacks)."""

from __future__ import annotations

import numpy as np

from takead.policy.agent import Distributions


def decision_size(vocab: int, points: int) -> int:
    """Length of one env's packed policy outputs (:func:`pack_decisions`)."""
    return vocab + 5 + 2 + 9 + 1 + 3 + 2 * points


def pack_decisions(dist: Distributions) -> np.ndarray:
    """A batch's policy outputs as one float32 row per env: the trajectory, throttle, brake and
    steer distributions, the chosen vocabulary entry, the chosen bins, the chosen plan. Lossless:
    the probabilities and plans are float32 already, the indices small whole numbers."""
    b = len(dist.traj_index)
    return np.concatenate([dist.traj_probs, dist.throttle_probs, dist.brake_probs, dist.steer_probs,
                           dist.traj_index.reshape(b, 1), dist.bins, dist.plans.reshape(b, -1)],
                          axis=1).astype(np.float32)


def unpack_decision(row: np.ndarray, vocab: int, points: int) -> Distributions:
    """One env's packed outputs back as a batch of one (the inverse of :func:`pack_decisions`)."""
    row = np.asarray(row, dtype=np.float32)
    if row.shape != (decision_size(vocab, points),):
        raise ValueError(f"unpack_decision: expected {decision_size(vocab, points)} values, got shape {row.shape}")
    cut = np.cumsum([vocab, 5, 2, 9, 1, 3])
    traj, thr, brk, steer, idx, bins, plan = np.split(row[None], cut, axis=1)
    return Distributions(traj, thr, brk, steer, idx[:, 0].astype(np.int64), bins.astype(np.int64),
                         plan.reshape(1, points, 2))
