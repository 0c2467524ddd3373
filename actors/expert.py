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

import numpy as np

from takead.actors.expert_lanes import LaneChoice
from takead.actors.expert_output import Decision, ExpertOutput
from takead.actors.expert_stops import SpeedAndStops
from takead.actors.forecast import (
    TrafficForecast,
    lane_sequence,
    positions_along,
    rollout_held_control,
    trajectory_in_world,
)
from takead.config import ExpertConfig, ObservationConfig
from takead.control import (
    ACC_RANGE,
    PLAN_DT,
    PLAN_POINTS,
    STEER_RANGE,
    from_bins,
    from_physical,
    normalised_action,
    to_action,
    to_bins,
)
from takead.errors import InputError
from takead.frame import to_ego
from takead.road.route import RouteTracker


def idm(v: float, v0: float, gap: float | None, v_lead: float, cfg: ExpertConfig) -> float:
    free = 1.0 - (max(v, 0.0) / max(v0, 0.1)) ** 4
    if gap is None:
        return cfg.a_max * free
    s_star = cfg.min_gap + max(0.0, v * cfg.time_gap + v * (v - v_lead) / (2 * np.sqrt(cfg.a_max * cfg.b_comfort)))
    return cfg.a_max * (free - (s_star / max(gap, 0.1)) ** 2)


class Expert(LaneChoice, SpeedAndStops):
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
