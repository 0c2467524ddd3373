"""The scenario types of the suite: road, traffic, ego, route and scripted events of each.

Roads are built from highway-env's lanes (and its intersection and roundabout geometry);
every random choice comes from the env's seeded generator through :class:`Params`, whose ranges
differ between the train and the test split.
"""

from __future__ import annotations

import numpy as np
from highway_env.envs.intersection_env import IntersectionEnv
from highway_env.envs.roundabout_env import RoundaboutEnv
from highway_env.road.lane import CircularLane, LineType, SineLane, StraightLane
from highway_env.road.road import RoadNetwork
from highway_env.vehicle.objects import Obstacle

from takead.road.route import LEFT, RIGHT, STRAIGHT, Leg, Route
from takead.road.traffic import CrossingAgent, EmergencyVehicle, NPCVehicle, ScenarioRoad, StopLine
from takead.scenarios.types import Event, Params, ScenarioType, Setup

W = StraightLane.DEFAULT_WIDTH  # 4 m


# -- helpers ---------------------------------------------------------------------------------------
def _road(env, network, yielding: bool = False) -> ScenarioRoad:
    return ScenarioRoad(network, np_random=env.np_random, yielding=yielding,
                        record_history=env.config["show_trajectories"])


def _ego(env, road, lane_index, s: float, speed: float):
    lane = road.network.get_lane(lane_index)
    ego = env.action_type.vehicle_class(road, lane.position(s, 0.0), lane.heading_at(s), speed)
    road.vehicles.append(ego)
    return ego


def _npc(road, lane_index, s: float, speed: float, target: float | None = None, cls=NPCVehicle,
         lane_change: bool = True, destination: str | None = None):
    v = cls.make_on_lane(road, lane_index, s, speed)
    v.target_speed = speed if target is None else target
    v.enable_lane_change = lane_change and cls is not EmergencyVehicle
    if destination is not None:
        v.plan_route_to(destination)
    road.vehicles.append(v)
    return v


def _fill(road, rng, edge, lane_ids, s_from, s_to, gap, speed, avoid=(), **kw) -> None:
    """Place traffic along ``edge`` with random gaps, keeping clear of ``avoid`` = (lane, s, radius)."""
    for lane_id in lane_ids:
        s = s_from + rng.uniform(0, gap[1])
        while s < s_to:
            if all(lane != lane_id or abs(s - a_s) > r for lane, a_s, r in avoid):
                _npc(road, (*edge, lane_id), s, float(rng.uniform(*speed)), **kw)
            s += rng.uniform(*gap)


def _straight(lanes: int, length: float, speed_limit: float, nodes=("a", "b"), start: float = 0.0, net=None):
    return RoadNetwork.straight_road_network(lanes, start=start, length=length, speed_limit=speed_limit,
                                             nodes_str=nodes, net=net)


# -- Merging ---------------------------------------------------------------------------------------
def merge(env, p: Params) -> Setup:
    """On-ramp merge: the ego comes up a ramp and must merge into the highway traffic."""
    lanes = p.integer("lanes", (2, 3))
    limit = p.uniform("speed_limit", (22, 28), (20, 30))
    before, converge, merge_len = 150.0, 80.0, p.uniform("merge_length", (90, 120), (80, 110))
    x_b, x_c = before + converge, before + converge + merge_len
    net = _straight(lanes, x_b, limit, ("a", "b"))
    _straight(lanes + 1, merge_len, limit, ("b", "c"), start=x_b, net=net)
    _straight(lanes, 500.0, limit, ("c", "d"), start=x_c, net=net)
    c, n = LineType.CONTINUOUS_LINE, LineType.NONE
    amplitude, y_ramp = 3.25, W * lanes + 6.5
    ljk = StraightLane([0, y_ramp], [before, y_ramp], line_types=[c, c], forbidden=True, speed_limit=20)
    lkb = SineLane(ljk.position(before, -amplitude), ljk.position(x_b, -amplitude), amplitude,
                   2 * np.pi / (2 * converge), np.pi / 2, line_types=[c, c], forbidden=True, speed_limit=20)
    net.add_lane("j", "k", ljk)
    net.add_lane("k", "b", lkb)
    net.graph["b"]["c"][lanes].line_types = [n, c]
    road = _road(env, net)
    road.objects.append(Obstacle(road, net.get_lane(("b", "c", lanes)).position(merge_len, 0)))
    rng = p.rng
    _fill(road, rng, ("a", "b"), range(lanes), 0, x_b, p.uniform("gap", (30, 55), (28, 50)) * np.array([0.8, 1.2]),
          (0.75 * limit, 0.9 * limit))
    _fill(road, rng, ("c", "d"), range(lanes), 0, 150, (35, 60), (0.75 * limit, 0.9 * limit))
    ego = _ego(env, road, ("j", "k", 0), p.uniform("ego_s", (30, 70)), p.uniform("ego_speed", (15, 19)))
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
    net = _straight(lanes, x_exit, limit, ("0", "1"))
    _straight(lanes + 1, exit_length, limit, ("1", "2"), start=x_exit, net=net)
    _straight(lanes, 400, limit, ("2", "3"), start=x_exit + exit_length, net=net)
    start = np.array([x_exit + exit_length, lanes * W])
    radius = 150.0
    net.add_lane("2", "exit", CircularLane(start + [0, radius], radius, 3 * np.pi / 2, 2 * np.pi,
                                           forbidden=True, speed_limit=20))
    road = _road(env, net)
    rng = p.rng
    ego_lane = p.integer("ego_lane", (0, lanes - 1))
    ego_s = p.uniform("ego_s", (20, 50))
    _fill(road, rng, ("0", "1"), range(lanes), 0, ego_s + 260, p.uniform("gap", (30, 50), (25, 45)) * np.array([0.8, 1.2]),
          (0.7 * limit, 0.9 * limit), avoid=[(ego_lane, ego_s, 18)], destination="3")
    ego = _ego(env, road, ("0", "1", ego_lane), ego_s, p.uniform("ego_speed", (20, 24)))
    route = Route(net, [Leg(("0", "1"), lanes=(lanes - 1,)), Leg(("1", "2"), lanes=(lanes,)),
                        Leg(("2", "exit"), command=RIGHT)], start_s=ego_s, end_s=60.0)
    return Setup(road, ego, route, duration=(x_exit + 160 - ego_s) / 18 + 12)


def cut_in(env, p: Params) -> Setup:
    """Another vehicle cuts into the ego's lane ahead and settles at a lower speed."""
    limit = 30.0
    net = _straight(3, 800, limit)
    road = _road(env, net)
    rng = p.rng
    v = p.uniform("ego_speed", (20, 26), (19, 27))
    ego_s = 60.0
    side = p.choice("side", (0, 2))
    cutter = _npc(road, ("a", "b", side), ego_s + p.uniform("start_gap", (25, 45), (22, 42)), v - p.uniform("dv", (0, 3)),
                  lane_change=False)
    _fill(road, rng, ("a", "b"), [2 - side], ego_s - 60, ego_s + 300, (35, 60), (0.7 * v, v), avoid=[(2 - side, ego_s, 15)])
    _npc(road, ("a", "b", 1), ego_s + 90, v, lane_change=False)
    ego = _ego(env, road, ("a", "b", 1), ego_s, v)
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
    net = _straight(lanes, 800, limit)
    road = _road(env, net)
    rng = p.rng
    ego_lane, ego_s = p.integer("ego_lane", (0, lanes - 1)), 40.0
    x_obs = ego_s + p.uniform("obstacle_distance", (80, 140), (70, 130))
    if p.choice("kind", ("stopped", "slow")) == "stopped":
        road.objects.append(Obstacle(road, net.get_lane(("a", "b", ego_lane)).position(x_obs, 0)))
    else:
        _npc(road, ("a", "b", ego_lane), x_obs, p.uniform("slow_speed", (4, 7), (3, 7)), lane_change=False)
    others = [i for i in range(lanes) if i != ego_lane]
    _fill(road, rng, ("a", "b"), others, ego_s - 40, ego_s + 350, p.uniform("gap", (35, 60), (30, 55)) * np.array([0.8, 1.2]),
          (0.7 * limit, 0.9 * limit), avoid=[(i, ego_s, 15) for i in others])
    ego = _ego(env, road, ("a", "b", ego_lane), ego_s, p.uniform("ego_speed", (18, 23)))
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
    road = _road(env, net)
    rng = p.rng
    ego_s = 20.0
    x_obs = ego_s + p.uniform("obstacle_distance", (60, 100), (50, 90))
    if p.choice("kind", ("stopped", "slow")) == "stopped":
        road.objects.append(Obstacle(road, net.get_lane(("a", "b", 0)).position(x_obs, 0)))
    else:
        _npc(road, ("a", "b", 0), x_obs, p.uniform("slow_speed", (2, 4), (2, 5)), lane_change=False)
    _fill(road, rng, ("b", "a"), [0], 0, length, p.uniform("oncoming_gap", (80, 180), (70, 170)) * np.array([0.7, 1.3]),
          (0.7 * limit, 0.95 * limit), lane_change=False)
    ego = _ego(env, road, ("a", "b", 0), ego_s, p.uniform("ego_speed", (9, 12)))
    route = Route(net, [Leg(("a", "b"))], start_s=ego_s, end_s=ego_s + 360)
    return Setup(road, ego, route, duration=50.0)


# -- Emergency brake -------------------------------------------------------------------------------
def _multi_lane(env, p: Params, speed_train, speed_test):
    """A straight 2–3 lane road at 30 m/s, a traffic speed and the ego's lane."""
    lanes = p.integer("lanes", (2, 3))
    net = _straight(lanes, 800, 30.0)
    v = p.uniform("speed", speed_train, speed_test)
    return lanes, net, _road(env, net), v, p.integer("ego_lane", (0, lanes - 1))


def hard_brake(env, p: Params) -> Setup:
    """The leading vehicle brakes hard to a standstill, waits, and drives on."""
    lanes, net, road, v, ego_lane = _multi_lane(env, p, (20, 26), (18, 27))
    rng, ego_s = p.rng, 60.0
    leader = _npc(road, ("a", "b", ego_lane), ego_s + p.uniform("gap", (25, 38), (22, 36)), v, lane_change=False)
    others = [i for i in range(lanes) if i != ego_lane]
    _fill(road, rng, ("a", "b"), others, ego_s - 60, ego_s + 300, (30, 50), (0.85 * v, 1.05 * v),
          avoid=[(i, ego_s, 12) for i in others])
    ego = _ego(env, road, ("a", "b", ego_lane), ego_s, v)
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
    cutter = _npc(road, ("a", "b", side), ego_s + p.uniform("start_gap", (14, 24), (13, 22)), v - p.uniform("dv", (0, 2)),
                  lane_change=False)
    ego = _ego(env, road, ("a", "b", ego_lane), ego_s, v)
    others = [i for i in range(lanes) if i not in (ego_lane, side)]
    _fill(road, rng, ("a", "b"), others, ego_s - 60, ego_s + 300, (30, 50), (0.85 * v, v), avoid=[(i, ego_s, 12) for i in others])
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
    net = _straight(2, 600, limit)
    road = _road(env, net)
    ego_s = 20.0
    v = p.uniform("ego_speed", (0.85 * limit, 0.95 * limit))
    x_park = ego_s + p.uniform("parked_distance", (80, 130), (70, 120))
    road.objects.append(Obstacle(road, [x_park, 2 * W + 0.2]))
    ttc = p.uniform("time_to_collision", (2.2, 3.4), (2.0, 3.2))
    y0 = 2 * W - 0.8
    speed = (y0 - W) / ttc * p.uniform("walk_factor", (0.8, 1.2))
    walker = CrossingAgent(road, [x_park + 4.0, y0], -np.pi / 2, walk_speed=speed, walk_distance=y0 + 6.5)
    road.vehicles.append(walker)
    ego = _ego(env, road, ("a", "b", 1), ego_s, v)

    def close(env):
        return walker.position[0] - env.vehicle.position[0] - env.vehicle.LENGTH / 2 <= env.vehicle.speed * ttc

    route = Route(net, [Leg(("a", "b"))], start_s=ego_s, end_s=ego_s + 300)
    return Setup(road, ego, route, duration=40.0, events=[Event(close, lambda e: walker.start())])


# -- Give way --------------------------------------------------------------------------------------
TURNS = {"left": (1, LEFT), "right": (3, RIGHT), "straight": (2, STRAIGHT)}


def _intersection(env, yielding: bool = True) -> ScenarioRoad:
    IntersectionEnv._make_road(env)  # highway-env's 4-way intersection geometry and priorities
    return _road(env, env.road.network, yielding=yielding)


def _junction_route(net, turn: str, ego_s: float) -> Route:
    k, command = TURNS[turn]
    return Route(net, [Leg(("o0", "ir0")), Leg(("ir0", f"il{k}"), command=command), Leg((f"il{k}", f"o{k}"))],
                 start_s=ego_s, end_s=40.0)


def _cross_traffic(road, rng, approaches, arrival: float, spread, destinations=(1, 2, 3)) -> None:
    """Vehicles on the given approaches timed to reach the junction around ``arrival`` seconds."""
    for k in approaches:
        t = arrival + rng.uniform(*spread)
        for _ in range(int(rng.integers(1, 3))):
            speed = float(rng.uniform(8, 10))
            s = 100.0 - speed * t
            if s > 5.0:
                dest = (k + int(rng.choice(destinations))) % 4
                _npc(road, (f"o{k}", f"ir{k}", 0), s, speed, destination=f"o{dest}")
            t += rng.uniform(2.5, 5.0)


def intersection(env, p: Params) -> Setup:
    """Unsignalised intersection: the crossing road has priority; the ego must give way."""
    road = _intersection(env)
    ego_s = p.uniform("ego_s", (55, 75), (50, 75))
    turn = p.choice("turn", tuple(TURNS))
    arrival = (100 - ego_s) / 8.0
    _cross_traffic(road, p.rng, (1, 3), arrival, (-1.5, 2.5))
    if p.rng.random() < 0.5:
        _cross_traffic(road, p.rng, (2,), arrival, (-1.0, 3.0))
    ego = _ego(env, road, ("o0", "ir0", 0), ego_s, 8.0)
    return Setup(road, ego, _junction_route(road.network, turn, ego_s), duration=32.0)


RING = [("se", "ex"), ("ex", "ee"), ("ee", "nx"), ("nx", "ne"), ("ne", "wx"), ("wx", "we"), ("we", "sx"), ("sx", "se")]
EXITS = {"right": ("exs", "exr", 1, RIGHT), "straight": ("nxs", "nxr", 3, STRAIGHT), "left": ("wxs", "wxr", 5, LEFT)}


def roundabout(env, p: Params) -> Setup:
    """Roundabout entry: give way to the circulating traffic, then take the given exit."""
    RoundaboutEnv._make_road(env)  # highway-env's roundabout geometry
    net = env.road.network
    for (a, b, _), lane in net.lanes_dict().items():
        lane.speed_limit = 15.0 if isinstance(lane, StraightLane) else 12.0
    road = _road(env, net)
    rng = p.rng
    ego_s = p.uniform("ego_s", (85, 110), (80, 110))
    exit_name = p.choice("exit", tuple(EXITS))
    node, far, n_ring, command = EXITS[exit_name]
    legs = [Leg(("ser", "ses")), Leg(("ses", "se"), command=command)]
    legs += [Leg(edge) for edge in RING[:n_ring]]
    legs += [Leg((RING[n_ring - 1][1], node)), Leg((node, far))]
    # Circulating traffic timed to pass the ego's entry around when the ego gets there.
    arrival = (net.get_lane(("ser", "ses", 0)).length - ego_s + 17.0) / 9.0
    t = arrival + p.uniform("first_conflict", (-1.5, 1.5), (-1.5, 1.0))
    for _ in range(p.integer("circulating", (2, 4), (2, 5))):
        speed = float(rng.uniform(8, 11))
        back, k = speed * t, len(RING) - 1  # walk back along the ring from the entry node "se"
        while back > 0 and k >= 0:
            length = net.get_lane((*RING[k], 0)).length
            if back <= length:
                _npc(road, (*RING[k], int(rng.integers(2))), length - back, speed,
                     destination=str(rng.choice(["exr", "nxr", "wxr", "sxr"])))
                break
            back, k = back - length, k - 1
        t += rng.uniform(1.5, 4.0)
    for start in ("eer", "ner", "wer"):
        if rng.random() < 0.6:
            _npc(road, (start, start[:2] + "s", 0), float(rng.uniform(60, 115)), float(rng.uniform(8, 11)),
                 destination=str(rng.choice(["exr", "nxr", "wxr", "sxr"])))
    kept = []  # keep the spawn clear of overlaps
    for v in road.vehicles:
        if all(np.linalg.norm(v.position - w.position) >= 8 for w in kept):
            kept.append(v)
    road.vehicles = kept
    ego = _ego(env, road, ("ser", "ses", 0), ego_s, p.uniform("ego_speed", (8, 10)))
    route = Route(net, legs, start_s=ego_s, end_s=40.0)
    return Setup(road, ego, route, duration=35.0)


def emergency_vehicle(env, p: Params) -> Setup:
    """An emergency vehicle approaches fast from behind in the ego's lane: let it through."""
    lanes = p.integer("lanes", (2, 3))
    limit = 30.0
    net = _straight(lanes, 1000, limit)
    road = _road(env, net)
    rng = p.rng
    v = p.uniform("speed", (20, 25), (19, 26))
    ego_lane, ego_s = p.integer("ego_lane", (0, lanes - 1)), 150.0
    ev_gap = p.uniform("ev_gap", (60, 100), (50, 90))
    _npc(road, ("a", "b", ego_lane), ego_s - ev_gap, v + p.uniform("ev_dv", (8, 12)), target=38.0, cls=EmergencyVehicle)
    _npc(road, ("a", "b", ego_lane), ego_s + p.uniform("leader_gap", (60, 100)), v, lane_change=False)
    others = [i for i in range(lanes) if i != ego_lane]
    _fill(road, rng, ("a", "b"), others, ego_s - 100, ego_s + 400, p.uniform("gap", (40, 70), (35, 65)) * np.array([0.8, 1.2]),
          (0.85 * v, v), avoid=[(i, ego_s, 15) for i in others])
    ego = _ego(env, road, ("a", "b", ego_lane), ego_s, v)
    route = Route(net, [Leg(("a", "b"))], start_s=ego_s, end_s=ego_s + 600)
    return Setup(road, ego, route, duration=40.0)


# -- Traffic sign ----------------------------------------------------------------------------------
def traffic_light(env, p: Params) -> Setup:
    """Signalised intersection: the light of the ego's approach cycles green → yellow → red."""
    road = _intersection(env)
    green, yellow = p.uniform("green", (6, 10), (5, 9)), 2.0
    phase = p.uniform("phase", (0, 2 * (green + yellow)))
    for k in range(4):
        offset = phase + (green + yellow) * (k % 2)
        road.stop_lines.append(StopLine((f"o{k}", f"ir{k}", 0), 99.0, "light", green, yellow, green + yellow, offset))
    ego_s = p.uniform("ego_s", (40, 70), (35, 70))
    turn = p.choice("turn", ("straight", "right"))
    arrival = (100 - ego_s) / 8.0
    _cross_traffic(road, p.rng, (1, 3), arrival, (-3.0, 6.0))
    if p.rng.random() < 0.5:
        _cross_traffic(road, p.rng, (2,), arrival, (-2.0, 4.0), destinations=(2, 3))
    ego = _ego(env, road, ("o0", "ir0", 0), ego_s, 8.0)
    return Setup(road, ego, _junction_route(road.network, turn, ego_s), duration=45.0)


def stop_sign(env, p: Params) -> Setup:
    """A stop line: stop fully, then give way to the priority traffic before crossing."""
    road = _intersection(env)
    road.stop_lines.append(StopLine(("o0", "ir0", 0), 98.0, "stop"))
    ego_s = p.uniform("ego_s", (45, 75), (40, 75))
    turn = p.choice("turn", tuple(TURNS))
    arrival = (100 - ego_s) / 7.0 + 2.0
    _cross_traffic(road, p.rng, (1, 3), arrival, (-2.0, 3.0))
    ego = _ego(env, road, ("o0", "ir0", 0), ego_s, 8.0)
    return Setup(road, ego, _junction_route(road.network, turn, ego_s), duration=40.0)


def speed_limit(env, p: Params) -> Setup:
    """Speed-limit zones: the limit changes along the road; speeding is an infraction."""
    limits = [p.uniform("limit_0", (24, 30), (22, 30)), p.uniform("limit_1", (11, 15), (10, 15)),
              p.uniform("limit_2", (18, 24), (17, 25)), p.uniform("limit_3", (10, 14), (9, 14))]
    nodes = ["a", "b", "c", "d", "e"]
    net, x = None, 0.0
    lengths = [p.uniform(f"zone_{i}", (130, 180), (120, 170)) for i in range(4)]
    for i in range(4):
        net = _straight(2, lengths[i], limits[i], (nodes[i], nodes[i + 1]), start=x, net=net)
        x += lengths[i]
    road = _road(env, net)
    rng = p.rng
    ego_lane, ego_s = p.integer("ego_lane", (0, 1)), 20.0
    for i in range(4):
        # sparse traffic that keeps its lane (lane changes at zone boundaries jam highway-env's MOBIL)
        _fill(road, rng, (nodes[i], nodes[i + 1]), range(2), 0, lengths[i], (60, 100),
              (0.75 * limits[i], 0.9 * limits[i]), avoid=[(ego_lane, ego_s, 15)] if i == 0 else (), lane_change=False)
    ego = _ego(env, road, ("a", "b", ego_lane), ego_s, 0.9 * limits[0])
    legs = [Leg((nodes[i], nodes[i + 1])) for i in range(4)]
    route = Route(net, legs, start_s=ego_s, end_s=lengths[3] - 10)
    return Setup(road, ego, route, duration=sum(n / (0.75 * v) for n, v in zip(lengths, limits)) + 10)


SCENARIO_TYPES = [
    ScenarioType("merge", ("merging",), "on-ramp merge into highway traffic", merge),
    ScenarioType("exit", ("merging",), "reach the exit lane and take the exit", exit_),
    ScenarioType("cut_in", ("merging", "emergency_brake"), "a vehicle cuts in ahead", cut_in),
    ScenarioType("obstacle_overtake", ("overtaking",), "stopped or slow obstacle on a multi-lane road", obstacle_overtake),
    ScenarioType("two_way_overtake", ("overtaking",), "pass an obstacle through oncoming traffic", two_way_overtake),
    ScenarioType("hard_brake", ("emergency_brake",), "the leader brakes hard to a standstill", hard_brake),
    ScenarioType("sudden_cut_in", ("emergency_brake", "merging"), "close cut-in followed by braking", sudden_cut_in),
    ScenarioType("obstacle_appear", ("emergency_brake",), "a pedestrian steps out from behind a parked car", obstacle_appear),
    ScenarioType("intersection", ("give_way",), "unsignalised intersection with priority traffic", intersection),
    ScenarioType("roundabout", ("give_way", "merging"), "roundabout entry and exit", roundabout),
    ScenarioType("emergency_vehicle", ("give_way",), "let an emergency vehicle pass", emergency_vehicle),
    ScenarioType("traffic_light", ("traffic_sign",), "signalised intersection with a changing light", traffic_light),
    ScenarioType("stop_sign", ("traffic_sign", "give_way"), "full stop at a stop line, then give way", stop_sign),
    ScenarioType("speed_limit", ("traffic_sign",), "speed-limit zones", speed_limit),
]

SCENARIOS: dict[str, ScenarioType] = {s.name: s for s in SCENARIO_TYPES}
