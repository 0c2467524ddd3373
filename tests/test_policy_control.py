"""Trajectory vocabulary, PID trajectory following, the ensemble rule and safety creeping."""

import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle

from takead.control import ACC_RANGE, STEER_RANGE, Control, to_action
from takead.policy.follower import Creeper, TrajectoryFollower, ensemble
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


def test_a_flickering_leader_restarts_the_creeping_count_only_under_the_papers_rule():
    """A parked car at the corridor's edge, seen as a leader every 4th step: with the paper's rule the
    ego never creeps; with ``leader_resets=False`` it creeps at the first leaderless step past 2.5 s."""
    idle = Control(0.0, 1.0, 0.0)
    leader = [i % 4 == 3 for i in range(40)]
    paper = Creeper(dt=0.2)
    assert all(paper(idle, 0.0, seen) == idle for seen in leader)
    patient = Creeper(dt=0.2, leader_resets=False)
    outs = [patient(idle, 0.0, seen) for seen in leader]
    first = next(i for i, o in enumerate(outs) if o.throttle == 0.7)
    assert first == 12 and not leader[first]  # 13 still steps, and no leader at that step
    held = Creeper(dt=0.2, leader_resets=False)  # a leader in view the whole time: still never
    assert all(held(idle, 0.0, True) == idle for _ in range(30))
    moving = Creeper(dt=0.2, leader_resets=False)
    assert all(moving(idle, 3.0, False) == idle for _ in range(30))


def _arc(curvature: float, speed: float) -> np.ndarray:
    """A plan along a circle of this curvature at this speed (ego frame, x forward, y right)."""
    s = speed * 0.5 * np.arange(1, 7)
    return np.stack([np.sin(curvature * s) / curvature, (1 - np.cos(curvature * s)) / curvature], -1)


@pytest.mark.parametrize("speed,curvature", [(3.0, 0.125), (5.0, 0.06), (10.0, 0.02), (25.0, 0.002)])
def test_the_follower_turns_at_the_plans_rate_at_every_speed(speed, curvature):
    """The chosen plan's heading is reached: the wheel angle the follower commands makes the env's
    own bicycle model turn at the plan's yaw rate (v·κ), also below 7 m/s where the angle gain is
    capped (v1's ``v²·κ / 8`` asked for 0.2–0.5× the angle there)."""
    from takead.config import FollowerConfig

    def yaw_rate(model: str) -> float:
        follower = TrajectoryFollower(dt=0.5, cfg=FollowerConfig(steer_model=model))
        for _ in range(5):  # the angle PID's derivative term settles on a steady plan
            control = follower.control(_arc(curvature, speed), speed)
        accel, angle = to_action(control, speed) * [ACC_RANGE, STEER_RANGE]
        ego = Vehicle(Road(RoadNetwork.straight_road_network(1)), [0.0, 0.0], heading=0.0, speed=speed)
        ego.act({"acceleration": 0.0, "steering": angle})
        ego.step(0.05)
        return ego.heading / 0.05

    assert yaw_rate("bicycle") == pytest.approx(speed * curvature, rel=0.08)
    if speed < 6:
        assert yaw_rate("lateral") < 0.6 * speed * curvature  # the bug this pins


@pytest.mark.parametrize("rule", ["prefer-trajectory", "prefer-control"])
def test_an_arbitrated_ensemble_never_drives_between_two_disagreeing_branches(rule):
    from takead.policy.follower import branches_disagree

    rng = np.random.default_rng(0)
    split = 0
    for _ in range(2000):
        a = Control(*rng.choice([0.0, 0.3, 0.5, 0.7, 1.0], 1), rng.choice([0.0, 1.0]), rng.uniform(-0.5, 0.5))
        b = Control(rng.uniform(0, 1), rng.uniform(0, 1), rng.uniform(-1, 1))
        out = ensemble(a, b, rule)
        if branches_disagree(a, b):
            split += 1
            assert out == (b if rule == "prefer-trajectory" else a)
        else:
            assert out == ensemble(a, b, "mean")
    assert split > 500
    apart = Control(0.7, 0.0, 0.0), Control(0.0, 0.0, -0.3)  # keep the lane vs change lanes (a train route's case)
    assert ensemble(*apart, "mean").steer == pytest.approx(-0.15)  # Eq. (10): half a lane change
    assert ensemble(*apart, rule).steer in (0.0, -0.3)


def test_graded_braking_closes_the_gap_to_the_plan_without_locking():
    from takead.config import FollowerConfig

    def brake(speed, plan_speed):
        f = TrajectoryFollower(dt=0.5, cfg=FollowerConfig(brake_model="graded"))
        plan = np.stack([plan_speed * 0.5 * np.arange(1, 7), np.zeros(6)], -1)
        return f.control(plan, speed).brake

    assert brake(10.0, 8.0) == pytest.approx(((10 - 8) / 1.0 - 1.0) / 4.0)  # 2 m/s in 1 s, coasting gives 1 m/s²
    assert brake(10.0, 9.0) == 0.0  # coasting alone closes it: no brake
    assert brake(0.2, 0.0) == 1.0  # hold a standstill
    assert brake(3.0, 0.0) == 1.0  # a standing plan (stop within 0.5 m) from 3 m/s: full brake
    assert brake(1.0, 0.0) == 0.0  # from 1 m/s coasting stops within it: no lock-up on a creeping car
    assert TrajectoryFollower(dt=0.5).control(np.stack([8 * 0.5 * np.arange(1, 7), np.zeros(6)], -1), 10.0).brake == 1.0
