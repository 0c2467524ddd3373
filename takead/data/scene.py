"""What Foxglove draws and plots of a recording: ``foxglove.SceneUpdate`` messages (protobuf, built
with foxglove-sdk's typed schemas) and a JSON channel of per-step scalars.

A scene holds one cube entity per vehicle, a persistent ``lanes`` entity of line strips (sent once
per episode), optional paths (the policy's and the expert's plans, as line strips in the world frame)
and optional text labels (the takeover state). Entities never expire on their own: vehicles that
are gone are deleted by id.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from foxglove.messages import (
    Color,
    CubePrimitive,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from takead.data.schema import DataError

SCENE_SCHEMA = SceneUpdate.get_schema()  # name foxglove.SceneUpdate, encoding protobuf, a FileDescriptorSet
LANE_THICKNESS = 0.15
PATH_THICKNESS = 0.3
LANE_COLOR = (0.6, 0.6, 0.6, 1.0)
# the palette of every scene the project draws
EGO_RGBA = (0.2, 0.85, 0.3, 1.0)
VEHICLE_RGBA = (0.35, 0.6, 0.95, 1.0)
STATIC_RGBA = (0.95, 0.8, 0.2, 1.0)
EMERGENCY_RGBA = (0.95, 0.2, 0.2, 1.0)
EXPERT_PLAN_RGBA = (0.1, 0.9, 0.3, 1.0)
POLICY_PLAN_RGBA = (0.95, 0.25, 0.2, 1.0)
VEHICLE_HEIGHT = 1.5

# The per-step scalars channel: JSON, one flat object per sample, every field plot-able in Foxglove
SCALARS_SCHEMA_NAME = "takead.StepScalars"
SCALAR_FIELDS: dict[str, str] = {
    "speed": "ego speed [m/s]",
    "expert_throttle": "the expert's label", "expert_brake": "the expert's label", "expert_steer": "the expert's label",
    "policy_throttle": "the policy's control (rollout samples)", "policy_brake": "the policy's control",
    "policy_steer": "the policy's control",
    "policy_top1_traj": "probability of the policy's most likely vocabulary entry",
    "policy_top1_throttle": "top-1 probability of each control group", "policy_top1_brake": "",
    "policy_top1_steer": "",
    "takeover": "1 while the expert drives, else 0",
}
SCALARS_JSON_SCHEMA: dict = {
    "type": "object",
    "title": SCALARS_SCHEMA_NAME,
    "properties": {**{k: {"type": "number", "description": d} for k, d in SCALAR_FIELDS.items()},
                   **{k: {"type": "string"} for k in ("trigger", "kind", "driver", "scenario")}},
}


def _time(ns: int) -> Timestamp:
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _vec(x: float, y: float, z: float = 0.0) -> Vector3:
    return Vector3(x=float(x), y=float(y), z=float(z))


def _color(rgba: Sequence[float], what: str) -> Color:
    if len(rgba) != 4 or not all(0.0 <= float(c) <= 1.0 for c in rgba):
        raise DataError(f"scene {what}: colour must be 4 numbers (r, g, b, a) in [0, 1], got {tuple(rgba)!r}")
    r, g, b, a = map(float, rgba)
    return Color(r=r, g=g, b=b, a=a)


UPRIGHT = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
IDENTITY = Pose(position=_vec(0, 0, 0), orientation=UPRIGHT)


def _strip(points, thickness: float, color: Color) -> LinePrimitive:
    return LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=IDENTITY, thickness=thickness,
                         points=[Point3(x=float(px), y=float(py), z=0.0) for px, py in points], color=color)


def scene_update(scene: dict, log_time_ns: int, previous_ids: set[str] = frozenset(),
                 clear: bool = False) -> tuple[SceneUpdate, set[str]]:
    """A SceneUpdate for ``scene`` and the vehicle ids it holds.

    ``scene`` is ``{"vehicles": [(x, y, heading, length, width, rgba, id), ...], "lanes": [[(x, y), ...],
    ...] or None, "paths": [(id, [(x, y), ...], rgba), ...], "labels": [(id, text, x, y), ...],
    "frame": "world"}`` (``paths`` and ``labels`` optional). Vehicles in ``previous_ids`` that are
    gone are deleted by id; ``lanes`` stays. ``clear`` first deletes every entity shown (a new
    episode or takeover segment starts).
    """
    frame, ts = str(scene.get("frame", "world")), _time(log_time_ns)

    def entity(eid: str, **prims) -> SceneEntity:
        return SceneEntity(timestamp=ts, frame_id=frame, id=eid, **prims)

    entities, ids = [], set()
    for v in scene.get("vehicles") or ():
        if len(v) != 7:
            raise DataError(f"scene vehicle must be (x, y, heading, length, width, rgba, id), got {v!r}")
        x, y, heading, length, width, rgba, vid = v
        vid = str(vid)
        ids.add(vid)
        pose = Pose(position=_vec(x, y, VEHICLE_HEIGHT / 2),
                    orientation=Quaternion(x=0.0, y=0.0, z=math.sin(heading / 2), w=math.cos(heading / 2)))
        entities.append(entity(vid, cubes=[CubePrimitive(pose=pose, size=_vec(length, width, VEHICLE_HEIGHT),
                                                         color=_color(rgba, f"vehicle {vid!r}"))]))
    if scene.get("lanes") is not None:
        color = _color(LANE_COLOR, "lanes")
        entities.append(entity("lanes", lines=[_strip(lane, LANE_THICKNESS, color) for lane in scene["lanes"]]))
    for pid, points, rgba in scene.get("paths") or ():
        entities.append(entity(str(pid), lines=[_strip(points, PATH_THICKNESS, _color(rgba, f"path {pid!r}"))]))
    for lid, text, x, y in scene.get("labels") or ():
        label = TextPrimitive(pose=Pose(position=_vec(x, y, VEHICLE_HEIGHT + 1.0), orientation=UPRIGHT),
                              billboard=True, font_size=14.0, scale_invariant=True,
                              color=Color(r=1.0, g=1.0, b=1.0, a=1.0), text=str(text))
        entities.append(entity(str(lid), texts=[label]))
    deletions = [SceneEntityDeletion(timestamp=ts, type=SceneEntityDeletionType.All)] if clear else \
        [SceneEntityDeletion(timestamp=ts, type=SceneEntityDeletionType.MatchingId, id=i)
         for i in sorted(set(previous_ids) - ids)]
    return SceneUpdate(deletions=deletions, entities=entities), ids


def _top1(arrays: dict, key: str) -> float | None:
    a = arrays.get(key)
    return float(np.max(a)) if a is not None and np.size(a) else None


def step_scalars(arrays: dict, meta: dict) -> dict:
    """The plot-able scalars of one sample (:data:`SCALARS_JSON_SCHEMA`): what the expert labels and
    the policy chose, its top-1 probabilities, the speed and who drives; fields a sample lacks are left out."""
    out: dict = {}
    ego = arrays.get("obs/ego")
    if ego is not None:
        out["speed"] = float(ego[0])
    for who in ("expert", "policy"):
        control = arrays.get(f"{who}/control")
        if control is not None:
            out.update({f"{who}_{k}": float(v) for k, v in zip(("throttle", "brake", "steer"), control)})
    for k in ("traj", "throttle", "brake", "steer"):
        if (p := _top1(arrays, f"policy/{k}_probs")) is not None:
            out[f"policy_top1_{k}"] = p
    out["takeover"] = 1.0 if meta.get("kind") == "takeover" else 0.0  # demos have no kind: the expert just drives
    out.update({k: str(meta[k]) for k in ("trigger", "kind", "driver", "scenario") if k in meta})
    return out


EGO_SIZE = (5.0, 2.0)  # highway-env's vehicle: length, width [m]


def ego_frame_scene(arrays: dict) -> dict:
    """A scene (frame ``ego``: x forward, y to the right) from one sample alone, for recordings made
    without scenes: the ego box, the noise-free agents (``truth/agents``), the lanes the policy saw,
    and the expert's and the policy's plans."""
    vehicles = [(0.0, 0.0, 0.0, *EGO_SIZE, EGO_RGBA, "ego")]
    for k, (x, y, _, _, c, s, length, width, emergency, valid) in enumerate(np.asarray(arrays["truth/agents"], float)):
        if valid > 0:
            rgba = EMERGENCY_RGBA if emergency > 0 else VEHICLE_RGBA
            vehicles.append((x, y, math.atan2(s, c), length, width, rgba, f"agent{k}"))
    lanes = [[tuple(p) for p in lane] for lane, attrs in zip(arrays["obs/lanes"], arrays["obs/lane_attrs"]) if attrs[0] > 0]
    paths = [("plan/expert", [tuple(p) for p in np.asarray(arrays["expert/plan"], float)], EXPERT_PLAN_RGBA)]
    if "policy/plan" in arrays:
        paths.append(("plan/policy", [tuple(p) for p in np.asarray(arrays["policy/plan"], float)], POLICY_PLAN_RGBA))
    return {"vehicles": vehicles, "lanes": lanes, "paths": paths, "frame": "ego"}  # lanes: this step's, every step
