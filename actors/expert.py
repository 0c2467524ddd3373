"""The privileged rule-based expert (a PDM-Lite analog) and its collision-risk query.

With the true simulator state, every step it:

1. forecasts every nearby object for 3 s (:class:`~takead.actors.forecast.TrafficForecast`);
2. picks a target lane: the route's required lane, a free side lane to pass a stopped or slow
   leader or to let an emergency vehicle through, or the oncoming lane of a two-way road when
   the oncoming traffic leaves a gap long enough to pass (gap acceptance on forecasts);
3. sets a target speed from the lane speed limits ahead (slowing early enough for the next
   zone) and the curvature of junction lanes;
4. computes IDM on the leader of its path, and IDM to standstill points: red (and stoppable
   yellow) lights, stop lines until it has stopped, the junction entry while a vehicle would
   cross its path within ±1.5 s (give way), the end of a lane it must leave;
5. checks the resulting plan against the forecast with inflated boxes and brakes harder (or
   aborts a lane change) when the plan would collide.

It returns the continuous action, the same control in the policy's bins, and its planned ego
trajectory in the ego frame (``PLAN_POINTS`` waypoints every ``PLAN_DT`` seconds).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import CircularLane

from takead.actors.forecast import (
    TrafficForecast,
    lane_sequence,
    positions_along,
    predict_object,
    rollout_held_control,
    trajectory_in_world,
)
from takead.config import ExpertConfig, ObservationConfig
from takead.control import (
    ACC_RANGE,
    PLAN_DT,
    PLAN_POINTS,
    STEER_RANGE,
    Control,
    from_bins,
    from_physical,
    normalised_action,
    to_action,
    to_bins,
)
from takead.errors import InputError
from takead.frame import to_ego
from takead.road.route import LANE_FOLLOW, RouteTracker
from takead.road.traffic import RED, STOP, YELLOW


@dataclass
class ExpertOutput:
    action: np.ndarray  # normalised env action [acc, steer]
    acceleration: float  # [m/s²]
    angle: float  # wheel angle [rad]
    control: Control
    bins: tuple[int, int, int]
    plan: np.ndarray  # (PLAN_POINTS, 2) in the ego frame
    reason: str  # what limited the speed


def idm(v: float, v0: float, gap: float | None, v_lead: float, cfg: ExpertConfig) -> float:
    free = 1.0 - (max(v, 0.0) / max(v0, 0.1)) ** 4
    if gap is None:
        return cfg.a_max * free
    s_star = cfg.min_gap + max(0.0, v * cfg.time_gap + v * (v - v_lead) / (2 * np.sqrt(cfg.a_max * cfg.b_comfort)))
    return cfg.a_max * (free - (s_star / max(gap, 0.1)) ** 2)


@dataclass(frozen=True)
class Decision:
    """One of the expert's decisions to wait or go on traffic, as its ``trace`` hook reports it.

    ``kind``: ``pass`` (through the oncoming lane, past an obstacle; reported within 30 m of it) or
    ``give-way`` (at a junction entry); ``go``: it passes / the crossing is clear; ``in_view``:
    the same decision follows from the vehicles inside the policy's view box alone (``view``:
    an :class:`~takead.config.ObservationConfig`'s front/back/side) — False where the expert waits
    on traffic the policy cannot see; ``time``: the simulation time [s]; ``nearest``: for ``pass``,
    the nearest oncoming vehicle ahead in metres, from 5 m behind the ego (inf: none)."""

    kind: str
    go: bool
    in_view: bool
    time: float
    nearest: float = float("nan")


class Expert:
    """Drives one route from the true state. ``reset`` at the start of every route.

    ``trace``, if given, is called with a :class:`Decision` at every pass / give-way decision (it
    changes nothing the expert does); ``view`` is the box those decisions are checked against."""

    def __init__(self, cfg: ExpertConfig | None = None, trace: Callable[[Decision], None] | None = None,
                 view: ObservationConfig | None = None):
        self.cfg = cfg or ExpertConfig()
        self.trace, self.view = trace, view or ObservationConfig()

    def reset(self, env, tracker: RouteTracker | None) -> None:
        self.env, self.tracker = env, tracker
        self.target_lane: int | None = None
        self.passing = False
        self.hold_until = -1.0
        self.stopped_lines: set = set()
        self.forecast: TrafficForecast | None = None
        self._forecast_key = None
        self._step: dict = {}  # what this step computes more than once (paths, leaders); see _forecast

    # -- geometry ------------------------------------------------------------------------------
    def _path(self, lane_id: int):
        """The lanes ahead: this leg's lane ``lane_id``, then the route's next legs (once per step)."""
        key = ("path", self.tracker.leg, lane_id)
        if key not in self._step:
            self._step[key] = self._lanes_ahead(lane_id)
        return self._step[key]

    def _once(self, fn, lanes, *args):
        """``fn(lanes, *args)``, computed once per step for the same lanes (a list from ``_path``)."""
        key = (fn.__name__, id(lanes), *args)
        hit = self._step.get(key)
        if hit is None or hit[0] is not lanes:
            hit = self._step[key] = (lanes, fn(lanes, *args))
        return hit[1]

    def _lanes_ahead(self, lane_id: int):
        tr, net = self.tracker, self.env.road.network
        legs = tr.route.legs
        first = (*legs[tr.leg].edge, min(lane_id, tr.route.n_lanes(tr.leg) - 1))
        rest = [(*leg.edge, (leg.lanes[0] if leg.lanes else None)) for leg in legs[tr.leg + 1:]]
        return lane_sequence(net, first, rest)

    def _plan(self, lanes, r_target: float, acceleration: float, times: np.ndarray, v_cap: float):
        ego = self.env.vehicle
        s0, r0 = lanes[0].local_coordinates(ego.position)
        v = max(ego.speed, 0.0)
        if acceleration < 0:
            tt = np.minimum(times, v / -acceleration)
            dist = v * tt + 0.5 * acceleration * tt**2
        else:
            t_cap = max(v_cap - v, 0.0) / max(acceleration, 1e-6)
            tt = np.minimum(times, t_cap)
            dist = v * tt + 0.5 * acceleration * tt**2 + max(v + acceleration * t_cap, 0) * np.maximum(times - t_cap, 0)
        r = r_target + (r0 - r_target) * np.exp(-dist / self._blend())
        return positions_along(lanes, s0 + dist, r)

    def _lookahead(self) -> float:
        """Pure-pursuit look-ahead [m]: short, so that curves are followed closely."""
        return min(max(0.5 * self.env.vehicle.speed, 5.0), 15.0)

    def _blend(self) -> float:
        """Distance over which a lateral offset (a lane change) decays by e [m]: smooth."""
        return min(max(1.0 * self.env.vehicle.speed, 8.0), 30.0)

    def _steer(self, lanes, r_target: float) -> float:
        """Pure pursuit of a point on the smooth path from our lateral offset to ``r_target``."""
        ego = self.env.vehicle
        s0, r0 = lanes[0].local_coordinates(ego.position)
        ld = self._lookahead()
        r_look = r_target + (r0 - r_target) * np.exp(-ld / self._blend())
        (p,), _ = positions_along(lanes, np.array([s0 + ld]), np.array([r_look]))
        d = p - ego.position
        alpha = np.arctan2(d[1], d[0]) - ego.heading
        curvature = 2.0 * np.sin(alpha) / max(np.hypot(*d), 1.0)
        sin_beta = np.clip(curvature * ego.LENGTH / 2, -0.99, 0.99)
        return float(np.arctan(2 * np.tan(np.arcsin(sin_beta))))

    # -- decisions -----------------------------------------------------------------------------
    def _leader(self, lanes, r_target: float):
        """Nearest object ahead whose box overlaps the ego's corridor along ``lanes`` (once per step)."""
        return self._once(self._find_leader, lanes, r_target)

    def _find_leader(self, lanes, r_target: float):
        ego = self.env.vehicle
        s_ego, _ = lanes[0].local_coordinates(ego.position)
        best, best_d = None, np.inf
        for o in self.forecast.objects:
            offset = 0.0
            for k, lane in enumerate(lanes):
                s, r = lane.local_coordinates(o.position)
                on_lane = -o.LENGTH / 2 <= s <= lane.length + o.LENGTH / 2
                oncoming = o.speed > 0.5 and np.cos(o.heading - lane.heading_at(s)) < 0  # left to the forecast
                if on_lane and not oncoming and abs(r - (r_target if k == 0 else 0.0)) < (o.WIDTH + ego.WIDTH) / 2 + 0.3:
                    along = offset + s - s_ego
                    if 0 < along < best_d:
                        best, best_d = o, along
                    break
                offset += lane.length
                if offset - s_ego > 120:
                    break
        return best, best_d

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

    def _forecast(self) -> TrafficForecast:
        """This step's forecast, made once per simulation time and shared by every query."""
        key = (getattr(self.env, "time", None), id(self.env.road))
        if self.forecast is None or self._forecast_key != key:
            self.forecast = TrafficForecast.of(self.env, horizon=self.cfg.plan_horizon)
            self._forecast_key = key
            self._step = {}
        return self.forecast

    # -- the step ------------------------------------------------------------------------------
    def act(self, env) -> ExpertOutput:
        """Decide for the current state (call before ``env.step``)."""
        cfg, ego = self.cfg, env.vehicle
        fc = self._forecast()
        tr = self.tracker
        lanes0 = self._path(tr.lane_id)
        v_target = self._speed_target(lanes0)
        lane_id, offset, why = self._choose_lane(v_target)
        self.target_lane = lane_id
        lanes = self._path(lane_id)
        v_target = min(v_target, self._speed_target(lanes), self._cautious_passing(lanes))
        # longitudinal: IDM on the leader of the path, and to every standstill point
        leader, gap = self._leader(lanes, offset)
        options = [(idm(ego.speed, v_target, None, 0.0, cfg), "cruise")]
        if leader is not None:  # a standing leader is kept further off, to have room to steer round it
            bumper = gap - (ego.LENGTH + leader.LENGTH) / 2 - (6.0 if leader.speed < 0.5 else 0.0)
            options.append((idm(ego.speed, v_target, bumper, leader.speed * np.cos(leader.heading - ego.heading), cfg), "leader"))
        for d, why_stop in self._stops(lanes):
            # IDM keeps min_gap to a leader; a stop point is approached to about 1 m
            gap_to_stop = max(d, 0.0) + cfg.min_gap - 1.0
            options.append((idm(ego.speed, v_target, gap_to_stop, 0.0, cfg) if d > 0.0 else -cfg.b_comfort * 1.5, why_stop))
        if why == "route-wait":
            options.append((min(0.0, idm(ego.speed, 0.8 * ego.speed, None, 0, cfg)), "merge-wait"))
        acceleration, reason = min(options, key=lambda x: x[0])
        acceleration = float(min(max(acceleration, -ACC_RANGE), cfg.a_max))
        # safety: the plan against the forecast; brake harder, or give up the lane change
        times = fc.times
        pos, head = self._plan(lanes, offset, acceleration, times, v_target)
        hit, t_hit, _ = fc.collides(ego, pos, head)
        if hit and (lane_id != tr.lane_id or offset != 0.0):
            lanes_b = self._path(tr.lane_id)
            pos_b, head_b = self._plan(lanes_b, 0.0, acceleration, times, v_target)
            if not fc.collides(ego, pos_b, head_b)[0]:
                lanes, offset, lane_id, hit = lanes_b, 0.0, tr.lane_id, False
                self.target_lane, self.passing, pos, head, reason = tr.lane_id, False, pos_b, head_b, "abort"
                self.hold_until = env.time + 3.0
        if hit:
            for a in (min(acceleration, 0.0), -2.0, -3.5, -ACC_RANGE):
                pos, head = self._plan(lanes, offset, a, times, v_target)
                hit, t_hit, _ = fc.collides(ego, pos, head)
                if not hit:
                    break
            acceleration, reason = a, "forecast"
        angle = float(min(max(self._steer(lanes, offset), -STEER_RANGE), STEER_RANGE))
        control = from_physical(acceleration, angle, ego.speed)
        plan_times = np.arange(1, PLAN_POINTS + 1) * PLAN_DT
        plan_w, _ = self._plan(lanes, offset, acceleration, plan_times, v_target)
        plan = to_ego(plan_w, ego.position, ego.heading).astype(np.float32)
        action = normalised_action(acceleration, angle)
        return ExpertOutput(action, acceleration, angle, control, to_bins(control), plan, reason)

    # -- the takeover monitor's collision trigger --------------------------------------------------
    def collision_risk(self, plan, horizon: float | None = None) -> bool:
        """Does ``plan`` collide with the forecast traffic within the horizon (default 2 s)?

        ``plan`` is either ``("control", acceleration [m/s²], wheel angle [rad])`` held, or
        ``("trajectory", points (K, 2) in the ego frame, dt)`` followed. Shares the forecast of this
        step with :meth:`act`."""
        ego = self.env.vehicle
        fc = self._forecast().upto(horizon or self.cfg.risk_horizon)
        if plan[0] == "control":
            pos, head = rollout_held_control(ego, float(plan[1]), float(plan[2]), fc.times)
        elif plan[0] == "trajectory":
            pos, head = trajectory_in_world(ego, plan[1], float(plan[2]), fc.times)
        else:
            raise ValueError(f"plan must be ('control', acc, angle) or ('trajectory', points, dt), got {plan[0]!r}")
        return fc.collides(ego, pos, head)[0]


class ExpertPolicy:
    """The expert as a policy for ``takead eval --policy expert``."""

    name = "expert"
    binned = False

    def __init__(self, cfg: ExpertConfig | None = None):
        self.expert = Expert(cfg)

    def reset(self, env, tracker=None) -> None:
        if tracker is None:
            raise InputError("the expert needs a route: it runs on the scenario suite, not on --env")
        self.expert.reset(env, tracker)

    def act(self, env, obs) -> np.ndarray:
        out = self.expert.act(env)
        self.last = out
        if self.binned:
            return to_action(from_bins(out.bins), env.vehicle.speed)
        return out.action


class BinnedExpertPolicy(ExpertPolicy):
    """The expert's control quantised to the policy's bins (can the bins drive?)."""

    name = "expert-binned"
    binned = True
