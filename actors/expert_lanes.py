"""Choosing the expert's lane: gap acceptance on the forecast, making way for an emergency
vehicle, passing a stopped or slow leader (on a side lane or the oncoming lane of a two-way road)."""

from __future__ import annotations

import numpy as np

from takead.actors.expert_output import Decision


class LaneChoice:
    """Part of :class:`~takead.actors.expert.Expert` (its state: ``cfg``, ``env``, ``tracker``, the
    step's forecast and caches); it reads the rest of the expert's methods through ``self``."""

    def _gap_ok(self, lane_id: int, r_target: float = 0.0) -> bool:
        """Gap acceptance for moving into ``lane_id`` (same direction): forecast-checked plan."""
        lanes = self._path(lane_id)
        times = self.forecast.times
        pos, head = self._plan(lanes, r_target, 0.0, times, self.env.vehicle.speed)
        if self.forecast.collides(self.env.vehicle, pos, head, ignore_rear=False)[0]:
            return False
        ego = self.env.vehicle
        s_ego, _ = lanes[0].local_coordinates(ego.position)
        for o in self.forecast.objects:
            s, r = lanes[0].local_coordinates(o.position)
            if abs(r - r_target) > 2.5:
                continue
            ds = s - s_ego
            if -(ego.LENGTH + 6 + 2.0 * max(o.speed - ego.speed, 0)) < ds < ego.LENGTH + 4:
                return False  # somebody alongside, or a faster follower too close
        return True

    def _emergency_behind(self, lanes) -> bool:
        ego = self.env.vehicle
        s_ego, r_ego = lanes[0].local_coordinates(ego.position)
        for o in self.forecast.objects:
            if getattr(o, "is_emergency", False):
                s, r = lanes[0].local_coordinates(o.position)
                if -120 < s - s_ego < 0 and abs(r - r_ego) < 2.0:
                    return True
        return False

    def _choose_lane(self, v_target: float) -> tuple[int, float, str]:
        """(target lane id on this leg, lateral target offset, why)."""
        tr = self.tracker
        leg = tr.route.legs[tr.leg]
        lane_id, n_lanes = tr.lane_id, tr.route.n_lanes(tr.leg)
        current = self.target_lane if self.target_lane is not None else lane_id
        holding = self.env.time < self.hold_until  # no new lane change for a while after an abort
        if leg.lanes and lane_id not in leg.lanes:  # the route needs another lane
            goal = min(leg.lanes, key=lambda k: abs(k - lane_id))
            step = lane_id + int(np.sign(goal - lane_id))
            if current == step or (not holding and self._gap_ok(step)):
                return step, 0.0, "route"
            return lane_id, 0.0, "route-wait"
        if current != lane_id:  # finish a lane change under way unless it became unsafe
            if self._gap_ok(current):
                return current, 0.0, "lane-change"
            self.hold_until = self.env.time + 3.0
            return lane_id, 0.0, "abort"
        if holding:
            return lane_id, 0.0, ""
        lanes = self._path(lane_id)
        leader, dist = self._leader(lanes, 0.0)
        blocked = leader is not None and dist < 70 and leader.speed < min(0.6 * v_target, 8.0)
        reason = "pass" if blocked else ("emergency" if self._emergency_behind(lanes) else "")
        if reason:
            sides = sorted([k for k in (lane_id + 1, lane_id - 1) if 0 <= k < n_lanes and
                            (not leg.lanes or k in leg.lanes)], reverse=True)
            for k in sides:
                if self._gap_ok(k):
                    return k, 0.0, reason
        if blocked and n_lanes == 1:
            offset = self._passing_offset()
            if offset is not None and (self.passing or self._can_pass(leader, dist, offset)):
                self.passing = True
                return lane_id, offset, "pass-oncoming"
        if self.passing:  # back to our lane once clear of what we passed
            offset = self._passing_offset()
            if offset is not None and not self._back_clear():
                return lane_id, offset, "pass-oncoming"
            self.passing = False
        return lane_id, 0.0, ""

    def _passing_offset(self) -> float | None:
        """Lateral offset of an adjacent oncoming lane, in the current lane's frame."""
        ego, net = self.env.vehicle, self.env.road.network
        lane = self._path(self.tracker.lane_id)[0]
        s, _ = lane.local_coordinates(ego.position)
        p = lane.position(s, 0.0)
        for other in net.lanes_list():
            if other is lane:
                continue
            so, ro = other.local_coordinates(p)
            if 0 <= so <= other.length and 3.0 < abs(ro) < 5.0 and np.cos(other.heading_at(so) - lane.heading_at(s)) < -0.9:
                return float(lane.local_coordinates(other.position(so, 0.0))[1])
        return None

    def _can_pass(self, leader, dist: float, offset: float) -> bool:
        """Is the oncoming lane free long enough to pass ``leader`` and get back?"""
        ok = self._pass_clear(leader, dist, offset)
        if self.trace is not None and dist <= 30:  # beyond it the expert never passes: not a decision
            ego = self.env.vehicle
            lane = self._path(self.tracker.lane_id)[0]
            s_ego = lane.local_coordinates(ego.position)[0]
            ahead = [s - s_ego for s, r in (lane.local_coordinates(o.position) for o in self.env.road.vehicles
                                            if o is not ego and o is not leader)
                     if abs(r - offset) < 2.5 and s > s_ego - 5]
            nearest = min(ahead, default=np.inf)
            self.trace(Decision("pass", ok, ok or nearest <= self.view.front, float(self.env.time), nearest))
        return ok

    def _pass_clear(self, leader, dist: float, offset: float) -> bool:
        ego = self.env.vehicle
        lane = self._path(self.tracker.lane_id)[0]
        s_ego, _ = lane.local_coordinates(ego.position)
        if dist > 30:
            return False
        v_pass = max(lane.speed_limit or 10.0, 6.0)
        clear = dist + leader.LENGTH + 14.0  # metres to gain on the leader before we are back
        # time to gain them, accelerating at a_max from our speed up to the limit
        t, v, gained, travelled = 0.0, ego.speed, 0.0, 0.0
        while gained < clear and t < 30.0:
            v = min(v + self.cfg.a_max * 0.1, v_pass)
            travelled += v * 0.1
            gained += (v - leader.speed) * 0.1
            t += 0.1
        t += 1.5  # margin to get back into the lane
        for o in self.env.road.vehicles:  # all of them: the gap needed is longer than the forecast radius
            s, r = lane.local_coordinates(o.position)
            if o is not leader and o is not ego and abs(r - offset) < 2.5 and s > s_ego - 5:
                if s - s_ego < travelled + 10.0 + o.speed * t:
                    return False
        return True

    def _back_clear(self) -> bool:
        ego = self.env.vehicle
        lane = self._path(self.tracker.lane_id)[0]
        s_ego, _ = lane.local_coordinates(ego.position)
        for o in self.forecast.objects:
            s, r = lane.local_coordinates(o.position)
            if abs(r) < 2.0 and s_ego - 12.0 - o.LENGTH < s < s_ego + 4.0:
                return False
        return True
