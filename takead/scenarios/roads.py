"""Scenario builders on multi-lane roads: merging, exits, cut-ins, overtaking, emergency braking."""

from __future__ import annotations

import numpy as np
from highway_env.road.lane import CircularLane, LineType, SineLane, StraightLane
from highway_env.road.road import RoadNetwork
from highway_env.vehicle.objects import Obstacle

from takead.road.route import RIGHT, Leg, Route
from takead.road.traffic import CrossingAgent
from takead.scenarios.building import W, add_npc, fill_traffic, place_ego, scenario_road, straight_network
from takead.scenarios.types import Event, Params, Setup


# -- Merging ---------------------------------------------------------------------------------------
def merge(env, p: Params) -> Setup:
    """On-ramp merge: the ego comes up a ramp and must merge into the highway traffic."""
    lanes = p.integer("lanes", (2, 3))
    limit = p.uniform("speed_limit", (22, 28), (20, 30))
    before, converge, merge_len = 150.0, 80.0, p.uniform("merge_length", (90, 120), (80, 110))
    x_b, x_c = before + converge, before + converge + merge_len
    net = straight_network(lanes, x_b, limit, ("a", "b"))
    straight_network(lanes + 1, merge_len, limit, ("b", "c"), start=x_b, net=net)
    straight_network(lanes, 500.0, limit, ("c", "d"), start=x_c, net=net)
    c, n = LineType.CONTINUOUS_LINE, LineType.NONE
    amplitude, y_ramp = 3.25, W * lanes + 6.5
    ljk = StraightLane([0, y_ramp], [before, y_ramp], line_types=[c, c], forbidden=True, speed_limit=20)
    lkb = SineLane(ljk.position(before, -amplitude), ljk.position(x_b, -amplitude), amplitude,
                   2 * np.pi / (2 * converge), np.pi / 2, line_types=[c, c], forbidden=True, speed_limit=20)
    net.add_lane("j", "k", ljk)
    net.add_lane("k", "b", lkb)
    net.graph["b"]["c"][lanes].line_types = [n, c]
    road = scenario_road(env, net)
    road.objects.append(Obstacle(road, net.get_lane(("b", "c", lanes)).position(merge_len, 0)))
    rng = p.rng
    fill_traffic(road, rng, ("a", "b"), range(lanes), 0, x_b, p.uniform("gap", (30, 55), (28, 50)) * np.array([0.8, 1.2]),
                 (0.75 * limit, 0.9 * limit))
    fill_traffic(road, rng, ("c", "d"), range(lanes), 0, 150, (35, 60), (0.75 * limit, 0.9 * limit))
    ego = place_ego(env, road, ("j", "k", 0), p.uniform("ego_s", (30, 70)), p.uniform("ego_speed", (15, 19)))
    route = Route(net, [Leg(("j", "k")), Leg(("k", "b")), Leg(("b", "c"), lanes=tuple(range(lanes - 1, -1, -1))),
                        Leg(("c", "d"))],
                  start_s=ego.lane.local_coordinates(ego.position)[0], end_s=150.0)
    return Setup(road, ego, route, duration=35.0)


def exit_(env, p: Params) -> Setup:
    """Highway exit: the ego must reach the exit lane on the right and take the exit."""
    lanes = p.integer("lanes", (2, 3))
    limit = p.uniform("speed_limit", (24, 28), (22, 30))
    x_exit = p.uniform("exit_position", (260, 340), (240, 320))
    exit_length = 100.0
    net = straight_network(lanes, x_exit, limit, ("0", "1"))
    straight_network(lanes + 1, exit_length, limit, ("1", "2"), start=x_exit, net=net)
    straight_network(lanes, 400, limit, ("2", "3"), start=x_exit + exit_length, net=net)
    start = np.array([x_exit + exit_length, lanes * W])
    radius = 150.0
    net.add_lane("2", "exit", CircularLane(start + [0, radius], radius, 3 * np.pi / 2, 2 * np.pi,
                                           forbidden=True, speed_limit=20))
    road = scenario_road(env, net)
    rng = p.rng
    ego_lane = p.integer("ego_lane", (0, lanes - 1))
    ego_s = p.uniform("ego_s", (20, 50))
    fill_traffic(road, rng, ("0", "1"), range(lanes), 0, ego_s + 260, p.uniform("gap", (30, 50), (25, 45)) * np.array([0.8, 1.2]),
                 (0.7 * limit, 0.9 * limit), avoid=[(ego_lane, ego_s, 18)], destination="3")
    ego = place_ego(env, road, ("0", "1", ego_lane), ego_s, p.uniform("ego_speed", (20, 24)))
    route = Route(net, [Leg(("0", "1"), lanes=(lanes - 1,)), Leg(("1", "2"), lanes=(lanes,)),
                        Leg(("2", "exit"), command=RIGHT)], start_s=ego_s, end_s=60.0)
    return Setup(road, ego, route, duration=(x_exit + 160 - ego_s) / 18 + 12)


def cut_in(env, p: Params) -> Setup:
    """Another vehicle cuts into the ego's lane ahead and settles at a lower speed."""
    limit = 30.0
    net = straight_network(3, 800, limit)
    road = scenario_road(env, net)
    rng = p.rng
    v = p.uniform("ego_speed", (20, 26), (19, 27))
    ego_s = 60.0
    side = p.choice("side", (0, 2))
    cutter = add_npc(road, ("a", "b", side), ego_s + p.uniform("start_gap", (25, 45), (22, 42)), v - p.uniform("dv", (0, 3)),
                     lane_change=False)
    fill_traffic(road, rng, ("a", "b"), [2 - side], ego_s - 60, ego_s + 300, (35, 60), (0.7 * v, v),
                 avoid=[(2 - side, ego_s, 15)])
    add_npc(road, ("a", "b", 1), ego_s + 90, v, lane_change=False)
    ego = place_ego(env, road, ("a", "b", 1), ego_s, v)
    gap, slow = p.uniform("cut_gap", (10, 20), (9, 18)), p.uniform("slow_down", (2, 6), (3, 7))

    def cut(env):
        cutter.target_lane_index = ("a", "b", 1)
        cutter.target_speed = max(v - slow, 8.0)

    route = Route(net, [Leg(("a", "b"))], start_s=ego_s, end_s=ego_s + 450)
    return Setup(road, ego, route, duration=32.0, events=[Event(lambda e: _ahead(e, cutter) <= gap or e.time > 8, cut)])


def _ahead(env, vehicle) -> float:
    """Bumper gap from the ego to ``vehicle`` along the (straight) road [m]."""
    return float(vehicle.position[0] - env.vehicle.position[0] - (vehicle.LENGTH + env.vehicle.LENGTH) / 2)


# -- Overtaking ------------------------------------------------------------------------------------
def obstacle_overtake(env, p: Params) -> Setup:
    """A stopped obstacle or a very slow vehicle blocks the ego's lane on a multi-lane road."""
    lanes = p.integer("lanes", (2, 3))
    limit = p.uniform("speed_limit", (22, 28), (20, 30))
    net = straight_network(lanes, 800, limit)
    road = scenario_road(env, net)
    rng = p.rng
    ego_lane, ego_s = p.integer("ego_lane", (0, lanes - 1)), 40.0
    x_obs = ego_s + p.uniform("obstacle_distance", (80, 140), (70, 130))
    if p.choice("kind", ("stopped", "slow")) == "stopped":
        road.objects.append(Obstacle(road, net.get_lane(("a", "b", ego_lane)).position(x_obs, 0)))
    else:
        add_npc(road, ("a", "b", ego_lane), x_obs, p.uniform("slow_speed", (4, 7), (3, 7)), lane_change=False)
    others = [i for i in range(lanes) if i != ego_lane]
    fill_traffic(road, rng, ("a", "b"), others, ego_s - 40, ego_s + 350,
                 p.uniform("gap", (35, 60), (30, 55)) * np.array([0.8, 1.2]), (0.7 * limit, 0.9 * limit),
                 avoid=[(i, ego_s, 15) for i in others])
    ego = place_ego(env, road, ("a", "b", ego_lane), ego_s, p.uniform("ego_speed", (18, 23)))
    route = Route(net, [Leg(("a", "b"))], start_s=ego_s, end_s=ego_s + 480)
    return Setup(road, ego, route, duration=40.0)


def two_way_overtake(env, p: Params) -> Setup:
    """An obstacle in the ego's lane on a two-way road: pass it in a gap of the oncoming traffic."""
    limit = p.uniform("speed_limit", (13, 16), (12, 17))
    length = 600.0
    s_, c, n = LineType.STRIPED, LineType.CONTINUOUS_LINE, LineType.NONE
    net = RoadNetwork()
    net.add_lane("a", "b", StraightLane([0, W], [length, W], line_types=[n, c], speed_limit=limit))
    net.add_lane("b", "a", StraightLane([length, 0], [0, 0], line_types=[s_, c], speed_limit=limit))
    road = scenario_road(env, net)
    rng = p.rng
    ego_s = 20.0
    x_obs = ego_s + p.uniform("obstacle_distance", (60, 100), (50, 90))
    if p.choice("kind", ("stopped", "slow")) == "stopped":
        road.objects.append(Obstacle(road, net.get_lane(("a", "b", 0)).position(x_obs, 0)))
    else:
        add_npc(road, ("a", "b", 0), x_obs, p.uniform("slow_speed", (2, 4), (2, 5)), lane_change=False)
    fill_traffic(road, rng, ("b", "a"), [0], 0, length, p.uniform("oncoming_gap", (80, 180), (70, 170)) * np.array([0.7, 1.3]),
                 (0.7 * limit, 0.95 * limit), lane_change=False)
    ego = place_ego(env, road, ("a", "b", 0), ego_s, p.uniform("ego_speed", (9, 12)))
    route = Route(net, [Leg(("a", "b"))], start_s=ego_s, end_s=ego_s + 360)
    return Setup(road, ego, route, duration=50.0)


# -- Emergency brake -------------------------------------------------------------------------------
def _multi_lane(env, p: Params, speed_train, speed_test):
    """A straight 2–3 lane road at 30 m/s, a traffic speed and the ego's lane."""
    lanes = p.integer("lanes", (2, 3))
    net = straight_network(lanes, 800, 30.0)
    v = p.uniform("speed", speed_train, speed_test)
    return lanes, net, scenario_road(env, net), v, p.integer("ego_lane", (0, lanes - 1))


def hard_brake(env, p: Params) -> Setup:
    """The leading vehicle brakes hard to a standstill, waits, and drives on."""
    lanes, net, road, v, ego_lane = _multi_lane(env, p, (20, 26), (18, 27))
    rng, ego_s = p.rng, 60.0
    leader = add_npc(road, ("a", "b", ego_lane), ego_s + p.uniform("gap", (25, 38), (22, 36)), v, lane_change=False)
    others = [i for i in range(lanes) if i != ego_lane]
    fill_traffic(road, rng, ("a", "b"), others, ego_s - 60, ego_s + 300, (30, 50), (0.85 * v, 1.05 * v),
                 avoid=[(i, ego_s, 12) for i in others])
    ego = place_ego(env, road, ("a", "b", ego_lane), ego_s, v)
    t_brake, decel = p.uniform("brake_time", (2, 6)), p.uniform("deceleration", (4.5, 6.5), (5.0, 7.0))
    t_go = t_brake + v / decel + p.uniform("standstill", (2, 4))

    def brake(env):
        leader.forced_acceleration = -decel

    def go(env):
        leader.forced_acceleration = None

    route = Route(net, [Leg(("a", "b"))], start_s=ego_s, end_s=ego_s + 420)
    return Setup(road, ego, route, duration=40.0,
                 events=[Event(lambda e: e.time >= t_brake, brake), Event(lambda e: e.time >= t_go, go)])


def sudden_cut_in(env, p: Params) -> Setup:
    """A vehicle cuts in close ahead and brakes."""
    lanes, net, road, v, ego_lane = _multi_lane(env, p, (18, 25), (17, 26))
    rng, ego_s = p.rng, 60.0
    side = ego_lane - 1 if ego_lane == lanes - 1 else ego_lane + 1
    cutter = add_npc(road, ("a", "b", side), ego_s + p.uniform("start_gap", (14, 24), (13, 22)), v - p.uniform("dv", (0, 2)),
                     lane_change=False)
    ego = place_ego(env, road, ("a", "b", ego_lane), ego_s, v)
    others = [i for i in range(lanes) if i not in (ego_lane, side)]
    fill_traffic(road, rng, ("a", "b"), others, ego_s - 60, ego_s + 300, (30, 50), (0.85 * v, v),
                 avoid=[(i, ego_s, 12) for i in others])
    gap, decel = p.uniform("cut_gap", (6, 12), (5, 11)), p.uniform("deceleration", (2.5, 4.0), (3.0, 4.5))
    cut_at = {}

    def cut(env):
        cut_at["t"] = env.time
        cutter.target_lane_index = ("a", "b", ego_lane)
        cutter.target_speed = v - 6

    def brake(env):
        cutter.forced_acceleration = -decel

    def release(env):
        cutter.forced_acceleration = None

    route = Route(net, [Leg(("a", "b"))], start_s=ego_s, end_s=ego_s + 400)
    return Setup(road, ego, route, duration=32.0, events=[
        Event(lambda e: _ahead(e, cutter) <= gap or e.time > 6, cut),
        Event(lambda e: "t" in cut_at and e.time >= cut_at["t"] + 1.2, brake),
        Event(lambda e: "t" in cut_at and e.time >= cut_at["t"] + 3.2, release)])


def obstacle_appear(env, p: Params) -> Setup:
    """A pedestrian steps out from behind a parked car into the ego's lane."""
    limit = p.uniform("speed_limit", (13, 16), (12, 17))
    net = straight_network(2, 600, limit)
    road = scenario_road(env, net)
    ego_s = 20.0
    v = p.uniform("ego_speed", (0.85 * limit, 0.95 * limit))
    x_park = ego_s + p.uniform("parked_distance", (80, 130), (70, 120))
    road.objects.append(Obstacle(road, [x_park, 2 * W + 0.2]))
    ttc = p.uniform("time_to_collision", (2.2, 3.4), (2.0, 3.2))
    y0 = 2 * W - 0.8
    speed = (y0 - W) / ttc * p.uniform("walk_factor", (0.8, 1.2))
    walker = CrossingAgent(road, [x_park + 4.0, y0], -np.pi / 2, walk_speed=speed, walk_distance=y0 + 6.5)
    road.vehicles.append(walker)
    ego = place_ego(env, road, ("a", "b", 1), ego_s, v)

    def close(env):
        return walker.position[0] - env.vehicle.position[0] - env.vehicle.LENGTH / 2 <= env.vehicle.speed * ttc

    route = Route(net, [Leg(("a", "b"))], start_s=ego_s, end_s=ego_s + 300)
    return Setup(road, ego, route, duration=40.0, events=[Event(close, lambda e: walker.start())])
