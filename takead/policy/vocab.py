"""The trajectory vocabulary V_k: k-means over expert future ego trajectories.

Trajectories are ``(P, 2)`` waypoints in the ego frame (``expert/plan``: 6 points, 0.5 s apart).
Distances are the mean Euclidean distance per waypoint. The branch's target distribution over
the vocabulary is ``softmax(−d²/τ)`` of the expert trajectory's distances to every entry: a sharp
but smooth target (τ = 1 m² by default, so entries ~1 m off still get weight, entries 3 m off
almost none), which sums to 1 and peaks at the nearest entry (the SimPO ``y_w``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def distances(trajs: np.ndarray, vocab: np.ndarray, chunk: int = 1024) -> np.ndarray:
    """Mean per-waypoint L2 distance, ``(N, P, 2) × (K, P, 2) → (N, K)`` (in chunks of N)."""
    out = np.empty((len(trajs), len(vocab)))
    for i in range(0, len(trajs), chunk):
        d = np.linalg.norm(trajs[i:i + chunk, None, :, :] - vocab[None, :, :, :], axis=-1)
        out[i:i + chunk] = d.mean(axis=-1)
    return out


@dataclass(frozen=True)
class Vocabulary:
    """``centers`` (K, P, 2), fitted by :meth:`fit`; saved with the model."""

    centers: np.ndarray

    @classmethod
    def fit(cls, trajs: np.ndarray, k: int, iters: int = 50, seed: int = 0, sample: int = 50_000) -> Vocabulary:
        """k-means++ initialisation, then Lloyd iterations (deterministic for a seed)."""
        trajs = np.asarray(trajs, dtype=np.float64)
        if trajs.ndim != 3 or trajs.shape[-1] != 2:
            raise ValueError(f"trajectories must be (N, P, 2), got {trajs.shape}")
        if not np.isfinite(trajs).all():
            raise ValueError("trajectories contain NaN or inf")
        rng = np.random.default_rng(seed)
        if len(trajs) > sample:
            trajs = trajs[rng.choice(len(trajs), sample, replace=False)]
        unique = np.unique(trajs.reshape(len(trajs), -1), axis=0)
        if len(unique) < k:
            raise ValueError(f"k = {k} exceeds the {len(unique)} distinct trajectories")
        flat = trajs.reshape(len(trajs), -1)
        centers = [flat[rng.integers(len(flat))]]
        d2 = ((flat - centers[0]) ** 2).sum(1)
        for _ in range(1, k):
            c = flat[rng.choice(len(flat), p=d2 / d2.sum())]
            centers.append(c)
            d2 = np.minimum(d2, ((flat - c) ** 2).sum(1))
        centers = np.array(centers)
        for _ in range(iters):
            # squared Euclidean on the flattened points: the k-means objective
            sq = (flat**2).sum(1)[:, None] - 2 * flat @ centers.T + (centers**2).sum(1)[None]
            assign = np.argmin(sq, axis=1)
            new = np.array([flat[assign == j].mean(0) if np.any(assign == j) else centers[j] for j in range(k)])
            if np.allclose(new, centers):
                break
            centers = new
        return cls(centers.reshape(k, *trajs.shape[1:]).astype(np.float32))

    @property
    def size(self) -> int:
        return len(self.centers)

    def nearest(self, trajs: np.ndarray) -> np.ndarray:
        """Index of the nearest entry for each trajectory ``(N, P, 2) → (N,)``."""
        return np.argmin(distances(np.asarray(trajs, np.float64), self.centers.astype(np.float64)), axis=1)

    def targets(self, trajs: np.ndarray, temperature: float = 1.0) -> np.ndarray:
        """Target distributions ``softmax(−d²/τ)`` over the vocabulary, ``(N, K)``, rows sum to 1."""
        if temperature <= 0:
            raise ValueError(f"temperature must be > 0, got {temperature}")
        d = distances(np.asarray(trajs, np.float64), self.centers.astype(np.float64))
        logits = -(d**2) / temperature
        logits -= logits.max(axis=1, keepdims=True)
        p = np.exp(logits)
        return (p / p.sum(axis=1, keepdims=True)).astype(np.float32)
