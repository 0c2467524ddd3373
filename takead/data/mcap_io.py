"""Samples in MCAP files: writing, reading, counting, checking/recovering and inspecting.

One file holds a ``/takead/sample`` channel (one message per step, see :mod:`takead.data.schema`:
the source of truth for training), a ``/takead/scalars`` channel of the same steps' plot-able
scalars (JSON: policy vs expert controls, top-1 probabilities, speed, trigger) and optionally a
``/takead/scene`` channel of Foxglove ``SceneUpdate`` messages (protobuf, foxglove-sdk's schema), so
the same file opens, draws and plots in Foxglove. Chunks are zstd-compressed; :meth:`SampleWriter.flush` closes the
chunk in progress and fsyncs, which bounds what a crash can lose to the steps since the flush.
"""

from __future__ import annotations

import io
import json
import logging
import os
import shutil
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from takead.data.scene import SCALARS_JSON_SCHEMA, SCALARS_SCHEMA_NAME, SCENE_SCHEMA, ego_frame_scene, scene_update, step_scalars
from takead.data.schema import (
    BIN_COLUMNS,
    FORMAT_VERSION,
    LEGACY_MESSAGE_ENCODING,
    LEGACY_SCHEMA_ENCODING,
    MESSAGE_ENCODING,
    SCHEMA_ENCODING,
    SCHEMA_NAME,
    VERSION,
    DataError,
    SampleSchema,
)
from takead.io import atomic_path

SAMPLE_TOPIC = "/takead/sample"
SCENE_TOPIC = "/takead/scene"
SCALARS_TOPIC = "/takead/scalars"
METADATA_NAME = "takead"  # the file's metadata record: format_version, split, round, config ...
PathLike = str | os.PathLike


def _hint(path: PathLike) -> str:
    return (f"run `takead data check {path}` to diagnose it and recover its complete chunks "
            "(every reader then reads the recovered copy)")


RECOVERED = ".recovered.mcap"
log = logging.getLogger("takead.data")
_said: set[str] = set()


def recovered_copy(path: PathLike) -> Path:
    """Where :func:`check_file` saves the complete chunks of a damaged ``path``."""
    p = Path(path)
    return p if p.name.endswith(RECOVERED) else p.with_name(p.name[:-len(".mcap")] + RECOVERED)


def readable(path: PathLike) -> Path:
    """The file to read for ``path``: its recovered copy when ``takead data check`` wrote one beside
    it (the damaged original is not read again), else ``path`` itself. The first time a copy is read
    in this process, it is said once (a warning of the ``takead.data`` logger)."""
    p = Path(path)
    copy = recovered_copy(p)
    if copy != p and copy.is_file():
        if str(p) not in _said:
            _said.add(str(p))
            log.warning("%s: reading its recovered copy %s (its complete chunks, saved by takead data check)", p,
                        copy.name)
        return copy
    return p


class SampleWriter:
    """Write samples, their scalars and optionally Foxglove scene updates to one MCAP file.

    Writes to ``path`` directly (callers rename atomically themselves). Use as a context manager
    or call :meth:`close`; :meth:`flush` makes everything written so far durable.
    """

    def __init__(self, path: PathLike, schema: SampleSchema, scene: bool = True, chunk_size: int = 1 << 20,
                 scalars: bool = True, split: str | None = None, metadata: dict[str, Any] | None = None):
        """``split``: the split of every route the file will hold (``train``, ``val``, ``test``),
        recorded in the sample channel's metadata so that readers can refuse a file of the wrong one.
        ``metadata``: what made the file (round, config, ...), written with ``format_version`` and
        ``split`` as the MCAP metadata record ``takead`` (a non-string value as its JSON)."""
        self.path = str(path)
        self.schema = schema
        self.messages = 0  # on every channel
        self.samples = 0
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="takead")
        sid = self._writer.register_schema(SCHEMA_NAME, SCHEMA_ENCODING, schema.proto.descriptor_set)
        self._sample_channel = self._writer.register_channel(
            SAMPLE_TOPIC, MESSAGE_ENCODING, sid,
            metadata={"format_version": str(FORMAT_VERSION), "schema_version": str(VERSION),
                      "sample_schema": schema.to_json().decode(), **({"split": split} if split else {})},
        )
        record = {"format_version": FORMAT_VERSION, **({"split": split} if split else {}), **(metadata or {})}
        self._writer.add_metadata(METADATA_NAME, {k: v if isinstance(v, str) else json.dumps(v, sort_keys=True)
                                                  for k, v in record.items()})
        self._scene_channel = self._scalars_channel = None
        if scene:
            scid = self._writer.register_schema(SCENE_SCHEMA.name, SCENE_SCHEMA.encoding, SCENE_SCHEMA.data)
            self._scene_channel = self._writer.register_channel(SCENE_TOPIC, "protobuf", scid)
        if scalars:
            vid = self._writer.register_schema(SCALARS_SCHEMA_NAME, "jsonschema", json.dumps(SCALARS_JSON_SCHEMA).encode())
            self._scalars_channel = self._writer.register_channel(SCALARS_TOPIC, "json", vid)
        self._seq = {cid: 0 for cid in (self._sample_channel, self._scene_channel, self._scalars_channel)
                     if cid is not None}
        self._vehicle_ids: set[str] = set()
        self._closed = False
        self._flushed = 0

    def _add(self, channel: int, data: bytes, log_time_ns: int) -> None:
        seq = self._seq[channel]
        self._writer.add_message(channel, log_time=log_time_ns, data=data, publish_time=log_time_ns, sequence=seq)
        self._seq[channel] = (seq + 1) % (1 << 32)
        self.messages += 1

    def write(self, arrays: dict[str, np.ndarray], meta: dict, log_time_ns: int, scene: dict | None = None) -> None:
        """Encode and append one sample; with ``scene`` also a SceneUpdate (if the scene channel is on)."""
        if self._closed:
            raise RuntimeError(f"{self.path}: SampleWriter is closed")
        if not isinstance(log_time_ns, (int, np.integer)) or log_time_ns < 0:
            raise DataError(f"log_time_ns must be a non-negative int, got {log_time_ns!r}")
        log_time_ns = int(log_time_ns)
        data = self.schema.encode(arrays, meta)
        scene_data = None
        if scene is not None and self._scene_channel is not None:
            update, self._vehicle_ids = scene_update(scene, log_time_ns, self._vehicle_ids)
            scene_data = update.encode()
        self._add(self._sample_channel, data, log_time_ns)
        self.samples += 1
        self._add_scalars(arrays, meta, log_time_ns)
        if scene_data is not None:
            self._add(self._scene_channel, scene_data, log_time_ns)

    def _add_scalars(self, arrays: dict, meta: dict, log_time_ns: int) -> None:
        if self._scalars_channel is not None:
            self._add(self._scalars_channel, json.dumps(step_scalars(arrays, meta)).encode(), log_time_ns)

    def write_encoded(self, data: bytes, log_time_ns: int, scene: bytes | None = None,
                      decoded: tuple[dict, dict] | None = None) -> None:
        """Append one sample already encoded by this schema (checked by decoding it first, unless
        the caller passes what this schema's ``decode(data)`` returned), its scalars, and ``scene``
        (an encoded SceneUpdate) if the scene channel is on."""
        if self._closed:
            raise RuntimeError(f"{self.path}: SampleWriter is closed")
        arrays, meta = decoded or self.schema.decode(data)  # refuses a message of the wrong layout, naming the problem
        self._add(self._sample_channel, bytes(data), int(log_time_ns))
        self.samples += 1
        self._add_scalars(arrays, meta, int(log_time_ns))
        if scene is not None and self._scene_channel is not None:
            self._add(self._scene_channel, bytes(scene), int(log_time_ns))

    def flush(self) -> None:
        """Close the chunk in progress and fsync: what was written survives a crash from here on."""
        if self._closed:
            return
        self._writer.flush()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._flushed = self._file.tell()

    def flushed_bytes(self) -> int:
        """The file's length after the last :meth:`flush` (what a crash from here on keeps)."""
        return self._flushed

    def abandon(self) -> None:
        """Close the file as it is, unfinished (after a failed write: finishing would write more);
        what was flushed reads back after recovery (:func:`check_file`)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._file.close()
        except OSError:
            pass  # the buffered bytes could not be written either: they were never flushed

    def close(self) -> None:
        """Finish the file (summary, indexes, footer), fsync and close it. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()

    def __enter__(self) -> SampleWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass
class SampleBatch:
    """Samples stacked along a new first axis, their metadata and the schema they follow."""

    arrays: dict[str, np.ndarray]
    meta: list[dict]
    schema: SampleSchema
    splits: dict[str, str] = field(default_factory=dict)
    """Each file read → the split its sample channel records (files written before it: absent)."""

    def __len__(self) -> int:
        return len(self.meta)


# ---------------------------------------------------------------------------- reading
class _Foreign(DataError):
    """A readable file that is not a TakeAD sample file (recovery cannot help)."""


@dataclass(frozen=True)
class _SampleChannel:
    """A file's sample schema and the message format its sample channel uses (1 or 2)."""

    schema: SampleSchema
    format: int

    def decode(self, data: bytes) -> tuple[dict[str, np.ndarray], dict]:
        return self.schema.decode(data) if self.format == 2 else self.schema.decode_raw_v1(data)

    def decode_many(self, messages, fields=None) -> tuple[dict[str, np.ndarray], list[dict]]:
        if self.format == 2:
            return self.schema.decode_many(messages, fields)
        return self.schema.decode_many_raw_v1(messages, fields)


def _sample_schema(where: str, schema: Schema | None, channel: Channel) -> _SampleChannel:
    """Validate the sample channel's schema and encodings; refuse anything but ours, by name."""
    try:
        return _parse_schema(where, schema, channel)
    except DataError as exc:
        raise _Foreign(str(exc)) from None


def _parse_schema(where: str, schema: Schema | None, channel: Channel) -> _SampleChannel:
    if schema is None:
        raise DataError(f"{where}: channel {channel.topic} has no schema")
    if schema.name != SCHEMA_NAME:
        raise DataError(f"{where}: channel {channel.topic} uses schema {schema.name!r}, expected {SCHEMA_NAME!r}")
    encodings = {(SCHEMA_ENCODING, MESSAGE_ENCODING): 2, (LEGACY_SCHEMA_ENCODING, LEGACY_MESSAGE_ENCODING): 1}
    fmt = encodings.get((schema.encoding, channel.message_encoding))
    if fmt is None:
        raise DataError(f"{where}: channel {channel.topic} has schema encoding {schema.encoding!r} and message encoding "
                        f"{channel.message_encoding!r}; this takead reads {MESSAGE_ENCODING!r} (format 2) and "
                        f"{LEGACY_MESSAGE_ENCODING!r} (format 1)")
    version = channel.metadata.get("schema_version", str(VERSION))
    if version != str(VERSION):
        raise DataError(f"{where}: channel {channel.topic} has schema_version {version!r}, this takead reads {VERSION}")
    if fmt == 1:
        return _SampleChannel(SampleSchema.from_json(schema.data, where=f"{where}: schema {schema.name!r}"), 1)
    got = channel.metadata.get("format_version")
    if got != str(FORMAT_VERSION):
        raise DataError(f"{where}: channel {channel.topic} has format_version {got!r}, this takead reads {FORMAT_VERSION}")
    if "sample_schema" not in channel.metadata:
        raise DataError(f"{where}: channel {channel.topic} lacks its sample_schema metadata")
    sample = SampleSchema.from_json(channel.metadata["sample_schema"].encode(), where=f"{where}: sample_schema")
    if bytes(schema.data) != sample.proto.descriptor_set:
        raise DataError(f"{where}: the protobuf schema of {channel.topic} is not the one its sample_schema metadata "
                        "describes (the file was altered or written by another tool)")
    return _SampleChannel(sample, 2)


def corrupt_error(path: PathLike, exc: BaseException) -> DataError:
    """The error of a file the ``mcap`` readers cannot read (bad magic, a torn chunk, a CRC)."""
    return DataError(f"{path}: truncated or corrupt MCAP file ({type(exc).__name__}: {exc}); {_hint(path)}")


class _Opened:
    """A seeking reader over a complete file, with its summary and sample channel resolved."""

    codec: _SampleChannel

    def __init__(self, path: PathLike, f: io.BufferedReader):
        self.path = str(path)
        try:
            self.reader = SeekingReader(f, validate_crcs=True)
            self.summary = self.reader.get_summary()
        except Exception as exc:  # mcap raises McapError, struct.error, ValueError, ... on bad bytes
            raise corrupt_error(path, exc) from None
        if self.summary is None or self.summary.statistics is None:
            raise DataError(f"{path}: MCAP file has no summary statistics (not finished?); {_hint(path)}")
        chans = [c for c in self.summary.channels.values() if c.topic == SAMPLE_TOPIC]
        if len(chans) != 1:
            raise _Foreign(f"{path}: expected one {SAMPLE_TOPIC} channel, found {len(chans)}")
        self.channel = chans[0]
        self.codec = _sample_schema(self.path, self.summary.schemas.get(self.channel.schema_id), self.channel)
        self.schema = self.codec.schema
        self.n_samples = self.summary.statistics.channel_message_counts.get(self.channel.id, 0)

    def messages(self, topics: list[str] | None = None) -> Iterator[tuple[Channel, Message]]:
        try:
            for _, channel, message in self.reader.iter_messages(topics=topics, log_time_order=False):
                yield channel, message
        except Exception as exc:
            raise corrupt_error(self.path, exc) from None

    def samples(self, fields: list[str] | None = None) -> SampleBatch:
        if fields is not None:
            unknown = [n for n in fields if n not in self.schema.by_name]
            if unknown:
                raise DataError(f"{self.path}: fields {unknown} are not in the file's schema "
                                f"(it has {[f.name for f in self.schema.fields]})")
        payloads = [m.data for _, m in self.messages([SAMPLE_TOPIC])]
        if len(payloads) != self.n_samples:
            raise DataError(f"{self.path}: summary counts {self.n_samples} samples, read {len(payloads)}; {_hint(self.path)}")
        try:
            arrays, meta = self.codec.decode_many(payloads, fields)
        except DataError as exc:
            raise DataError(f"{self.path}: {exc}; {_hint(self.path)}") from None
        split = self.channel.metadata.get("split")
        return SampleBatch(arrays, meta, self.schema, {self.path: split} if split else {})


def read_samples(path: PathLike, fields: list[str] | None = None) -> SampleBatch:
    """Every sample of one finished file (CRCs checked; its recovered copy if it has one), optionally
    only ``fields``."""
    path = readable(path)
    with open(path, "rb") as f:
        return _Opened(path, f).samples(fields)


def mcap_files(path: PathLike, recursive: bool = False) -> list[Path]:
    """``path`` itself if it is a file, else the ``*.mcap`` files in it (``recursive``: in it and
    below, e.g. a replay store's ``round-RRR/`` shards), sorted by path."""
    p = Path(path)
    if p.is_dir():  # a recovered copy stands in for its original (readable), never beside it
        return sorted(f for f in (p.rglob("*.mcap") if recursive else p.glob("*.mcap")) if not f.name.endswith(RECOVERED))
    if not p.exists():
        raise DataError(f"{path}: no such file or directory")
    return [p]


def read_dir(directory: PathLike, fields: list[str] | None = None) -> SampleBatch:
    """All samples of every ``*.mcap`` directly in ``directory`` (sorted by name), concatenated."""
    files = mcap_files(directory) if Path(directory).is_dir() else []
    if not files:
        raise DataError(f"{directory}: no *.mcap files")
    batches = [(f, read_samples(f, fields)) for f in files]
    first_file, first = batches[0]
    for f, b in batches[1:]:
        if b.schema != first.schema:
            raise DataError(f"{f}: its sample schema differs from that of {first_file}")
    arrays = {k: np.concatenate([b.arrays[k] for _, b in batches]) for k in first.arrays}
    return SampleBatch(arrays, [m for _, b in batches for m in b.meta], first.schema,
                       {f: s for _, b in batches for f, s in b.splits.items()})


def file_metadata(path: PathLike) -> dict[str, str]:
    """The file's ``takead`` metadata record (format_version, split, round, config ...; values as
    written: strings, the others as JSON text); empty for files of format 1, which have none."""
    path = readable(path)
    with open(path, "rb") as f:
        opened = _Opened(path, f)
        try:
            records = [dict(r.metadata) for r in opened.reader.iter_metadata() if r.name == METADATA_NAME]
        except Exception as exc:
            raise corrupt_error(path, exc) from None
    return records[-1] if records else {}


def count_samples(path: PathLike) -> int:
    """Samples in a finished file (or its recovered copy), from its summary statistics (nothing is decoded)."""
    path = readable(path)
    with open(path, "rb") as f:
        return _Opened(path, f).n_samples


# --------------------------------------------------------------------------- checking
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
        opened = _Opened(path, f)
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
    sample_schema: _SampleChannel | None = None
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
                        sample_schema = _sample_schema(str(path), schemas.get(rec.schema_id), rec)
                        sample_id = rec.id
                elif isinstance(rec, Message):
                    if rec.channel_id not in channels:
                        raise DataError(f"message on unknown channel {rec.channel_id}")
                    if rec.channel_id == sample_id:
                        sample_schema.decode(rec.data)
                    messages.append(rec)
                elif isinstance(rec, Metadata):
                    messages.append(rec)
        except _Foreign:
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
    except _Foreign as exc:
        return CheckResult(str(path), False, _summary_count(path), str(exc))
    except DataError as exc:  # damaged: the hint to run this check is moot here
        result = CheckResult(str(path), False, _summary_count(path), str(exc).replace(f"; {_hint(path)}", ""))
    if not recover:
        return result
    try:
        schemas, channels, messages, stop = _scan(path)
    except _Foreign as exc:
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
        opened = _Opened(path, f)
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
        opened = _Opened(path, f)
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


__all__ = [
    "SAMPLE_TOPIC", "SCENE_TOPIC", "SCALARS_TOPIC", "SampleWriter", "SampleBatch", "CheckResult",
    "read_samples", "read_dir", "count_samples", "file_metadata", "check_file", "inspect", "inspect_file", "mcap_files",
    "add_scenes", "readable", "recovered_copy", "cut_samples",
]
