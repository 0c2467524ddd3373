"""Draw one frame of a recording's ``/takead/scene`` channel to a PNG, from the scene messages alone
(``takead data frame``): what Foxglove's 3D panel shows, seen from above — proof that a recording
carries its scene, and a quick look without Foxglove."""

from __future__ import annotations

import math
from pathlib import Path

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from takead.data.mcap_io import readable
from takead.data.mcap_read import corrupt_error
from takead.data.schema import DataError


def _decoder(schema):
    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def scene_state(path: str | Path, index: int) -> tuple[dict, int]:
    """The entities shown after the scene message ``index`` (negative: from the end) and the number
    of scene messages: every update applied in order (deletions first, then entities by id)."""
    path = readable(path)
    with open(path, "rb") as f:
        try:
            reader = make_reader(f)
            summary = reader.get_summary()
        except Exception as exc:  # mcap raises McapError, struct.error, ValueError, ... on bad bytes
            raise corrupt_error(path, exc) from None
        schemas = summary.schemas.values() if summary is not None else []
        schema = next((s for s in schemas if s.name == "foxglove.SceneUpdate"), None)
        if schema is None:
            raise DataError(f"{path}: no foxglove.SceneUpdate channel (add one with `takead data scene {path}`)")
        decode = _decoder(schema)
        try:
            updates = [decode.FromString(m.data) for _, _, m in reader.iter_messages(topics=["/takead/scene"])]
        except DataError:
            raise
        except Exception as exc:
            raise corrupt_error(path, exc) from None
    if not updates or not -len(updates) <= index < len(updates):
        raise DataError(f"{path}: scene message {index} out of range (it has {len(updates)})")
    shown: dict = {}
    for u in updates[: index % len(updates) + 1]:
        for d in u.deletions:
            if d.type == 1:
                shown.clear()
            else:
                shown.pop(d.id, None)
        for e in u.entities:
            shown[e.id] = e
    return shown, len(updates)


def draw_frame(path: str | Path, out: str | Path, index: int = -1, span: float = 60.0) -> int:
    """Render the frame after scene message ``index`` around the ego to ``out`` (PNG); returns the
    number of entities drawn."""
    import matplotlib  # lazy: pyplot only where a figure is drawn, on the Agg backend

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    shown, n = scene_state(path, index)
    fig, ax = plt.subplots(figsize=(8, 4))
    ego = None
    for e in shown.values():
        for line in e.lines:
            ax.plot([p.x for p in line.points], [p.y for p in line.points], lw=1 + 3 * line.thickness,
                    color=(line.color.r, line.color.g, line.color.b), zorder=1 if e.id == "lanes" else 3)
        for cube in e.cubes:
            p, q = cube.pose.position, cube.pose.orientation
            h = 2 * math.atan2(q.z, q.w)
            c, s, lx, ly = math.cos(h), math.sin(h), cube.size.x / 2, cube.size.y / 2
            corners = [(p.x + dx * c - dy * s, p.y + dx * s + dy * c) for dx, dy in ((lx, ly), (lx, -ly), (-lx, -ly), (-lx, ly))]
            ax.add_patch(Polygon(corners, color=(cube.color.r, cube.color.g, cube.color.b), zorder=2))
            if e.id == "ego":  # an ego-frame scene's ego
                ego = (p.x, p.y)
        for t in e.texts:  # the label over the ego (who drives and why)
            ax.text(t.pose.position.x, t.pose.position.y - 4, t.text, fontsize=8, ha="center", zorder=4)
            ego = (t.pose.position.x, t.pose.position.y)
    if ego is not None:
        ax.set_xlim(ego[0] - span / 3, ego[0] + 2 * span / 3)
        ax.set_ylim(ego[1] - span / 4, ego[1] + span / 4)
    ax.set_aspect("equal")
    ax.invert_yaxis()  # highway-env's y points to the right of travel: drawn downwards, as its renderer does
    ax.set_title(f"{Path(path).name}: scene message {index % n} of {n}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return len(shown)
