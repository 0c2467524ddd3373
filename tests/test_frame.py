"""The ego frame (takead/frame.py), the one place points move between the world and an ego."""

import numpy as np

from takead.frame import to_ego, to_world


def test_a_point_ahead_and_to_the_right_in_highway_envs_axes():
    # an ego at (10, 5) facing +y (heading pi/2; world y points down the screen): a point 3 m further
    # along +y is 3 m ahead; a point at smaller world x is to its right (+y in the ego frame)
    ahead, right = to_ego(np.array([[10.0, 8.0], [8.0, 5.0]]), np.array([10.0, 5.0]), np.pi / 2)
    assert np.allclose(ahead, [3.0, 0.0]) and np.allclose(right, [0.0, 2.0])


def test_to_world_inverts_to_ego_for_any_pose_and_points():
    rng = np.random.default_rng(0)
    for _ in range(200):
        origin, heading = rng.uniform(-500, 500, 2), rng.uniform(-4 * np.pi, 4 * np.pi)
        pts = rng.uniform(-100, 100, (rng.integers(1, 8), 2))
        ego = to_ego(pts, origin, heading)
        assert np.allclose(to_world(ego, origin, heading), pts, atol=1e-9)
        assert np.allclose(np.linalg.norm(ego, axis=-1), np.linalg.norm(pts - origin, axis=-1))  # a rotation
    assert to_ego(np.zeros((3, 4, 2)), np.zeros(2), 0.3).shape == (3, 4, 2)  # any leading shape
