"""Short-horizon forecasts of the traffic and the collision check of an ego plan.

``TrafficForecast`` predicts every object near the ego once per step (vectorised per lane):
highway-env vehicles follow their target lane and route at their current speed and acceleration,
with their lateral offset decaying towards the lane centre (so a cut-in already under way is
predicted into the ego's lane); other vehicles (pedestrians) keep their velocity; obstacles stay.
``collides`` checks an ego plan (positions and headings at the forecast times) against it with
oriented boxes (separating axes), all in numpy: no deepcopy, no what-if simulation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import StraightLane
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.objects import Landmark, Obstacle

from takead.frame import to_world

LATERAL_TAU = 1.0  # [s] lateral offset of a predicted vehicle decays with this time constant
EGO_MARGIN_LENGTH = 1.0  # [m] the ego's box is inflated by this (front + back) ...
EGO_MARGIN_WIDTH = 0.4  # [m] ... and this (left + right)


def boxes_overlap(c1, h1, l1, w1, c2, h2, l2, w2) -> np.ndarray:
    """Do oriented rectangles overlap? Broadcast over leading dims.

    ``c`` centres (..., 2), ``h`` headings, ``l``/``w`` lengths and widths. Pairs whose circumscribed
    circles do not meet cannot overlap and are answered at once; the separating-axis test runs on the
    rest only (most of a forecast's pairs are far apart). The answer is exactly that of
    :func:`separating_axes` on every pair."""
    d = np.asarray(c2, float) - np.asarray(c1, float)
    shape = np.broadcast_shapes(d.shape[:-1], *(np.shape(x) for x in (h1, l1, w1, h2, l2, w2)))
    reach = 0.5 * (np.hypot(l1, w1) + np.hypot(l2, w2)) + 1e-6  # the margin keeps rounding on the safe side
    near = np.broadcast_to(np.einsum("...i,...i->...", d, d) <= reach * reach, shape)
    out = np.zeros(shape, dtype=bool)
    if near.any():
        pick = lambda x: np.broadcast_to(x, shape)[near]  # noqa: E731
        out[near] = separating_axes(np.broadcast_to(d, (*shape, 2))[near], pick(h1), pick(l1), pick(w1), pick(h2),
                                    pick(l2), pick(w2))
    return out


def separating_axes(d, h1, l1, w1, h2, l2, w2) -> np.ndarray:
    """The separating-axis test of two oriented rectangles, centre offset ``d`` (..., 2) from the first
    to the second, broadcast over leading dims: True where they overlap."""
    u1 = np.stack([np.cos(h1), np.sin(h1)], -1)
    v1 = np.stack([-np.sin(h1), np.cos(h1)], -1)
    u2 = np.stack([np.cos(h2), np.sin(h2)], -1)
    v2 = np.stack([-np.sin(h2), np.cos(h2)], -1)
    separated = np.zeros(np.broadcast_shapes(d.shape[:-1], np.shape(l1), np.shape(l2)), dtype=bool)
    for a in (u1, v1, u2, v2):
        dist = np.abs(np.sum(d * a, -1))
        r1 = 0.5 * l1 * np.abs(np.sum(u1 * a, -1)) + 0.5 * w1 * np.abs(np.sum(v1 * a, -1))
        r2 = 0.5 * l2 * np.abs(np.sum(u2 * a, -1)) + 0.5 * w2 * np.abs(np.sum(v2 * a, -1))
        separated |= dist > r1 + r2
    return ~separated


def lane_sequence(network, first, rest) -> list:
    """The lanes a vehicle will follow: ``first`` (a lane index), then the route entries ``rest``."""
    lanes = [network.get_lane(first)]
    previous = first
    for index in rest:
        if index[0] != previous[1] or index[0] not in network.graph or index[1] not in network.graph[index[0]]:
            break
        n = len(network.graph[index[0]][index[1]])
        lane_id = index[2] if index[2] is not None else min(previous[2], n - 1)
        previous = (index[0], index[1], lane_id)
        lanes.append(network.get_lane(previous))
    return lanes


def positions_along(lanes: list, s: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions and headings at longitudinal ``s`` (from the start of ``lanes[0]``) and
    lateral ``r`` along a sequence of lanes; past the last lane, its geometry extends."""
    s = np.asarray(s, dtype=float)
    pos = np.empty((len(s), 2))
    heading = np.empty(len(s))
    offset = 0.0
    todo = np.ones(len(s), dtype=bool)
    for k, lane in enumerate(lanes):
        last = k == len(lanes) - 1
        sel = todo & ((s < offset + lane.length) | last)
        if sel.any():
            ls = s[sel] - offset
            if isinstance(lane, StraightLane):  # its position() is plain numpy arithmetic
                pos[sel] = lane.position(ls[:, None], r[sel][:, None])
                heading[sel] = lane.heading_at(ls)
            else:
                pos[sel] = [lane.position(a, b) for a, b in zip(ls, r[sel])]
                heading[sel] = [lane.heading_at(a) for a in ls]
            todo &= ~sel
        offset += lane.length
        if not todo.any():
            break
    return pos, heading


def _future_route(vehicle) -> list:
    target = vehicle.target_lane_index
    route = list(vehicle.route or [])
    for i, index in enumerate(route):
        if index[:2] == target[:2]:
            return route[i + 1:]
    for i, index in enumerate(route):
        if index[0] == target[1]:
            return route[i:]
    return []


def predict_object(obj, network, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (T, 2) and headings (T,) of one road object at ``times``."""
    if isinstance(obj, Obstacle) or (obj.speed == 0 and not isinstance(obj, ControlledVehicle)):
        return np.repeat(np.asarray(obj.position, float)[None], len(times), 0), np.full(len(times), obj.heading)
    acc = float(getattr(obj, "action", {}).get("acceleration", 0.0))
    v = max(obj.speed, 0.0)
    if acc < 0:  # braking to a stop: never predict driving backwards
        t_stop = v / -acc
        tt = np.minimum(times, t_stop)
        dist = v * tt + 0.5 * acc * tt**2
    else:
        dist = v * times + 0.5 * acc * times**2
    if isinstance(obj, ControlledVehicle):
        target = obj.target_lane_index
        lane = network.get_lane(target)
        s0, r0 = lane.local_coordinates(obj.position)
        lanes = lane_sequence(network, target, _future_route(obj))
        return positions_along(lanes, s0 + dist, r0 * np.exp(-times / LATERAL_TAU))
    direction = np.array([np.cos(obj.heading), np.sin(obj.heading)])
    return obj.position + dist[:, None] * direction, np.full(len(times), obj.heading)


@dataclass
class TrafficForecast:
    """Predicted boxes of the objects near the ego at ``times`` (seconds from now)."""

    times: np.ndarray  # (T,)
    positions: np.ndarray  # (N, T, 2)
    headings: np.ndarray  # (N, T)
    lengths: np.ndarray  # (N,)
    widths: np.ndarray  # (N,)
    objects: list
    now: np.ndarray  # (N, 4): x, y, heading, speed at the time of the forecast

    @classmethod
    def of(cls, env, horizon: float = 3.0, dt: float = 0.2, radius: float = 80.0) -> TrafficForecast:
        ego, road = env.vehicle, env.road
        times = np.arange(1, int(round(horizon / dt)) + 1) * dt
        objects = [o for o in [*road.vehicles, *road.objects] if o is not ego and not isinstance(o, Landmark)]
        if objects:  # one vectorised distance test instead of one norm per object
            d = np.array([o.position for o in objects], dtype=float) - ego.position
            reach = radius + np.array([o.speed for o in objects], dtype=float) * horizon
            objects = [o for o, near in zip(objects, np.sqrt(np.einsum("ij,ij->i", d, d)) < reach) if near]
        n, t = len(objects), len(times)
        positions, headings = np.zeros((n, t, 2)), np.zeros((n, t))
        for i, o in enumerate(objects):
            positions[i], headings[i] = predict_object(o, road.network, times)
        lengths = np.array([o.LENGTH for o in objects], dtype=float)
        widths = np.array([o.WIDTH for o in objects], dtype=float)
        now = np.array([[*o.position, o.heading, o.speed] for o in objects], dtype=float).reshape(n, 4)
        return cls(times, positions, headings, lengths, widths, objects, now)

    def upto(self, horizon: float) -> TrafficForecast:
        k = int(np.searchsorted(self.times, horizon + 1e-9))
        return TrafficForecast(self.times[:k], self.positions[:, :k], self.headings[:, :k], self.lengths,
                               self.widths, self.objects, self.now)

    def collides(self, ego, positions: np.ndarray, headings: np.ndarray,
                 ignore_rear: bool = True) -> tuple[bool, float, object]:
        """Does the ego following ``positions``/``headings`` (at ``self.times``) hit anything?

        Returns (hit, time of the first hit, the object). Vehicles that are behind the ego and
        heading the same way are ignored when ``ignore_rear`` (they would run into us)."""
        n = len(self.objects)
        if n == 0:
            return False, np.inf, None
        t = min(len(self.times), len(positions))
        xy, h, v = self.now[:, :2], self.now[:, 2], self.now[:, 3]
        keep = np.ones(n, dtype=bool)
        if ignore_rear:  # behind us, heading our way and moving: they would run into us
            along = (xy - ego.position) @ np.array([np.cos(ego.heading), np.sin(ego.heading)])
            keep = ~((along < -(ego.LENGTH + self.lengths) / 2 + 0.5) & (np.cos(h - ego.heading) > 0.7) & (v > 0.1))
        if not keep.any():
            return False, np.inf, None
        # the inflated box; objects already inside it now (squeezing past) are checked against the real box
        near = boxes_overlap(np.asarray(ego.position, float), ego.heading, ego.LENGTH + EGO_MARGIN_LENGTH,
                             ego.WIDTH + EGO_MARGIN_WIDTH, xy[keep], h[keep], self.lengths[keep], self.widths[keep])
        length = np.where(near, ego.LENGTH, ego.LENGTH + EGO_MARGIN_LENGTH)[:, None]
        width = np.where(near, ego.WIDTH, ego.WIDTH + EGO_MARGIN_WIDTH)[:, None]
        hit = boxes_overlap(positions[None, :t], headings[None, :t], length, width, self.positions[keep, :t],
                            self.headings[keep, :t], self.lengths[keep, None], self.widths[keep, None])
        if not hit.any():
            return False, np.inf, None
        rows = np.argwhere(hit)
        i, k = rows[np.argmin(rows[:, 1])]
        return True, float(self.times[k]), self.objects[int(np.flatnonzero(keep)[i])]


def rollout_held_control(ego, acceleration: float, steering: float, times: np.ndarray, dt: float = 0.1):
    """The ego holding (acceleration [m/s²], wheel angle [rad]): highway-env's bicycle model."""
    x, y = float(ego.position[0]), float(ego.position[1])
    h, v = float(ego.heading), float(ego.speed)
    out_p, out_h = np.zeros((len(times), 2)), np.zeros(len(times))
    beta = np.arctan(0.5 * np.tan(steering))
    t, k = 0.0, 0
    while k < len(times):
        x += v * np.cos(h + beta) * dt
        y += v * np.sin(h + beta) * dt
        h += v * np.sin(beta) / (ego.LENGTH / 2) * dt
        v = max(v + acceleration * dt, 0.0)
        t += dt
        if t >= times[k] - 1e-9:
            out_p[k], out_h[k] = (x, y), h
            k += 1
    return out_p, out_h


def trajectory_in_world(ego, points: np.ndarray, point_dt: float, times: np.ndarray):
    """Ego-frame waypoints (K, 2) at ``point_dt, 2·point_dt, …`` → world positions and headings
    at ``times`` (linear interpolation from the ego's current pose)."""
    pts = np.vstack([[0.0, 0.0], np.asarray(points, float)])
    tk = np.arange(len(pts)) * point_dt
    x = np.interp(times, tk, pts[:, 0])
    y = np.interp(times, tk, pts[:, 1])
    dx = np.interp(times + 0.05, tk, pts[:, 0]) - np.interp(times - 0.05, tk, pts[:, 0])  # direction of travel
    dy = np.interp(times + 0.05, tk, pts[:, 1]) - np.interp(times - 0.05, tk, pts[:, 1])
    rel_h = np.where(np.hypot(dx, dy) > 1e-6, np.arctan2(dy, dx), 0.0)
    return to_world(np.stack([x, y], -1), ego.position, ego.heading), ego.heading + rel_h
