"""Turning driven steps into sample records: observation, expert labels, ground truth, meta.

An :class:`EpisodeRecorder` follows one episode: every step it keeps the policy's view, the
expert's labels and the world positions of every object; at the end it fills in each sample's
ground-truth agent futures (the perception heads' prediction targets) from what really happened.
"""

from __future__ import annotations

import numpy as np
from highway_env.vehicle.objects import Landmark

from takead.actors.expert import PLAN_DT, PLAN_POINTS
from takead.actors.expert_output import ExpertOutput
from takead.data.scene import (
    EGO_RGBA,
    EXPERT_PLAN_RGBA,
    POLICY_PLAN_RGBA,
    STATIC_RGBA,
    VEHICLE_RGBA,
    scene_update,
)
from takead.frame import to_ego, to_world


def scene_of(env, with_lanes: bool) -> dict:
    """The Foxglove scene of the current state (world frame)."""
    ego = env.vehicle
    vehicles = []
    for o in [*env.road.vehicles, *env.road.objects]:
        if isinstance(o, Landmark):
            continue
        rgba = EGO_RGBA if o is ego else (VEHICLE_RGBA if o.speed > 0 or hasattr(o, "target_speed") else STATIC_RGBA)
        vehicles.append((float(o.position[0]), float(o.position[1]), float(o.heading), float(o.LENGTH),
                         float(o.WIDTH), rgba, f"v{getattr(o, 'uid', id(o))}"))
    lanes = None
    if with_lanes:
        lanes = []
        for lane in env.road.network.lanes_list():
            s = np.linspace(0, lane.length, max(2, int(lane.length // 5) + 1))
            lanes.append([tuple(map(float, lane.position(x, 0))) for x in s])
    pose = (float(ego.position[0]), float(ego.position[1]), float(ego.heading))
    return {"vehicles": vehicles, "lanes": lanes, "frame": "world", "ego": pose}


def lanes_of(env) -> list:
    """Every lane centreline of the road network (world frame), for a scene's ``lanes``."""
    return scene_of(env, with_lanes=True)["lanes"]


def segment_scenes(items: list[tuple[dict, dict, dict]], lanes: list) -> list[bytes]:
    """Encoded SceneUpdates of one stored segment, one per sample: the segment's first clears the
    view and draws the lanes, every one draws the vehicles, the expert's plan (green), the policy's
    (red, where recorded) and who drives and why (a label over the ego)."""
    out, ids = [], set()
    for k, (arrays, meta, scene) in enumerate(items):
        x, y, heading = scene["ego"]
        paths = [("plan/expert", to_world(arrays["expert/plan"], (x, y), heading), EXPERT_PLAN_RGBA)]
        if "policy/plan" in arrays:
            paths.append(("plan/policy", to_world(arrays["policy/plan"], (x, y), heading), POLICY_PLAN_RGBA))
        label = f"{meta.get('kind', 'demo')}: {meta.get('trigger', '')} ({meta.get('scenario', '')} #{meta.get('seed', '')})"
        full = {**scene, "lanes": lanes if k == 0 else None, "paths": paths, "labels": [("state", label, x, y)]}
        update, ids = scene_update(full, int(round(float(meta.get("time", 0.0)) * 1e9)), ids, clear=k == 0)
        out.append(update.encode())
    return out


class EpisodeRecorder:
    """Collects the samples of one episode and completes their ground-truth futures."""

    def __init__(self, meta: dict, scene: bool = True, lanes: bool = True):
        self.meta = dict(meta)
        self.scene, self.lanes = scene, lanes  # lanes: in the scene of the first sample held (demos)
        self.samples: list[tuple[dict, dict, dict | None]] = []
        self.tracks: list[dict[int, np.ndarray]] = []  # per step: uid -> world position
        self.poses: list[tuple[np.ndarray, float]] = []  # per step: ego position, heading
        self.sample_track: list[int] = []  # per sample: its step's index in ``tracks``

    def record(self, env, obs: dict, truth: dict, expert: ExpertOutput, step: int, extra_meta: dict | None = None,
               policy: dict | None = None) -> None:
        arrays = {f"obs/{k}": v for k, v in obs.items()}
        arrays.update({
            "expert/action": expert.action.astype(np.float32),
            "expert/control": np.array([expert.control.throttle, expert.control.brake, expert.control.steer], np.float32),
            "expert/bins": np.array(expert.bins, np.int64),
            "expert/plan": expert.plan.astype(np.float32),
            "truth/agents": truth["agents"],
            "truth/agent_ids": truth["agent_ids"],
        })
        for k, v in (policy or {}).items():
            arrays[f"policy/{k}"] = v
        meta = {**self.meta, "step": step, "time": round(float(env.time), 3), **(extra_meta or {})}
        scene = scene_of(env, with_lanes=self.lanes and not self.samples) if self.scene else None
        self.samples.append((arrays, meta, scene))
        self.sample_track.append(len(self.tracks))
        self.track(env)

    def track(self, env) -> None:
        """Remember where everything is this step without keeping a sample (for the futures of
        samples recorded only on some steps, as takeovers are)."""
        ego = env.vehicle
        self.tracks.append({getattr(o, "uid", -1): np.array(o.position, float)
                            for o in [*env.road.vehicles, *env.road.objects]})
        self.poses.append((np.array(ego.position, float), float(ego.heading)))

    def pop_ready(self, dt: float) -> list[tuple[dict, dict, dict | None]]:
        """The oldest samples whose whole future (3 s) has been tracked, completed and removed:
        a long episode streams its samples as it goes instead of holding them to the end."""
        need = int(np.ceil(PLAN_POINTS * PLAN_DT / dt))
        n = 0
        while n < len(self.samples) and self.sample_track[n] + need < len(self.tracks):
            n += 1
        return self._complete(n, dt)

    def finish(self, dt: float) -> list[tuple[dict, dict, dict | None]]:
        """Fill ``truth/future`` (positions at +0.5 … +3 s in each sample's ego frame) and
        ``truth/future_valid`` (0 past the end of the episode or once an object is gone) of every
        sample still held, and return them."""
        return self._complete(len(self.samples), dt)

    def _complete(self, count: int, dt: float) -> list[tuple[dict, dict, dict | None]]:
        tracks = self.tracks
        horizon = np.arange(1, PLAN_POINTS + 1) * PLAN_DT / dt  # in steps, may be fractional
        done, self.samples = self.samples[:count], self.samples[count:]
        done_tracks, self.sample_track = self.sample_track[:count], self.sample_track[count:]
        for (arrays, _, _), k in zip(done, done_tracks):
            ids = arrays["truth/agent_ids"]
            world = np.zeros((len(ids), PLAN_POINTS, 2))
            valid = np.zeros((len(ids), PLAN_POINTS), np.uint8)
            origin, heading = self.poses[k]
            for i, uid in enumerate(ids):
                if uid < 0:
                    continue
                for j, h in enumerate(horizon):
                    lo, hi = k + int(np.floor(h)), k + int(np.ceil(h))
                    if hi >= len(tracks) or uid not in tracks[lo] or uid not in tracks[hi]:
                        break
                    w = (k + h) - lo
                    world[i, j] = tracks[lo][uid] * (1 - w) + tracks[hi][uid] * w
                    valid[i, j] = 1
            future = np.where(valid[..., None] == 1, to_ego(world, origin, heading), 0.0).astype(np.float32)
            arrays["truth/future"], arrays["truth/future_valid"] = future, valid
        return done
