"""Which traffic rules an ego plan would break: the rule triggers' geometry.

The infraction monitor (:mod:`takead.scenarios.monitor`) judges what the ego *did*; this module
asks the same questions of what a plan (ego-frame waypoints every ``PLAN_DT`` s) *would do* over
its first ``horizon`` seconds, with the monitor's own constants, so that a trigger can fire before
the infraction happens:

* ``red_light`` — the plan's front crosses a stop line whose light is red when it gets there;
* ``stop_sign`` — it crosses a stop-sign line the ego has not yet stopped at, without standing
  still in the stop zone first;
* ``speeding`` — for a whole second of the plan it drives faster than the monitor tolerates on
  the route lanes it drives in;
* ``off_route`` — a waypoint lies on no lane of the road, by more than ``OFF_ROAD_MARGIN`` (off the
  drivable area), or further from
  every lane of the route's current and next leg than ``route_margin`` metres.

One :class:`RuleCheck` per episode: it remembers the stop lines the ego has already stopped at,
as the monitor does (call :meth:`RuleCheck.update` once per step).
"""

from __future__ import annotations

import numpy as np

from takead.actors.forecast import rollout_held_control
from takead.control import PLAN_DT
from takead.frame import to_world
from takead.road.traffic import RED, STOP
from takead.scenarios.monitor import SPEEDING_TOLERANCE, STOP_ZONE, STOPPED_SPEED

RULES = ("red_light", "stop_sign", "speeding", "off_route", "emergency")
EMERGENCY_BEHIND = 60.0  # [m] an emergency vehicle this close behind in the ego's lane must be let through (the monitor's)
OFF_ROAD_MARGIN = 1.0  # [m] beyond a lane's edge before a waypoint is off it: plans cut junction corners by less
HELD = 1.0  # [s] the executed control is held for the off-road check


def over_limit(speed: float, limit: float) -> bool:
    """The monitor's speeding rule: above 110 % of the limit plus 0.5 m/s."""
    return speed > limit * SPEEDING_TOLERANCE + 0.5


class RuleCheck:
    """The rules of one episode's road, asked of plans."""

    def __init__(self, env, tracker, horizon: float = 2.0, route_margin: float = 4.0):
        self.env, self.tracker = env, tracker
        self.k = max(1, int(round(horizon / PLAN_DT)))
        self.route_margin = route_margin
        self.stopped: set = set()

    def update(self) -> None:
        """Note a stop line the ego stands at now (the monitor's full stop)."""
        ego, road = self.env.vehicle, self.env.road
        for line in getattr(road, "stop_lines", ()):
            lane = road.network.get_lane(line.lane_index)
            s, r = lane.local_coordinates(ego.position)
            front = s + ego.LENGTH / 2
            if (abs(r) <= lane.width_at(s) / 2 + 1.0 and line.s - STOP_ZONE <= front <= line.s + 1.0
                    and ego.speed < STOPPED_SPEED):
                self.stopped.add(line)

    def broken(self, plan: np.ndarray, held: tuple[float, float] | None = None) -> frozenset[str]:
        """The rules of :data:`RULES` that ``plan`` (ego frame, (P, 2)) breaks within the horizon;
        ``held``: the (acceleration [m/s²], wheel angle [rad]) the driver executes now, for the
        off-road check of holding it."""
        ego = self.env.vehicle
        points = to_world(np.asarray(plan, float)[: self.k], ego.position, ego.heading)
        path = np.vstack([np.asarray(ego.position, float)[None], points])
        speeds = np.linalg.norm(np.diff(path, axis=0), axis=1) / PLAN_DT  # per segment, to each waypoint
        out = set(self._stop_lines(path, speeds))
        if self._speeding(points, speeds):
            out.add("speeding")
        if self._off_route(points) or (held is not None and self._held_off_road(*held)):
            out.add("off_route")
        if self._blocks_emergency(points[-1]):
            out.add("emergency")
        return frozenset(out)

    # -- the rules ------------------------------------------------------------------------------
    def _stop_lines(self, path: np.ndarray, speeds: np.ndarray):
        road, ego = self.env.road, self.env.vehicle
        for line in getattr(road, "stop_lines", ()):
            lane = road.network.get_lane(line.lane_index)
            sr = np.array([lane.local_coordinates(p) for p in path])
            s, r = sr[:, 0], sr[:, 1]
            if abs(r[0]) > lane.width_at(s[0]) / 2 + 1.0 or not line.s - 60 <= s[0] <= line.s + 20:
                continue  # not approaching this line (the monitor's window)
            front = s + ego.LENGTH / 2
            crossed = np.nonzero((front[:-1] < line.s) & (line.s <= front[1:]))[0]
            if not len(crossed):
                continue
            k = int(crossed[0]) + 1  # the first waypoint past the line
            state = line.state(road.time + k * PLAN_DT)
            if state == RED:
                yield "red_light"
            elif state == STOP and line not in self.stopped:
                zone = (front[1:k] >= line.s - STOP_ZONE) & (speeds[: k - 1] < STOPPED_SPEED)
                if not zone.any():
                    yield "stop_sign"

    def _limit(self, point: np.ndarray) -> float | None:
        """The speed limit of the route lane ``point`` lies along (this leg, else the next)."""
        tr = self.tracker
        if tr is None:
            return None
        best, limit = np.inf, None
        for leg in range(tr.leg, min(tr.leg + 2, len(tr.route.legs))):
            lane_id, s, r = tr.route.locate(leg, point)
            if -1.0 <= s <= tr.route.lengths[leg] + 1.0 and abs(r) < best:
                best, limit = abs(r), tr.route._lane(leg, lane_id).speed_limit
        return limit

    def _speeding(self, points: np.ndarray, speeds: np.ndarray) -> bool:
        """A whole second of the plan (every segment of it: the monitor's grace) faster than tolerated
        on the route lane each segment ends in. Each segment on its own: where lanes join, a plan's
        waypoints can jump, and one jump is no second of speeding."""
        per_second = max(1, int(round(1.0 / PLAN_DT)))
        over = [(lim := self._limit(p)) is not None and over_limit(float(v), lim) for p, v in zip(points, speeds)]
        return any(all(over[k:k + per_second]) for k in range(len(over) - per_second + 1))

    def _blocks_emergency(self, end: np.ndarray) -> bool:
        ego = self.env.vehicle
        lane = ego.lane
        if lane is None:
            return False
        s_ego, _ = lane.local_coordinates(ego.position)
        for v in self.env.road.vehicles:
            if getattr(v, "is_emergency", False):
                s_ev, r_ev = lane.local_coordinates(v.position)
                if -EMERGENCY_BEHIND < s_ev - s_ego < 0 and abs(r_ev) < 2.0:
                    s_end, r_end = lane.local_coordinates(end)
                    return abs(r_end) < lane.width_at(s_end) / 2
        return False

    def _held_off_road(self, acceleration: float, angle: float) -> bool:
        times = np.arange(1, int(round(HELD / 0.2)) + 1) * 0.2
        positions, _ = rollout_held_control(self.env.vehicle, acceleration, angle, times)
        lanes = self.env.road.network.lanes_list()
        return any(not any(lane.on_lane(p) for lane in lanes) for p in positions)

    def _off_route(self, points: np.ndarray) -> bool:
        network = self.env.road.network
        lanes = network.lanes_list()
        tr = self.tracker
        last = None if tr is None else len(tr.route.legs) - 1
        for p in points:
            if tr is not None and tr.leg == last and tr.route.locate(last, p)[1] >= tr.route.end_s:
                break  # past the route's end, where the scenario's road may end too
            if not any(lane.on_lane(p, margin=OFF_ROAD_MARGIN) for lane in lanes):
                return True
            if tr is not None:
                legs = range(tr.leg, min(tr.leg + 2, len(tr.route.legs)))
                if min(abs(tr.route.locate(leg, p)[2]) for leg in legs) > self.route_margin:
                    return True
        return False
