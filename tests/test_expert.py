"""The privileged expert: collision risk on hand-built states, behaviours on scenario routes."""

import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Obstacle

from takead.actors.expert import Expert
from takead.control import BRAKE_BINS, STEER_BINS, THROTTLE_BINS, Control, from_bins, from_physical, to_action, to_bins
from takead.road.traffic import NPCVehicle, StopLine
from takead.scenarios import make_env


class FakeEnv:
    def __init__(self, road, ego):
        self.road, self.vehicle = road, ego


def straight(ego_speed=15.0, others=()):
    road = Road(RoadNetwork.straight_road_network(3, length=1000))
    ego = Vehicle(road, [100.0, 4.0], speed=ego_speed)
    road.vehicles.append(ego)
    for o in others:
        (road.objects if isinstance(o, tuple) and o[0] == "obstacle" else road.vehicles).append(
            Obstacle(road, o[1]) if isinstance(o, tuple) else o(road))
    expert = Expert()
    expert.reset(FakeEnv(road, ego), None)
    return expert


def test_collision_risk_with_a_stopped_obstacle_ahead():
    expert = straight(others=[("obstacle", [130.0, 4.0])])
    assert expert.collision_risk(("control", 0.0, 0.0))  # 30 m in 2 s at 15 m/s
    assert not expert.collision_risk(("control", -5.0, 0.0))  # stops in 22.5 m
    keep = np.array([[7.5 * k, 0.0] for k in range(1, 7)])
    assert expert.collision_risk(("trajectory", keep, 0.5))
    stop = np.array([[min(7.5 * k, 20.0), 0.0] for k in range(1, 7)])
    assert not expert.collision_risk(("trajectory", stop, 0.5))


def test_collision_risk_with_a_car_alongside():
    expert = straight(others=[lambda road: Vehicle(road, [100.0, 8.0], speed=15.0)])
    assert not expert.collision_risk(("control", 0.0, 0.0))
    change = np.array([[7.5 * k, min(2.0 * k, 4.0)] for k in range(1, 7)])  # into the right lane
    assert expert.collision_risk(("trajectory", change, 0.5))
    assert expert.collision_risk(("control", 0.0, 0.05))  # steering right into it


def test_collision_risk_ignores_a_car_running_into_us_from_behind():
    expert = straight(others=[lambda road: Vehicle(road, [85.0, 4.0], speed=25.0)])
    assert not expert.collision_risk(("control", 0.0, 0.0))
    with pytest.raises(ValueError, match="plan must be"):
        expert.collision_risk(("teleport",))


def _run(env, expert, steps=400):
    expert.reset(env, env.tracker)
    trace = []
    for _ in range(steps):
        out = expert.act(env)
        trace.append((env.time, env.vehicle.speed, out.acceleration, out.reason, np.array(env.vehicle.position)))
        _, _, terminated, truncated, _ = env.step(out.action)
        if terminated or truncated:
            break
    return env.route_log, trace


def test_expert_brakes_for_a_hard_braking_leader():
    env = make_env("hard_brake", "test").unwrapped
    env.reset(seed=1_000_002)
    log, trace = _run(env, Expert())
    assert log.ended == "completed" and not log.infractions
    assert min(a for _, _, a, _, _ in trace) <= -3.0


def _clear_junction(name, seed=1_000_000):
    env = make_env(name, "test").unwrapped
    env.reset(seed=seed)
    env.road.vehicles = [env.vehicle]
    return env


def test_expert_gives_way_to_a_priority_vehicle():
    env = _clear_junction("intersection")
    lane = env.road.network.get_lane(("o0", "ir0", 0))
    s_ego = lane.local_coordinates(env.vehicle.position)[0]
    t_arrive = (100 - s_ego) / 8.0
    npc = NPCVehicle.make_on_lane(env.road, ("o1", "ir1", 0), 100 - 9.0 * t_arrive, 9.0)
    npc.plan_route_to("o3")  # straight across the ego's path, with priority
    env.road.vehicles.append(npc)
    expert = Expert()
    expert.reset(env, env.tracker)
    ego_in, npc_across, gave_way = None, None, False
    for _ in range(200):
        out = expert.act(env)
        gave_way |= out.reason == "give-way"
        env.step(out.action)
        if ego_in is None and env.vehicle.position[1] < 11.0:
            ego_in = env.time
        if npc_across is None and npc.position[0] > 4.0:
            npc_across = env.time
        if env.monitor.done:
            break
    assert gave_way and env.route_log.ended == "completed" and not env.route_log.infractions
    assert npc_across is not None and ego_in is not None and npc_across < ego_in


def test_expert_stops_at_a_red_light():
    env = _clear_junction("traffic_light")
    env.road.stop_lines = [StopLine(("o0", "ir0", 0), 99.0, "light", green=0.0, yellow=0.0, red=1000.0)]
    log, trace = _run(env, Expert(), steps=100)
    lane = env.road.network.get_lane(("o0", "ir0", 0))
    front = lane.local_coordinates(env.vehicle.position)[0] + env.vehicle.LENGTH / 2
    assert front < 99.0 and env.vehicle.speed < 0.2 and not log.infractions


def test_expert_stops_fully_at_a_stop_line_then_goes():
    env = _clear_junction("stop_sign")
    log, trace = _run(env, Expert())
    assert log.ended == "completed" and not log.infractions
    assert any(reason == "stop-sign" for _, _, _, reason, _ in trace)
    assert min(v for _, v, _, _, _ in trace) < 0.3  # a full stop, in an empty junction


def test_expert_changes_lanes_to_take_the_exit():
    for seed in range(1_000_000, 1_000_008):
        env = make_env("exit", "test").unwrapped
        env.reset(seed=seed)
        if env.route_log.commands.count("ChangeLaneRight") >= 2:
            break
    log, trace = _run(env, Expert())
    assert log.ended == "completed" and not log.infractions
    assert env.tracker.route.legs[-1].edge == ("2", "exit") and env.tracker.leg == 2


def test_bins_are_the_papers_and_round_trip():
    assert list(THROTTLE_BINS) == [0, 0.3, 0.5, 0.7, 1.0] and list(BRAKE_BINS) == [0, 1] and len(STEER_BINS) == 9
    for bins in [(0, 0, 4), (3, 0, 0), (0, 1, 8), (4, 0, 6)]:
        assert to_bins(from_bins(bins)) == bins
    c = from_physical(1.0, 0.05, 20.0)
    a = to_action(c, 20.0)
    assert a[0] == pytest.approx(1.0 / 5.0) and a[1] == pytest.approx(0.05 / (np.pi / 4))
    assert to_bins(Control(0.0, 1.0, 0.0))[1] == 1 and to_bins(from_physical(-4.5, 0, 10))[1] == 1
    assert to_bins(from_physical(-2.0, 0, 10))[1] == 0


class UncachedExpert(Expert):
    """The expert recomputing every path, leader and speed target at each query (no per-step cache)."""

    def _path(self, lane_id):
        return self._lanes_ahead(lane_id)

    def _once(self, fn, lanes, *args):
        return fn(lanes, *args)


@pytest.mark.parametrize("name", ["obstacle_overtake", "roundabout"])
def test_the_per_step_cache_changes_no_decision(name):
    """What the expert computes once per step (paths, leaders, speed targets) gives the same actions,
    bit for bit, as recomputing it at every query — on a route with a lane change and one with yielding."""
    traces = []
    for expert in (Expert(), UncachedExpert()):
        env = make_env(name, "val").unwrapped
        env.reset(seed=400_001)
        expert.reset(env, env.tracker)
        steps = []
        for _ in range(150):
            out = expert.act(env)
            steps.append((*out.action, out.reason, expert.target_lane))
            _, _, terminated, truncated, _ = env.step(out.action)
            if terminated or truncated:
                break
        traces.append(steps)
    assert traces[0] == traces[1] and len(traces[0]) > 50
    lanes, reasons = {s[-1] for s in traces[0]}, {s[-2] for s in traces[0]}
    assert len(lanes) > 1 or "give-way" in reasons  # the route exercised the lane choice or the yielding


def test_the_decision_trace_reports_passing_and_giving_way_and_changes_nothing():
    """``Expert(trace=…)``: every pass / give-way decision with whether the policy's view alone
    leads to it; the expert drives exactly as without the hook (one route of each kind)."""
    import numpy as np

    from takead.actors.decisions import summary, trace_routes
    from takead.actors.expert import Expert
    from takead.config import ObservationConfig
    from takead.scenarios import make_env, split_routes

    def actions(spec, trace=None):
        env = make_env(spec, perception={}).unwrapped
        env.reset(seed=spec.seed)
        expert = Expert(trace=trace)
        expert.reset(env, env.tracker)
        out, done = [], False
        while not done:
            a = expert.act(env).action
            out.append(np.asarray(a).tolist())
            _, _, terminated, truncated, _ = env.step(a)
            done = terminated or truncated
        return out

    passing, junction = split_routes("val", "two_way_overtake")[0], split_routes("val", "intersection")[0]
    seen = []
    assert actions(passing, seen.append) == actions(passing)
    assert {d.kind for d in seen} == {"pass"} and any(d.go for d in seen)
    box = ObservationConfig()
    for d in seen:  # a wait is in view exactly when an oncoming vehicle is inside the box's front
        assert d.in_view == (d.go or d.nearest <= box.front) and d.nearest > -5  # from 5 m behind on
    narrow = trace_routes([junction], view=ObservationConfig(front=5.0, back=5.0, side=2.0))
    wide = trace_routes([junction])
    assert [d.go for d in narrow] == [d.go for d in wide] and {d.kind for d in wide} == {"give-way"}
    assert summary(narrow)["give-way"]["waits_not_in_view"] >= summary(wide)["give-way"]["waits_not_in_view"]
    assert summary(wide)["give-way"]["waits"] > 0  # the route has a busy crossing to wait at
