"""Checking MCAP sample files: the full check and recovery of a damaged file, cutting a file to
its first samples, adding scenes, inspecting what a file holds."""

from __future__ import annotations

import json
import os
import shutil
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from takead.data.mcap_io import SAMPLE_TOPIC, SCALARS_TOPIC, SCENE_TOPIC, PathLike, file_hint, readable, recovered_copy
from takead.data.mcap_read import (
    ForeignFile,
    OpenedFile,
    SampleBatch,
    SampleChannel,
    count_samples,
    file_metadata,
    mcap_files,
    sample_channel,
)
from takead.data.scene import SCALARS_JSON_SCHEMA, SCALARS_SCHEMA_NAME, SCENE_SCHEMA, ego_frame_scene, scene_update, step_scalars
from takead.data.schema import (
    BIN_COLUMNS,
    DataError,
)
from takead.io import atomic_path


@dataclass
class CheckResult:
    """Outcome of :func:`check_file`. ``messages`` counts all channels; -1 when the summary is unreadable."""

    path: str
    ok: bool
    messages: int
    error: str = ""
    recovered_path: str | None = None
    recovered_messages: int = 0


def _full_check(path: PathLike) -> int:
    """Read the summary and decode every message with CRCs checked; return the message count."""
    with open(path, "rb") as f:
        opened = OpenedFile(path, f)
        n = 0
        for channel, message in opened.messages():
            n += 1
            if channel.id == opened.channel.id:
                try:
                    opened.codec.decode(message.data)
                except DataError as exc:
                    raise DataError(f"{path}: sample {message.sequence}: {exc}") from None
        if n != opened.summary.statistics.message_count:
            raise DataError(f"{path}: summary counts {opened.summary.statistics.message_count} messages, read {n}")
        return n


def _summary_count(path: PathLike) -> int:
    try:
        with open(path, "rb") as f:
            stats = SeekingReader(f).get_summary().statistics
            return stats.message_count
    except Exception:
        return -1


def _scan(path: PathLike) -> tuple[dict[int, Schema], dict[int, Channel], list[Message | Metadata], str]:
    """Schemas, channels, metadata records and messages of the complete, CRC-valid chunks, up to the first error."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    sample_schema: SampleChannel | None = None
    sample_id = None
    stop = ""
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, validate_crcs=True).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                    if rec.topic == SAMPLE_TOPIC:
                        sample_schema = sample_channel(str(path), schemas.get(rec.schema_id), rec)
                        sample_id = rec.id
                elif isinstance(rec, Message):
                    if rec.channel_id not in channels:
                        raise DataError(f"message on unknown channel {rec.channel_id}")
                    if rec.channel_id == sample_id:
                        sample_schema.decode(rec.data)
                    messages.append(rec)
                elif isinstance(rec, Metadata):
                    messages.append(rec)
        except ForeignFile:
            raise  # a foreign file, not a damaged one
        except Exception as exc:
            stop = f"byte {f.tell()} of {os.fstat(f.fileno()).st_size}: {str(exc) or type(exc).__name__}"
    return schemas, channels, messages, stop


def _copy_layout(f, library: str, schemas: dict[int, Schema], channels: dict[int, Channel]) -> tuple[Writer, dict]:
    """A started writer on ``f`` with the same schemas and channels; the old → new channel ids."""
    w = Writer(f, compression=CompressionType.ZSTD)
    w.start(profile="", library=library)
    sid = {old: w.register_schema(s.name, s.encoding, s.data) for old, s in schemas.items()}
    return w, {old: w.register_channel(c.topic, c.message_encoding, sid.get(c.schema_id, 0), dict(c.metadata))
               for old, c in channels.items()}


def _write_recovered(out: Path, schemas: dict[int, Schema], channels: dict[int, Channel],
                     messages: list[Message | Metadata]) -> None:
    """Write ``messages`` (and metadata records) with the same schemas and channels to ``out`` (via a temporary file)."""
    with atomic_path(out) as tmp, open(tmp, "wb") as f:
        w, cid = _copy_layout(f, "takead recover", schemas, channels)
        for m in messages:
            if isinstance(m, Metadata):
                w.add_metadata(m.name, dict(m.metadata))
                continue
            w.add_message(cid[m.channel_id], log_time=m.log_time, data=m.data, publish_time=m.publish_time,
                          sequence=m.sequence)
        w.finish()
        f.flush()
        os.fsync(f.fileno())


def check_file(path: PathLike, recover: bool = True) -> CheckResult:
    """Check one file; if it is damaged and ``recover``, save its complete chunks beside it.

    OK means the summary reads and every message decodes (sample messages against the schema)
    with CRCs validated. Recovery writes ``<stem>.recovered.mcap`` with the same schemas and
    channels; the original is never modified.
    """
    path = Path(path)
    try:
        return CheckResult(str(path), True, _full_check(path))
    except ForeignFile as exc:
        return CheckResult(str(path), False, _summary_count(path), str(exc))
    except DataError as exc:  # damaged: the hint to run this check is moot here
        result = CheckResult(str(path), False, _summary_count(path), str(exc).replace(f"; {file_hint(path)}", ""))
    if not recover:
        return result
    try:
        schemas, channels, messages, stop = _scan(path)
    except ForeignFile as exc:
        result.error = str(exc)
        return result
    if not any(c.topic == SAMPLE_TOPIC for c in channels.values()):
        return result  # nothing of ours survived: no recovered file
    if stop:
        result.error += f" (the scan of complete chunks stopped at {stop})"
    out = recovered_copy(path)
    _write_recovered(out, schemas, channels, messages)
    result.recovered_path = str(out)
    result.recovered_messages = sum(isinstance(m, Message) for m in messages)
    return result


def cut_samples(path: PathLike, keep: int) -> int:
    """Rewrite a finished file with its first ``keep`` samples and what was written with each (its
    scalars and scene come after it): the tail a crash left written but never acknowledged. The
    original stays beside it as ``<stem>.unindexed`` (with ``keep`` = 0 only that remains); returns
    the samples cut (0: the file holds no more than ``keep``, and is left as it is)."""
    path = Path(path)
    if count_samples(path) <= keep:
        return 0
    schemas, channels, messages, _ = _scan(path)
    samples = {cid for cid, c in channels.items() if c.topic == SAMPLE_TOPIC}
    is_sample = [isinstance(m, Message) and m.channel_id in samples for m in messages]
    end = [i for i, s in enumerate(is_sample) if s][keep] if sum(is_sample) > keep else len(messages)
    backup = path.with_suffix(".unindexed")
    if keep == 0:
        os.replace(path, backup)
    else:
        shutil.copy2(path, backup)
        _write_recovered(path, schemas, channels, messages[:end])
    return sum(is_sample) - keep


def add_scenes(path: PathLike) -> int:
    """Give a recording made without scenes (``--no-scene``, ``rollout.scene=false``, older files)
    a ``/takead/scene`` channel drawn from each sample alone (frame ``ego``:
    :func:`takead.data.scene.ego_frame_scene`) and a ``/takead/scalars`` channel if it lacks one.
    Every existing message is kept; the file is replaced atomically. Returns the scenes added (0 if
    the file already has a scene channel)."""

    path = Path(path)
    with open(path, "rb") as f:
        opened = OpenedFile(path, f)
        topics = {c.topic for c in opened.summary.channels.values()}
        if SCENE_TOPIC in topics:
            return 0
        schemas, channels = dict(opened.summary.schemas), dict(opened.summary.channels)
        messages = [m for _, m in opened.messages()]
        records = list(opened.reader.iter_metadata())
    with atomic_path(path) as tmp, open(tmp, "wb") as out:
        w, cid = _copy_layout(out, "takead data scene", schemas, channels)
        for r in records:
            w.add_metadata(r.name, dict(r.metadata))
        scene_ch = w.register_channel(SCENE_TOPIC, "protobuf", w.register_schema(
            SCENE_SCHEMA.name, SCENE_SCHEMA.encoding, SCENE_SCHEMA.data))
        scalars_ch = None if SCALARS_TOPIC in topics else w.register_channel(SCALARS_TOPIC, "json", w.register_schema(
            SCALARS_SCHEMA_NAME, "jsonschema", json.dumps(SCALARS_JSON_SCHEMA).encode()))
        ids: set[str] = set()
        added = 0
        for m in messages:
            w.add_message(cid[m.channel_id], log_time=m.log_time, data=m.data, publish_time=m.publish_time,
                          sequence=m.sequence)
            if m.channel_id != opened.channel.id:
                continue
            arrays, meta = opened.codec.decode(m.data)
            update, ids = scene_update(ego_frame_scene(arrays), m.log_time, ids)
            w.add_message(scene_ch, log_time=m.log_time, data=update.encode(), publish_time=m.log_time, sequence=added)
            if scalars_ch is not None:
                w.add_message(scalars_ch, log_time=m.log_time, data=json.dumps(step_scalars(arrays, meta)).encode(),
                              publish_time=m.log_time, sequence=added)
            added += 1
        w.finish()
        out.flush()
        os.fsync(out.fileno())
    return added


# -------------------------------------------------------------------------- inspecting
def _stats(batch: SampleBatch) -> dict[str, dict]:
    out = {}
    for f in batch.schema.fields:
        a = batch.arrays[f.name]
        d: dict[str, Any] = {"shape": list(f.shape), "dtype": f.dtype}
        if len(batch) and a[0].size:
            if f.np_dtype.kind == "f":
                x = a.astype(np.float64)
                d.update(mean=float(x.mean()), std=float(x.std()), min=float(x.min()), max=float(x.max()))
            else:
                d.update(min=int(a.min()), max=int(a.max()))
        if f.name == "expert/bins":
            cols = BIN_COLUMNS if a.shape[1:] == (len(BIN_COLUMNS),) else [str(i) for i in range(a.shape[-1])]
            d["value_counts"] = {
                col: {str(v): int(c) for v, c in zip(*np.unique(a[:, j], return_counts=True))} for j, col in enumerate(cols)
            }
        out[f.name] = d
    return out


def inspect_file(path: PathLike) -> dict:
    """Channels, schema, time range, per-field statistics and scenario/trigger counts of one file
    (its recovered copy if it has one)."""
    path = readable(path)
    with open(path, "rb") as f:
        opened = OpenedFile(path, f)
        batch = opened.samples()
    st, summary = opened.summary.statistics, opened.summary
    channels = []
    for c in summary.channels.values():
        s = summary.schemas.get(c.schema_id)
        channels.append({"topic": c.topic, "messages": st.channel_message_counts.get(c.id, 0),
                         "schema": s.name if s else None, "message_encoding": c.message_encoding})
    counts = {k: dict(Counter(str(m.get(k, "(none)")) for m in batch.meta).most_common()) for k in ("scenario", "trigger")}
    return {
        "path": str(path),
        "messages": st.message_count,
        "channels": channels,
        "schema": {"name": opened.schema.name, "version": opened.schema.version},
        "format": opened.codec.format,
        "metadata": file_metadata(path),
        "time": {"start_ns": st.message_start_time, "end_ns": st.message_end_time,
                 "duration_s": (st.message_end_time - st.message_start_time) / 1e9 if st.message_count else 0.0},
        "samples": len(batch),
        "fields": _stats(batch),
        **counts,
    }


def inspect(path: PathLike) -> dict:
    """:func:`inspect_file` of a file, or of every ``*.mcap`` in a directory and below (a replay
    store's ``round-RRR/`` shards): ``{"path", "files": [...]}``."""
    files = mcap_files(path, recursive=True)
    if not files:
        raise DataError(f"{path}: no *.mcap files in it or below")
    return {"path": str(path), "files": [inspect_file(f) for f in files]}

