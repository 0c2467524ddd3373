"""Traffic lights and stop lines: infractions fire for the ego, NPCs obey them."""

import numpy as np

from takead.baselines import IDMPolicy
from takead.road.traffic import NPCVehicle, StopLine
from takead.scenarios import make_env

ALWAYS_RED = dict(green=0.0, yellow=0.0, red=1000.0)
ALWAYS_GREEN = dict(green=1000.0, yellow=0.0, red=1.0)


def _junction(name, seed=3):
    env = make_env(name, "test").unwrapped
    env.reset(seed=seed)
    env.road.vehicles = [env.vehicle]  # no traffic: only the rule is under test
    return env


def _drive(env, policy, max_steps=200, stop_at=None):
    policy.reset(env, env.tracker)
    obs = None
    for _ in range(max_steps):
        action = policy.act(env, obs)
        if stop_at is not None and not stop_at.stopped:
            stop_at(env, action)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    return env.route_log


def test_running_a_red_light_is_an_infraction():
    env = _junction("traffic_light")
    env.road.stop_lines = [StopLine(("o0", "ir0", 0), 99.0, "light", **ALWAYS_RED)]
    log = _drive(env, IDMPolicy())
    assert [i.kind for i in log.infractions] == ["red_light"]


def test_crossing_on_green_is_not():
    env = _junction("traffic_light")
    env.road.stop_lines = [StopLine(("o0", "ir0", 0), 99.0, "light", **ALWAYS_GREEN)]
    log = _drive(env, IDMPolicy())
    assert log.ended == "completed" and log.infractions == []


class StopFirst:
    """Wraps the IDM action: brake to a standstill just before the stop line, then go on."""

    def __init__(self, line_s):
        self.line_s, self.stopped = line_s, False

    def __call__(self, env, action):
        lane = env.road.network.get_lane(("o0", "ir0", 0))
        s = lane.local_coordinates(env.vehicle.position)[0] + env.vehicle.LENGTH / 2
        if self.line_s - 12 < s < self.line_s:
            action[0] = -1.0
            if env.vehicle.speed < 0.1:
                self.stopped = True


def test_stop_sign_needs_a_full_stop():
    env = _junction("stop_sign")
    log = _drive(env, IDMPolicy())
    assert "stop_sign" in [i.kind for i in log.infractions]

    env = _junction("stop_sign")
    log = _drive(env, IDMPolicy(), stop_at=StopFirst(98.0))
    assert log.ended == "completed" and log.infractions == []


def test_npc_stops_at_a_red_light_and_goes_on_green():
    env = _junction("traffic_light")
    line = StopLine(("o1", "ir1", 0), 99.0, "light", green=6.0, yellow=1.0, red=8.0, offset=7.0)  # red for 8 s
    env.road.stop_lines = [line]
    npc = NPCVehicle.make_on_lane(env.road, ("o1", "ir1", 0), 60.0, 9.0)
    npc.plan_route_to("o3")
    env.road.vehicles.append(npc)
    env.vehicle.position = np.array([2.0, 160.0])  # park the ego out of the way
    lane = env.road.network.get_lane(("o1", "ir1", 0))
    positions = []
    for _ in range(40):  # 8 s of red
        env.step(np.array([-1.0, 0.0]))
        positions.append(lane.local_coordinates(npc.position)[0])
    assert max(positions) < 99.0 - npc.LENGTH / 2 + 0.5 and npc.speed < 0.5
    for _ in range(25):
        env.step(np.array([-1.0, 0.0]))
    assert lane.local_coordinates(npc.position)[0] > 99.0 or npc.lane_index[0] != "o1"
