"""The expert's speed target and its standstill points: lane speed limits and curvature ahead,
cautious passing, red lights, stop lines, giving way at a junction."""

from __future__ import annotations

import numpy as np
from highway_env.road.lane import CircularLane

from takead.actors.expert_output import Decision
from takead.actors.forecast import (
    predict_object,
)
from takead.frame import to_ego
from takead.road.route import LANE_FOLLOW
from takead.road.traffic import RED, STOP, YELLOW


class SpeedAndStops:
    """Part of :class:`~takead.actors.expert.Expert` (its state: ``cfg``, ``env``, ``tracker``, the
    step's forecast and caches); it reads the rest of the expert's methods through ``self``."""

    def _speed_target(self, lanes) -> float:
        """The target speed along ``lanes`` from their limits and curvature (once per step)."""
        return self._once(self._limit_ahead, lanes)

    def _limit_ahead(self, lanes) -> float:
        ego, cfg = self.env.vehicle, self.cfg
        s0, _ = lanes[0].local_coordinates(ego.position)
        target, ahead = np.inf, -s0
        for lane in lanes:
            limit = lane.speed_limit if lane.speed_limit is not None else 30.0
            if isinstance(lane, CircularLane):
                limit = min(limit, np.sqrt(cfg.turn_lat_acc * lane.radius))
            d = max(ahead, 0.0)
            target = min(target, np.sqrt(limit**2 + 2 * cfg.zone_decel * d))
            ahead += lane.length
            if ahead > 150:
                break
        return float(target)

    def _cautious_passing(self, lanes) -> float:
        """Close in on a vehicle ahead in a neighbouring lane slowly: it may cut in."""
        ego = self.env.vehicle
        s_ego, r_ego = lanes[0].local_coordinates(ego.position)
        cap = np.inf
        for o in self.forecast.objects:
            s, r = lanes[0].local_coordinates(o.position)
            gap = s - s_ego - (ego.LENGTH + o.LENGTH) / 2
            if -2.0 < gap < 35.0 and 2.5 < abs(r - r_ego) < 6.0 and o.speed > 0.5 and np.cos(o.heading - ego.heading) > 0.8:
                cap = min(cap, o.speed + 2.0 + 0.25 * max(gap, 0.0))
        return cap

    # -- standstill points -----------------------------------------------------------------------
    def _stops(self, lanes) -> list[tuple[float, str]]:
        """Distances [m, from the ego's front] to points where the expert must stand still."""
        ego, road, tr = self.env.vehicle, self.env.road, self.tracker
        s0, _ = lanes[0].local_coordinates(ego.position)
        front = s0 + ego.LENGTH / 2
        out = []
        offsets, acc = {}, 0.0
        for lane in lanes:
            offsets[id(lane)] = acc
            acc += lane.length
        for line in getattr(road, "stop_lines", ()):
            lane = road.network.get_lane(line.lane_index)
            if id(lane) not in offsets:
                continue
            d = offsets[id(lane)] + line.s - front - 1.0
            if d < -1.0 or d > 80:
                continue
            state = line.state(road.time)
            if state == RED or (state == YELLOW and d > ego.speed**2 / (2 * 3.5)):
                out.append((d, "red" if state == RED else "yellow"))
            elif state == STOP and line not in self.stopped_lines:
                if ego.speed < 0.3 and d < 3.0:
                    self.stopped_lines.add(line)
                else:
                    out.append((d, "stop-sign"))
        # give way at the next junction entry while the crossing is not clear
        k_junction = next((k for k in range(tr.leg, len(tr.route.legs)) if tr.route.legs[k].command != LANE_FOLLOW), None)
        if k_junction is not None and k_junction > tr.leg:
            entry = sum(lanes[i].length for i in range(min(k_junction - tr.leg, len(lanes)))) - front - 0.5
            if -0.5 < entry < self.cfg.yield_distance and self._crossing_busy(lanes):
                out.append((max(entry, 0.0), "give-way"))
        # the end of a lane that the route leaves (a merge lane)
        leg = tr.route.legs[tr.leg]
        if leg.lanes and tr.lane_id not in leg.lanes:
            out.append((lanes[0].length - front - 6.0, "lane-end"))
        return out

    def _crossing_busy(self, lanes) -> bool:
        """Would a vehicle be where the ego will be (within ± yield_window s) if it went now?"""
        busy = self._busy_with(lanes, self.forecast.objects)
        if self.trace is not None:
            seen = self._busy_with(lanes, [o for o in self.forecast.objects if self._in_view(o)])
            self.trace(Decision("give-way", not busy, seen == busy, float(self.env.time)))
        return busy

    def _in_view(self, o) -> bool:
        """Whether ``o`` is inside the policy's view box (before dropout and occlusion)."""
        ego, box = self.env.vehicle, self.view
        x, y = to_ego(o.position, ego.position, ego.heading)
        return -box.back <= x <= box.front and abs(y) <= box.side

    def _busy_with(self, lanes, objects) -> bool:
        cfg, ego = self.cfg, self.env.vehicle
        times = np.arange(1, 31) * 0.2  # 6 s
        v_junction = min(self._speed_target(lanes), 8.0)
        pos, _ = self._plan(lanes, 0.0, 1.5, times, max(v_junction, 4.0))
        dt = np.abs(times[:, None] - times[None, :])
        for o in objects:
            if o.speed < 0.5 or np.linalg.norm(o.position - ego.position) > 70:
                continue
            d_now = o.position - ego.position
            if np.cos(o.heading - ego.heading) > 0.8 and d_now @ np.array([np.cos(ego.heading), np.sin(ego.heading)]) < 0:
                continue  # following us on our approach
            op, _ = predict_object(o, self.env.road.network, times)
            dist = np.linalg.norm(pos[:, None, :] - op[None, :, :], axis=-1)  # [t_ego, t_other]
            close = dist < 3.5 + 0.5 * (o.LENGTH - 5.0)
            if np.any(close & (dt <= cfg.yield_window)):
                return True
        return False
