"""The policy's observation: an imperfect, range-limited, vectorised scene in the ego frame.

Built from highway-env's true state with numpy (not the pandas Kinematics observation), on any
highway-env road network. The ego frame has x forward and y to the right, as highway-env's world
frame for a vehicle heading along +x (positive steering turns right).

* ``agents`` ``(N_a, 10)``: :data:`AGENT_FEATURES` of the nearest agents inside the box, after
  occlusion, dropout and noise; slot ``i`` corresponds to slot ``i`` of the noise-free truth
  (``valid = 0`` where the agent was missed), which is what detection-style denoising trains on.
* ``lanes`` ``(N_m, P, 2)`` and ``lane_attrs`` ``(N_m, 10)``: lane centrelines inside the box,
  resampled to ``P`` points, with :data:`LANE_FEATURES` (speed limit, on-route flag, regulation
  state one-hot and stop-line position).
* ``ego`` ``(3,)``: speed [m/s], acceleration [m/s²], steering (normalised to [-1, 1]).
* ``command`` ``(7,)``: one-hot of :data:`takead.road.route.COMMANDS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.observation import ObservationType
from highway_env.vehicle.objects import Landmark

from takead.config import ObservationConfig
from takead.frame import to_ego
from takead.road.route import COMMANDS, LANE_FOLLOW, RouteTracker
from takead.road.traffic import REGULATION_STATES

AGENT_FEATURES = ("x", "y", "vx", "vy", "cos_h", "sin_h", "length", "width", "emergency", "valid")
LANE_FEATURES = ("valid", "speed_limit", "on_route", *(f"reg_{s}" for s in REGULATION_STATES), "reg_x", "reg_y")
EGO_FEATURES = ("speed", "acceleration", "steer", "siren")  # siren only with ObservationConfig.siren_range > 0


def ego_features(cfg: ObservationConfig) -> tuple[str, ...]:
    return EGO_FEATURES if cfg.siren_range > 0 else EGO_FEATURES[:3]
STEERING_RANGE = np.pi / 4  # highway-env's ContinuousAction default, used to normalise steering


@dataclass
class LaneCache:
    """Lane centrelines of one road network sampled once, in the world frame."""

    points: np.ndarray  # (M, 2)
    lane_of_point: np.ndarray  # (M,)
    indices: list  # lane index per lane
    speed_limit: np.ndarray  # (L,)
    on_route: np.ndarray  # (L,) bool

    @classmethod
    def build(cls, network, spacing: float, route_edges: set | None = None) -> LaneCache:
        points, owner, indices, limits, on_route = [], [], [], [], []
        for k, (index, lane) in enumerate(network.lanes_dict().items()):
            s = np.append(np.arange(0.0, lane.length, spacing), lane.length)
            points.append(np.array([lane.position(float(x), 0.0) for x in s]))
            owner.append(np.full(len(s), k))
            indices.append(index)
            limits.append(lane.speed_limit if lane.speed_limit is not None else 0.0)
            on_route.append(route_edges is not None and index[:2] in route_edges)
        return cls(
            np.concatenate(points), np.concatenate(owner), indices,
            np.asarray(limits, dtype=np.float64), np.asarray(on_route, dtype=bool),
        )


def observation_space(cfg: ObservationConfig) -> spaces.Dict:
    box = lambda *shape: spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float32)  # noqa: E731
    return spaces.Dict({
        "agents": box(cfg.max_agents, len(AGENT_FEATURES)),
        "lanes": box(cfg.max_lanes, cfg.lane_points, 2),
        "lane_attrs": box(cfg.max_lanes, len(LANE_FEATURES)),
        "ego": box(len(ego_features(cfg))),
        "command": box(len(COMMANDS)),
    })


class SceneObserver:
    """Builds observations (and the matching noise-free truth) for one episode."""

    def __init__(self, cfg: ObservationConfig, rng: np.random.Generator, tracker: RouteTracker | None = None):
        self.cfg = cfg
        self.rng = rng
        self.tracker = tracker
        self._cache: LaneCache | None = None
        self._network = None
        self.truth: dict[str, np.ndarray] = {}

    def lane_cache(self, network) -> LaneCache:
        if self._network is not network:
            edges = self.tracker.route.edges if self.tracker else None
            self._cache = LaneCache.build(network, self.cfg.lane_spacing, edges)
            self._network = network
        return self._cache

    def _in_box(self, xy: np.ndarray) -> np.ndarray:
        c = self.cfg
        return (xy[..., 0] >= -c.back) & (xy[..., 0] <= c.front) & (np.abs(xy[..., 1]) <= c.side)

    def observe(self, env) -> dict[str, np.ndarray]:
        ego = env.vehicle
        road = env.road
        origin, heading = np.asarray(ego.position, dtype=np.float64), float(ego.heading)
        agents, truth, ids = self._agents(road, ego, origin, heading)
        lanes, attrs = self._lanes(road, origin, heading)
        command = np.zeros(len(COMMANDS), dtype=np.float32)
        command[self.tracker.command() if self.tracker else LANE_FOLLOW] = 1.0
        action = getattr(ego, "action", None) or {}
        values = [ego.speed, action.get("acceleration", 0.0), action.get("steering", 0.0) / STEERING_RANGE]
        if self.cfg.siren_range > 0:
            values.append(self._siren(road, ego, origin, heading))
        ego_state = np.array(values, dtype=np.float32)
        self.truth = {"agents": truth, "agent_ids": ids}
        return {"agents": agents, "lanes": lanes, "lane_attrs": attrs, "ego": ego_state, "command": command}

    def _siren(self, road, ego, origin, heading) -> float:
        """1.0 while an emergency vehicle is behind the ego within ``siren_range`` (heard, not seen)."""
        sirens = [v.position for v in road.vehicles if v is not ego and getattr(v, "is_emergency", False)]
        if not sirens:
            return 0.0
        xy = to_ego(np.asarray(sirens, dtype=np.float64), origin, heading)
        return float(np.any((xy[:, 0] < 0) & (np.hypot(xy[:, 0], xy[:, 1]) <= self.cfg.siren_range)))

    # -- agents -------------------------------------------------------------------------------
    def _agents(self, road, ego, origin, heading):
        cfg = self.cfg
        others = [v for v in road.vehicles if v is not ego] + [o for o in road.objects if not isinstance(o, Landmark)]
        n_feat = len(AGENT_FEATURES)
        out = np.zeros((cfg.max_agents, n_feat), dtype=np.float32)
        truth = np.zeros((cfg.max_agents, n_feat), dtype=np.float32)
        ids = np.full(cfg.max_agents, -1, dtype=np.int64)
        if not others:
            return out, truth, ids
        pos = np.array([o.position for o in others], dtype=np.float64)
        xy = to_ego(pos, origin, heading)
        inside = np.flatnonzero(self._in_box(xy))
        if inside.size == 0:
            return out, truth, ids
        dist = np.hypot(xy[inside, 0], xy[inside, 1])
        order = inside[np.argsort(dist, kind="stable")][: cfg.max_agents]
        sel = [others[i] for i in order]
        n = len(sel)
        rel_h = np.array([o.heading for o in sel]) - heading
        speed = np.array([o.speed for o in sel], dtype=np.float64)
        length = np.array([o.LENGTH for o in sel])
        width = np.array([o.WIDTH for o in sel])
        feats = np.zeros((n, n_feat))
        feats[:, 0:2] = xy[order]
        feats[:, 2] = speed * np.cos(rel_h)
        feats[:, 3] = speed * np.sin(rel_h)
        feats[:, 4], feats[:, 5] = np.cos(rel_h), np.sin(rel_h)
        feats[:, 6], feats[:, 7] = length, width
        feats[:, 8] = [float(getattr(o, "is_emergency", False)) for o in sel]
        feats[:, 9] = 1.0
        truth[:n] = feats
        ids[:n] = [getattr(o, "uid", id(o) % (2**31)) for o in sel]

        seen = np.ones(n, dtype=bool)
        r = np.hypot(feats[:, 0], feats[:, 1])
        if cfg.occlusion and n > 1:
            rho = 0.35 * np.hypot(length, width)
            theta = np.arctan2(feats[:, 1], feats[:, 0])
            alpha = np.arcsin(np.clip(rho / np.maximum(r, 1e-3), 0, 1))
            gap = np.abs((theta[None, :] - theta[:, None] + np.pi) % (2 * np.pi) - np.pi)  # [i, j]
            hides = (r[:, None] + rho[:, None] < r[None, :]) & (gap < alpha[:, None] - 0.5 * alpha[None, :])
            seen &= ~hides.any(axis=0)
        if cfg.dropout > 0:
            seen &= self.rng.random(n) >= cfg.dropout
        noisy = feats.copy()
        sigma = cfg.pos_noise + cfg.pos_noise_per_m * r
        noisy[:, 0:2] += self.rng.normal(size=(n, 2)) * sigma[:, None]
        noisy[:, 2:4] += self.rng.normal(size=(n, 2)) * cfg.vel_noise
        h_noisy = rel_h + self.rng.normal(size=n) * cfg.heading_noise
        noisy[:, 4], noisy[:, 5] = np.cos(h_noisy), np.sin(h_noisy)
        noisy[~seen] = 0.0
        out[:n] = noisy
        return out, truth, ids

    # -- lanes --------------------------------------------------------------------------------
    def _lanes(self, road, origin, heading):
        cfg = self.cfg
        lanes = np.zeros((cfg.max_lanes, cfg.lane_points, 2), dtype=np.float32)
        attrs = np.zeros((cfg.max_lanes, len(LANE_FEATURES)), dtype=np.float32)
        cache = self.lane_cache(road.network)
        xy = to_ego(cache.points, origin, heading)
        idx = np.flatnonzero(self._in_box(xy))
        if idx.size == 0:
            return lanes, attrs
        owner = cache.lane_of_point[idx]
        starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
        ends = np.r_[starts[1:], idx.size] - 1
        lane_ids = owner[starts]
        dist = np.minimum.reduceat(np.hypot(xy[idx, 0], xy[idx, 1]), starts)
        keep = np.argsort(dist, kind="stable")[: cfg.max_lanes]
        first, last = idx[starts[keep]], idx[ends[keep]]
        u = np.linspace(0.0, 1.0, cfg.lane_points)
        t = first[:, None] + (last - first)[:, None] * u[None, :]
        i0 = np.floor(t).astype(np.int64)
        i1 = np.minimum(i0 + 1, last[:, None])
        w = (t - i0)[..., None]
        k = len(keep)
        lanes[:k] = xy[i0] * (1 - w) + xy[i1] * w
        chosen = lane_ids[keep]
        attrs[:k, 0] = 1.0
        attrs[:k, 1] = cache.speed_limit[chosen]
        attrs[:k, 2] = cache.on_route[chosen]
        attrs[:k, 3] = 1.0  # regulation "none" unless a stop line says otherwise
        stop_lines = getattr(road, "stop_lines", ())
        if stop_lines:
            t_now = road.time
            for row, lane_k in enumerate(chosen):
                index = cache.indices[lane_k]
                for line in stop_lines:
                    if line.lane_index == index:
                        state = REGULATION_STATES.index(line.state(t_now))
                        attrs[row, 3:3 + len(REGULATION_STATES)] = 0.0
                        attrs[row, 3 + state] = 1.0
                        p = road.network.get_lane(index).position(line.s, 0.0)
                        attrs[row, -2:] = to_ego(np.asarray(p), origin, heading)
                        break
        return lanes, attrs


class SceneObservation(ObservationType):
    """highway-env observation type wrapping :class:`SceneObserver` for the scenario envs."""

    def __init__(self, env, observer: SceneObserver):
        super().__init__(env)
        self.observer = observer

    def space(self) -> spaces.Space:
        return observation_space(self.observer.cfg)

    def observe(self):
        return self.observer.observe(self.env)
