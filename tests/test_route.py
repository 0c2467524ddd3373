"""Routes: command sequences, progress and deviation."""

import numpy as np
from highway_env.road.road import RoadNetwork

from takead.road.route import CHANGE_LEFT, CHANGE_RIGHT, LANE_FOLLOW, RIGHT, Leg, Route, RouteTracker


def exit_network():
    net = RoadNetwork.straight_road_network(3, length=300, nodes_str=("0", "1"))
    RoadNetwork.straight_road_network(4, start=300, length=100, nodes_str=("1", "2"), net=net)
    RoadNetwork.straight_road_network(1, start=400, length=100, nodes_str=("2", "exit"), net=net)
    return net


def test_commands_a_driver_needs_for_an_exit():
    route = Route(exit_network(), [Leg(("0", "1"), lanes=(2,)), Leg(("1", "2"), lanes=(3,)),
                                   Leg(("2", "exit"), command=RIGHT)], start_s=10, end_s=50)
    assert route.commands(0) == ["LaneFollow", "ChangeLaneRight", "ChangeLaneRight", "ChangeLaneRight", "Right",
                                 "LaneFollow"]
    assert route.commands(2) == ["LaneFollow", "ChangeLaneRight", "Right", "LaneFollow"]
    assert route.length == 300 - 10 + 100 + 50


def test_tracker_progress_command_and_deviation():
    net = exit_network()
    route = Route(net, [Leg(("0", "1"), lanes=(2,)), Leg(("1", "2"), lanes=(3,)), Leg(("2", "exit"), command=RIGHT)],
                  start_s=10, end_s=50)
    tr = RouteTracker(route)
    tr.update(np.array([110.0, 0.0]))  # lane 0
    assert tr.progress == 100.0 and tr.command() == CHANGE_RIGHT
    tr.update(np.array([290.0, 8.0]))  # lane 2, close to the added exit lane
    assert tr.command() == LANE_FOLLOW  # the exit lane only starts on the next edge
    tr.update(np.array([350.0, 12.0]))  # on the exit lane, 50 m before the exit
    assert tr.leg == 1 and tr.command() == LANE_FOLLOW
    tr.update(np.array([370.0, 12.0]))  # within the 40 m look-ahead of the junction
    assert tr.command() == RIGHT
    tr.update(np.array([120.0, 0.0]))  # progress never goes back
    assert tr.progress >= 340.0 - 10
    tr.update(np.array([350.0, 12.0 + 20.0]))
    assert tr.deviated


def test_change_left_when_a_left_lane_is_required():
    net = RoadNetwork.straight_road_network(3, length=300)
    route = Route(net, [Leg(("0", "1"), lanes=(0,))], start_s=0)
    tr = RouteTracker(route)
    tr.update(np.array([5.0, 8.0]))
    assert tr.command() == CHANGE_LEFT
