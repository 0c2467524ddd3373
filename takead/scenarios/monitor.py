"""The infraction monitor: watches the true state after every step and fills a RouteLog.

It works on any highway-env env (``env`` is the unwrapped env). With a route tracker it measures
route completion along the route; without one (zero-shot on other highway-env envs) route
completion is the share of the episode's duration survived.
"""

from __future__ import annotations

import numpy as np
from highway_env.vehicle.objects import Landmark, Obstacle

from takead.metrics import Infraction, RouteLog
from takead.road.route import RouteTracker
from takead.road.traffic import RED, STOP

SPEEDING_TOLERANCE = 1.1  # over 110 % of the limit (+0.5 m/s) ...
SPEEDING_GRACE = 1.0  # ... for more than 1 s is one speeding event [s]
STOP_ZONE = 10.0  # a full stop within this distance before a stop line counts [m]
STOPPED_SPEED = 0.5  # [m/s]
BLOCKED_AFTER = 20.0  # standing still this long ends the route [s]
EMERGENCY_BLOCKED_AFTER = 4.0  # an emergency vehicle held up this long behind the ego [s]
NEARBY_TRAFFIC = 50.0  # [m], for efficiency


class InfractionMonitor:
    def __init__(self, env, log: RouteLog, tracker: RouteTracker | None, time_limit: float):
        self.env = env
        self.log = log
        self.tracker = tracker
        self.time_limit = time_limit
        self.step_count = 0
        self._last = np.array(env.vehicle.position, dtype=float)
        self._still = 0.0
        self._overspeed = 0.0
        self._speeding_event = False
        self._ev_blocked = 0.0
        self._ev_reported = False
        self._line_s: dict = {}
        self._stopped_at: set = set()
        self._reported_lines: set = set()
        self.done = False
        self._record_state()

    # -- helpers --------------------------------------------------------------------------------
    def _record_state(self) -> None:
        ego = self.env.vehicle
        self.log.ego_x.append(float(ego.position[0]))
        self.log.ego_y.append(float(ego.position[1]))
        self.log.ego_heading.append(float(ego.heading))
        self.log.ego_speed.append(float(ego.speed))

    def _infraction(self, kind: str, detail: str = "") -> None:
        self.log.infractions.append(Infraction(kind, self.step_count, float(self.env.time), detail))

    def _end(self, how: str) -> None:
        self.log.ended = how
        self.done = True

    def _on_road(self, position: np.ndarray) -> bool:
        network = self.env.road.network
        ego = self.env.vehicle
        if ego.lane is not None and ego.lane.on_lane(position):
            return True
        return any(lane.on_lane(position) for lane in network.lanes_list())

    # -- per step -------------------------------------------------------------------------------
    def update(self) -> None:
        if self.done:
            return
        env, ego, log = self.env, self.env.vehicle, self.log
        dt = log.dt
        self.step_count += 1
        self._record_state()
        position = np.array(ego.position, dtype=float)
        moved = float(np.linalg.norm(position - self._last))
        self._last = position
        log.distance += moved
        if not self._on_road(position):
            log.off_road_distance += moved
            if log.off_road_step is None and moved > 0:
                log.off_road_step = self.step_count

        if self.tracker is not None:
            self.tracker.update(position)
            log.completion = self.tracker.completion
        else:
            log.completion = 100.0 * min(env.time / self.time_limit, 1.0)

        if ego.crashed:
            self._collision()
            self._end("collision")
            return
        self._stop_lines(ego)
        self._speeding(ego, dt)
        self._emergency(ego, dt)
        if self.step_count % max(1, round(1.0 / dt)) == 0:
            self._efficiency(ego)

        if self.tracker is not None and self.tracker.done:
            self._end("completed")
            return
        if self.tracker is not None and self.tracker.deviated:
            self._infraction("route_deviation", f"{self.tracker.lateral:.1f} m off the route")
            self._end("route_deviation")
            return
        self._still = self._still + dt if ego.speed < 0.3 else 0.0
        if self._still >= BLOCKED_AFTER:
            self._infraction("blocked", f"still for {self._still:.0f} s")
            self._end("blocked")
            return
        if env.time >= self.time_limit - 1e-6:
            if self.tracker is None:
                self._end("completed")
            else:
                self._infraction("timeout", f"{log.completion:.0f} % done after {env.time:.0f} s")
                self._end("timeout")

    def _collision(self) -> None:
        ego, road = self.env.vehicle, self.env.road
        others = [v for v in road.vehicles if v is not ego] + [o for o in road.objects if not isinstance(o, Landmark)]
        if not others:
            self._infraction("collision_vehicle")
            return
        d = [np.linalg.norm(o.position - ego.position) - (o.diagonal + ego.diagonal) / 2 for o in others]
        hit = others[int(np.argmin(d))]
        kind = "collision_static" if isinstance(hit, Obstacle) else "collision_vehicle"
        self._infraction(kind, type(hit).__name__)

    def _stop_lines(self, ego) -> None:
        lines = getattr(self.env.road, "stop_lines", ())
        if not lines:
            return
        network = self.env.road.network
        for line in lines:
            lane = network.get_lane(line.lane_index)
            s, r = lane.local_coordinates(ego.position)
            if abs(r) > lane.width_at(s) / 2 + 1.0 or s < line.s - 60 or s > line.s + 20:
                self._line_s.pop(line, None)
                continue
            front = s + ego.LENGTH / 2
            if line.s - STOP_ZONE <= front <= line.s + 1.0 and ego.speed < STOPPED_SPEED:
                self._stopped_at.add(line)
            previous = self._line_s.get(line)
            self._line_s[line] = front
            if previous is None or not (previous < line.s <= front) or line in self._reported_lines:
                continue
            state = line.state(self.env.road.time)
            if state == RED:
                self._reported_lines.add(line)
                self._infraction("red_light", f"crossed on red at {line.lane_index}")
            elif state == STOP and line not in self._stopped_at:
                self._reported_lines.add(line)
                self._infraction("stop_sign", f"no full stop at {line.lane_index}")

    def _speed_limit(self, ego) -> float | None:
        if self.tracker is not None:
            lane = self.tracker.route._lane(self.tracker.leg, self.tracker.lane_id)
            return lane.speed_limit
        return ego.lane.speed_limit if ego.lane is not None else None

    def _speeding(self, ego, dt: float) -> None:
        limit = self._speed_limit(ego)
        if limit is None or ego.speed <= limit * SPEEDING_TOLERANCE + 0.5:
            self._overspeed, self._speeding_event = 0.0, False
            return
        self._overspeed += dt
        if self._overspeed > SPEEDING_GRACE and not self._speeding_event:
            self._speeding_event = True
            self._infraction("speeding", f"{ego.speed:.1f} m/s in a {limit:.0f} m/s zone")

    def _emergency(self, ego, dt: float) -> None:
        if self._ev_reported:
            return
        for v in self.env.road.vehicles:
            if not getattr(v, "is_emergency", False):
                continue
            lane = ego.lane
            s_ego, _ = lane.local_coordinates(ego.position)
            s_ev, r_ev = lane.local_coordinates(v.position)
            behind = -60.0 < s_ev - s_ego < 0 and abs(r_ev) < 2.0
            if behind and v.speed < v.target_speed - 3.0:
                self._ev_blocked += dt
                if self._ev_blocked >= EMERGENCY_BLOCKED_AFTER:
                    self._ev_reported = True
                    self._infraction("emergency_blocked", f"held up for {self._ev_blocked:.0f} s")

    def _efficiency(self, ego) -> None:
        speeds = [
            v.speed for v in self.env.road.vehicles
            if v is not ego and v.speed > 0.5 and not getattr(v, "is_emergency", False)
            and np.linalg.norm(v.position - ego.position) < NEARBY_TRAFFIC
        ]
        if speeds:
            self.log.efficiency_samples.append(100.0 * ego.speed / float(np.mean(speeds)))
