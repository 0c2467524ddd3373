"""Trajectory vocabulary, PID trajectory following, the ensemble rule and safety creeping."""

import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle

from takead.control import ACC_RANGE, STEER_RANGE, Control, to_action
from takead.policy.tracking import Creeper, TrajectoryFollower, ensemble
from takead.policy.vocab import Vocabulary


def test_vocabulary_fit_nearest_and_targets():
    rng = np.random.default_rng(0)
    modes = np.array([[[6.0 * k, 0.0] for k in range(1, 7)], [[3.0 * k, 0.5 * k] for k in range(1, 7)],
                      [[0.0, 0.0]] * 6])
    trajs = np.concatenate([m + rng.normal(0, 0.1, (200, 6, 2)) for m in modes])
    vocab = Vocabulary.fit(trajs, k=3, seed=0)
    assert vocab.centers.shape == (3, 6, 2)
    for m in modes:  # every mode is found, to within the noise
        assert np.min(np.abs(vocab.centers - m).max(axis=(1, 2))) < 0.1
    idx = vocab.nearest(modes)
    assert sorted(idx) == [0, 1, 2]
    t = vocab.targets(modes)
    assert np.allclose(t.sum(axis=1), 1.0) and (t.argmax(axis=1) == idx).all()
    assert np.array_equal(Vocabulary.fit(trajs, 3, seed=0).centers, vocab.centers)  # deterministic
    with pytest.raises(ValueError, match="exceeds"):
        Vocabulary.fit(modes, k=5)


def _drive(target_y, steps=60, v0=15.0, v_target=15.0):
    road = Road(RoadNetwork.straight_road_network(3, length=2000))
    ego = Vehicle(road, [0.0, 4.0], heading=0.0, speed=v0)
    follower = TrajectoryFollower(dt=0.5)
    for _ in range(steps):
        x, y, h = ego.position[0], ego.position[1], ego.heading
        k = np.arange(1, 7)
        wx = x + v_target * 0.5 * k
        wy = y + (target_y - y) * np.minimum(1.0, k / 6.0)  # a smooth path to the target line
        d = np.stack([wx - x, wy - y], -1)
        pts = np.stack([d[:, 0] * np.cos(h) + d[:, 1] * np.sin(h), -d[:, 0] * np.sin(h) + d[:, 1] * np.cos(h)], -1)
        a = to_action(follower.control(pts, ego.speed), ego.speed)
        ego.act({"acceleration": a[0] * ACC_RANGE, "steering": a[1] * STEER_RANGE})
        for _ in range(2):
            ego.step(0.1)
    return ego


def test_pid_tracks_a_straight_trajectory():
    ego = _drive(target_y=4.0, v0=12.0, v_target=15.0)
    assert abs(ego.position[1] - 4.0) < 0.2 and abs(ego.speed - 15.0) < 1.0 and abs(ego.heading) < 0.02


def test_pid_tracks_a_lane_change():
    ego = _drive(target_y=8.0)
    assert abs(ego.position[1] - 8.0) < 0.3 and abs(ego.heading) < 0.03 and abs(ego.speed - 15.0) < 1.0


def test_pid_brakes_for_a_stopping_trajectory():
    follower = TrajectoryFollower(dt=0.5)
    c = follower.control(np.zeros((6, 2)), speed=10.0)
    assert c.brake == 1.0 and c.throttle == 0.0


def test_ensemble_is_mean_mean_max():
    out = ensemble(Control(0.7, 0.0, 0.2), Control(0.3, 1.0, -0.1))
    assert out == Control(0.5, 1.0, pytest.approx(0.05))
    assert ensemble(Control(0.0, 0.0, 0.0), Control(1.0, 0.0, 0.5)) == Control(0.5, 0.0, 0.25)


def test_creeping_fires_only_with_no_leader_after_2_5_s():
    idle = Control(0.0, 1.0, 0.0)
    c = Creeper(dt=0.2)
    outs = [c(idle, speed=0.0, leader_ahead=False) for _ in range(20)]
    first = next(i for i, o in enumerate(outs) if o.throttle == 0.7)
    assert first == 12  # 13 still steps = 2.6 s ≥ 2.5 s
    assert all(o.throttle == 0.7 and o.brake == 0.0 for o in outs[first:first + 5])  # 1 s of creeping
    assert outs[first + 5] == idle
    c = Creeper(dt=0.2)
    assert all(c(idle, speed=0.0, leader_ahead=True) == idle for _ in range(30))  # a leader: never
    c = Creeper(dt=0.2)
    assert all(c(idle, speed=3.0, leader_ahead=False) == idle for _ in range(30))  # moving: never
