"""The scenario types of the suite: road, traffic, ego, route and scripted events of each.

Roads are built from highway-env's lanes (and its intersection and roundabout geometry);
every random choice comes from the env's seeded generator through :class:`Params`, whose ranges
differ between the train and the test split.
"""

from __future__ import annotations

from takead.scenarios.junctions import emergency_vehicle, intersection, roundabout, speed_limit, stop_sign, traffic_light
from takead.scenarios.roads import (
    cut_in,
    exit_,
    hard_brake,
    merge,
    obstacle_appear,
    obstacle_overtake,
    sudden_cut_in,
    two_way_overtake,
)
from takead.scenarios.types import ScenarioType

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
