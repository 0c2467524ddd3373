"""Scenario builders at junctions and signs: giving way (intersections, roundabouts, an emergency
vehicle), traffic lights, stop signs, speed limits."""

from __future__ import annotations

import numpy as np
from highway_env.envs.intersection_env import IntersectionEnv
from highway_env.envs.roundabout_env import RoundaboutEnv
from highway_env.road.lane import StraightLane

from takead.road.route import LEFT, RIGHT, STRAIGHT, Leg, Route
from takead.road.traffic import EmergencyVehicle, ScenarioRoad, StopLine
from takead.scenarios.building import add_npc, fill_traffic, place_ego, scenario_road, straight_network
from takead.scenarios.types import Params, Setup

# -- Give way --------------------------------------------------------------------------------------
TURNS = {"left": (1, LEFT), "right": (3, RIGHT), "straight": (2, STRAIGHT)}


def _intersection(env, yielding: bool = True) -> ScenarioRoad:
    IntersectionEnv._make_road(env)  # highway-env's 4-way intersection geometry and priorities
    return scenario_road(env, env.road.network, yielding=yielding)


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
                add_npc(road, (f"o{k}", f"ir{k}", 0), s, speed, destination=f"o{dest}")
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
    ego = place_ego(env, road, ("o0", "ir0", 0), ego_s, 8.0)
    return Setup(road, ego, _junction_route(road.network, turn, ego_s), duration=32.0)


RING = [("se", "ex"), ("ex", "ee"), ("ee", "nx"), ("nx", "ne"), ("ne", "wx"), ("wx", "we"), ("we", "sx"), ("sx", "se")]
EXITS = {"right": ("exs", "exr", 1, RIGHT), "straight": ("nxs", "nxr", 3, STRAIGHT), "left": ("wxs", "wxr", 5, LEFT)}


def roundabout(env, p: Params) -> Setup:
    """Roundabout entry: give way to the circulating traffic, then take the given exit."""
    RoundaboutEnv._make_road(env)  # highway-env's roundabout geometry
    net = env.road.network
    for (a, b, _), lane in net.lanes_dict().items():
        lane.speed_limit = 15.0 if isinstance(lane, StraightLane) else 12.0
    road = scenario_road(env, net)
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
                add_npc(road, (*RING[k], int(rng.integers(2))), length - back, speed,
                        destination=str(rng.choice(["exr", "nxr", "wxr", "sxr"])))
                break
            back, k = back - length, k - 1
        t += rng.uniform(1.5, 4.0)
    for start in ("eer", "ner", "wer"):
        if rng.random() < 0.6:
            add_npc(road, (start, start[:2] + "s", 0), float(rng.uniform(60, 115)), float(rng.uniform(8, 11)),
                    destination=str(rng.choice(["exr", "nxr", "wxr", "sxr"])))
    kept = []  # keep the spawn clear of overlaps
    for v in road.vehicles:
        if all(np.linalg.norm(v.position - w.position) >= 8 for w in kept):
            kept.append(v)
    road.vehicles = kept
    ego = place_ego(env, road, ("ser", "ses", 0), ego_s, p.uniform("ego_speed", (8, 10)))
    route = Route(net, legs, start_s=ego_s, end_s=40.0)
    return Setup(road, ego, route, duration=35.0)


def emergency_vehicle(env, p: Params) -> Setup:
    """An emergency vehicle approaches fast from behind in the ego's lane: let it through."""
    lanes = p.integer("lanes", (2, 3))
    limit = 30.0
    net = straight_network(lanes, 1000, limit)
    road = scenario_road(env, net)
    rng = p.rng
    v = p.uniform("speed", (20, 25), (19, 26))
    ego_lane, ego_s = p.integer("ego_lane", (0, lanes - 1)), 150.0
    ev_gap = p.uniform("ev_gap", (60, 100), (50, 90))
    add_npc(road, ("a", "b", ego_lane), ego_s - ev_gap, v + p.uniform("ev_dv", (8, 12)), target=38.0, cls=EmergencyVehicle)
    add_npc(road, ("a", "b", ego_lane), ego_s + p.uniform("leader_gap", (60, 100)), v, lane_change=False)
    others = [i for i in range(lanes) if i != ego_lane]
    fill_traffic(road, rng, ("a", "b"), others, ego_s - 100, ego_s + 400,
                 p.uniform("gap", (40, 70), (35, 65)) * np.array([0.8, 1.2]), (0.85 * v, v),
                 avoid=[(i, ego_s, 15) for i in others])
    ego = place_ego(env, road, ("a", "b", ego_lane), ego_s, v)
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
    ego = place_ego(env, road, ("o0", "ir0", 0), ego_s, 8.0)
    return Setup(road, ego, _junction_route(road.network, turn, ego_s), duration=45.0)


def stop_sign(env, p: Params) -> Setup:
    """A stop line: stop fully, then give way to the priority traffic before crossing."""
    road = _intersection(env)
    road.stop_lines.append(StopLine(("o0", "ir0", 0), 98.0, "stop"))
    ego_s = p.uniform("ego_s", (45, 75), (40, 75))
    turn = p.choice("turn", tuple(TURNS))
    arrival = (100 - ego_s) / 7.0 + 2.0
    _cross_traffic(road, p.rng, (1, 3), arrival, (-2.0, 3.0))
    ego = place_ego(env, road, ("o0", "ir0", 0), ego_s, 8.0)
    return Setup(road, ego, _junction_route(road.network, turn, ego_s), duration=40.0)


def speed_limit(env, p: Params) -> Setup:
    """Speed-limit zones: the limit changes along the road; speeding is an infraction."""
    limits = [p.uniform("limit_0", (24, 30), (22, 30)), p.uniform("limit_1", (11, 15), (10, 15)),
              p.uniform("limit_2", (18, 24), (17, 25)), p.uniform("limit_3", (10, 14), (9, 14))]
    nodes = ["a", "b", "c", "d", "e"]
    net, x = None, 0.0
    lengths = [p.uniform(f"zone_{i}", (130, 180), (120, 170)) for i in range(4)]
    for i in range(4):
        net = straight_network(2, lengths[i], limits[i], (nodes[i], nodes[i + 1]), start=x, net=net)
        x += lengths[i]
    road = scenario_road(env, net)
    rng = p.rng
    ego_lane, ego_s = p.integer("ego_lane", (0, 1)), 20.0
    for i in range(4):
        # sparse traffic that keeps its lane (lane changes at zone boundaries jam highway-env's MOBIL)
        fill_traffic(road, rng, (nodes[i], nodes[i + 1]), range(2), 0, lengths[i], (60, 100),
                     (0.75 * limits[i], 0.9 * limits[i]), avoid=[(ego_lane, ego_s, 15)] if i == 0 else (), lane_change=False)
    ego = place_ego(env, road, ("a", "b", ego_lane), ego_s, 0.9 * limits[0])
    legs = [Leg((nodes[i], nodes[i + 1])) for i in range(4)]
    route = Route(net, legs, start_s=ego_s, end_s=lengths[3] - 10)
    return Setup(road, ego, route, duration=sum(n / (0.75 * v) for n, v in zip(lengths, limits)) + 10)
