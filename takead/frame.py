"""The ego frame, written once: x along the ego's heading, y to its side (highway-env's axes:
world y points down the screen, so the ego frame's +y is the ego's right).

Every place that moves points between the world and an ego's frame (perception, the expert's
plan, recorded futures, forecasts, Foxglove scenes, the decision analysis) calls these two, so a
label and the observation it belongs to cannot drift apart by a sign.
"""

from __future__ import annotations

import numpy as np


def to_ego(points, origin, heading: float) -> np.ndarray:
    """World points (..., 2) in the frame of an ego at ``origin`` heading ``heading`` (rad)."""
    c, s = np.cos(heading), np.sin(heading)
    d = np.asarray(points) - origin
    return np.stack([d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c], axis=-1)


def to_world(points, origin, heading: float) -> np.ndarray:
    """Ego-frame points (..., 2) of an ego at ``origin`` heading ``heading`` in the world frame
    (the inverse of :func:`to_ego`)."""
    c, s = np.cos(heading), np.sin(heading)
    p = np.asarray(points, dtype=float)
    return np.stack([origin[0] + p[..., 0] * c - p[..., 1] * s, origin[1] + p[..., 0] * s + p[..., 1] * c], axis=-1)
