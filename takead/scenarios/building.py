"""What every scenario builder uses: the road, the ego, NPC traffic, straight road networks."""

from __future__ import annotations

from highway_env.road.lane import StraightLane
from highway_env.road.road import RoadNetwork

from takead.road.traffic import EmergencyVehicle, NPCVehicle, ScenarioRoad

W = StraightLane.DEFAULT_WIDTH  # 4 m


# -- helpers ---------------------------------------------------------------------------------------
def scenario_road(env, network, yielding: bool = False) -> ScenarioRoad:
    return ScenarioRoad(network, np_random=env.np_random, yielding=yielding,
                        record_history=env.config["show_trajectories"])


def place_ego(env, road, lane_index, s: float, speed: float):
    lane = road.network.get_lane(lane_index)
    ego = env.action_type.vehicle_class(road, lane.position(s, 0.0), lane.heading_at(s), speed)
    road.vehicles.append(ego)
    return ego


def add_npc(road, lane_index, s: float, speed: float, target: float | None = None, cls=NPCVehicle,
            lane_change: bool = True, destination: str | None = None):
    v = cls.make_on_lane(road, lane_index, s, speed)
    v.target_speed = speed if target is None else target
    v.enable_lane_change = lane_change and cls is not EmergencyVehicle
    if destination is not None:
        v.plan_route_to(destination)
    road.vehicles.append(v)
    return v


def fill_traffic(road, rng, edge, lane_ids, s_from, s_to, gap, speed, avoid=(), **kw) -> None:
    """Place traffic along ``edge`` with random gaps, keeping clear of ``avoid`` = (lane, s, radius)."""
    for lane_id in lane_ids:
        s = s_from + rng.uniform(0, gap[1])
        while s < s_to:
            if all(lane != lane_id or abs(s - a_s) > r for lane, a_s, r in avoid):
                add_npc(road, (*edge, lane_id), s, float(rng.uniform(*speed)), **kw)
            s += rng.uniform(*gap)


def straight_network(lanes: int, length: float, speed_limit: float, nodes=("a", "b"), start: float = 0.0, net=None):
    return RoadNetwork.straight_road_network(lanes, start=start, length=length, speed_limit=speed_limit,
                                             nodes_str=nodes, net=net)
