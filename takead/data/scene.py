"""Foxglove ``foxglove.SceneUpdate`` messages (JSON encoding) for viewing episodes in Foxglove.

Only what TakeAD draws is filled in: one cube entity per vehicle and one persistent ``lanes``
entity of line strips; every other primitive list is present and empty, as the message layout
requires.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from typing import Any

from takead.data.schema import DataError

SCENE_SCHEMA_NAME = "foxglove.SceneUpdate"
LINE_STRIP = 0
LANE_THICKNESS = 0.15
LANE_COLOR = (0.6, 0.6, 0.6, 1.0)
VEHICLE_HEIGHT = 1.5
_EMPTY = ("arrows", "spheres", "cylinders", "triangles", "texts", "models")


def _obj(props: dict, required: Iterable[str] | None = None) -> dict:
    return {"type": "object", "properties": props, "required": list(props if required is None else required)}


_NUM = {"type": "number"}
_UINT = {"type": "integer", "minimum": 0}
_TIME = {"$ref": "#/$defs/Time"}
_POSE = {"$ref": "#/$defs/Pose"}
_COLOR = {"$ref": "#/$defs/Color"}
_ANY_LIST = {"type": "array", "items": {"type": "object"}}

SCENE_JSON_SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": SCENE_SCHEMA_NAME,
    "description": "An update to the entities displayed in a 3D scene (the fields TakeAD writes)",
    "$defs": {
        "Time": _obj({"sec": _UINT, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}),
        "Vector3": _obj({"x": _NUM, "y": _NUM, "z": _NUM}),
        "Quaternion": _obj({"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM}),
        "Pose": _obj({"position": {"$ref": "#/$defs/Vector3"}, "orientation": {"$ref": "#/$defs/Quaternion"}}),
        "Color": _obj({k: {"type": "number", "minimum": 0, "maximum": 1} for k in "rgba"}),
        "CubePrimitive": _obj({"pose": _POSE, "size": {"$ref": "#/$defs/Vector3"}, "color": _COLOR}),
        "LinePrimitive": _obj({
            "type": {"type": "integer", "enum": [0, 1, 2], "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},
            "pose": _POSE,
            "thickness": _NUM,
            "scale_invariant": {"type": "boolean"},
            "points": {"type": "array", "items": {"$ref": "#/$defs/Vector3"}},
            "color": _COLOR,
            "colors": {"type": "array", "items": _COLOR},
            "indices": {"type": "array", "items": _UINT},
        }),
        "KeyValuePair": _obj({"key": {"type": "string"}, "value": {"type": "string"}}),
        "SceneEntityDeletion": _obj({
            "timestamp": _TIME,
            "type": {"type": "integer", "enum": [0, 1], "description": "0 MATCHING_ID, 1 ALL"},
            "id": {"type": "string"},
        }),
        "SceneEntity": _obj({
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "id": {"type": "string"},
            "lifetime": _TIME,
            "frame_locked": {"type": "boolean"},
            "metadata": {"type": "array", "items": {"$ref": "#/$defs/KeyValuePair"}},
            "cubes": {"type": "array", "items": {"$ref": "#/$defs/CubePrimitive"}},
            "lines": {"type": "array", "items": {"$ref": "#/$defs/LinePrimitive"}},
            **{k: _ANY_LIST for k in _EMPTY},
        }),
    },
    **_obj({
        "deletions": {"type": "array", "items": {"$ref": "#/$defs/SceneEntityDeletion"}},
        "entities": {"type": "array", "items": {"$ref": "#/$defs/SceneEntity"}},
    }),
}


def _time(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _vec(x: float, y: float, z: float) -> dict:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _color(rgba: Sequence[float], what: str) -> dict:
    if len(rgba) != 4 or not all(0.0 <= float(c) <= 1.0 for c in rgba):
        raise DataError(f"scene {what}: colour must be 4 numbers (r, g, b, a) in [0, 1], got {tuple(rgba)!r}")
    return dict(zip("rgba", map(float, rgba)))


def _entity(ns: int, frame: str, eid: str, **prims: list) -> dict:
    out: dict[str, Any] = {
        "timestamp": _time(ns), "frame_id": frame, "id": eid, "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False, "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
        "lines": [], "triangles": [], "texts": [], "models": [],
    }
    out.update(prims)
    return out


def scene_update(scene: dict, log_time_ns: int, previous_ids: set[str] = frozenset()) -> tuple[dict, set[str]]:
    """A SceneUpdate dict for ``scene`` and the vehicle ids it holds.

    ``scene`` is ``{"vehicles": [(x, y, heading, length, width, rgba, id), ...], "lanes": [[(x, y), ...],
    ...] or None, "frame": "world"}``. Entities never expire on their own (zero lifetime): vehicles in
    ``previous_ids`` that are gone are deleted by id, and ``lanes`` (sent once per episode) stays.
    """
    frame = str(scene.get("frame", "world"))
    entities, ids = [], set()
    for v in scene.get("vehicles") or ():
        if len(v) != 7:
            raise DataError(f"scene vehicle must be (x, y, heading, length, width, rgba, id), got {v!r}")
        x, y, heading, length, width, rgba, vid = v
        vid = str(vid)
        ids.add(vid)
        cube = {
            "pose": {"position": _vec(x, y, VEHICLE_HEIGHT / 2),
                     "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(heading / 2), "w": math.cos(heading / 2)}},
            "size": _vec(length, width, VEHICLE_HEIGHT),
            "color": _color(rgba, f"vehicle {vid!r}"),
        }
        entities.append(_entity(log_time_ns, frame, vid, cubes=[cube]))
    lanes = scene.get("lanes")
    if lanes is not None:
        identity = {"position": _vec(0, 0, 0), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
        lines = [
            {"type": LINE_STRIP, "pose": identity, "thickness": LANE_THICKNESS, "scale_invariant": False,
             "points": [_vec(px, py, 0) for px, py in lane], "color": _color(LANE_COLOR, "lanes"),
             "colors": [], "indices": []}
            for lane in lanes
        ]
        entities.append(_entity(log_time_ns, frame, "lanes", lines=lines))
    deletions = [{"timestamp": _time(log_time_ns), "type": 0, "id": i} for i in sorted(set(previous_ids) - ids)]
    return {"deletions": deletions, "entities": entities}, ids


def scene_schema_bytes() -> bytes:
    return json.dumps(SCENE_JSON_SCHEMA, separators=(",", ":")).encode()
