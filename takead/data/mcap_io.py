"""Samples in MCAP files: the topics, writing, and where a file is read from (its recovered copy).
Reading: :mod:`takead.data.mcap_read`; checking, recovering, cutting and inspecting:
:mod:`takead.data.mcap_check`.

One file holds a ``/takead/sample`` channel (one message per step, see :mod:`takead.data.schema`:
the source of truth for training), a ``/takead/scalars`` channel of the same steps' plot-able
scalars (JSON: policy vs expert controls, top-1 probabilities, speed, trigger) and optionally a
``/takead/scene`` channel of Foxglove ``SceneUpdate`` messages (protobuf, foxglove-sdk's schema), so
the same file opens, draws and plots in Foxglove. Chunks are zstd-compressed; :meth:`SampleWriter.flush` closes the
chunk in progress and fsyncs, which bounds what a crash can lose to the steps since the flush.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from takead.data.scene import SCALARS_JSON_SCHEMA, SCALARS_SCHEMA_NAME, SCENE_SCHEMA, scene_update, step_scalars
from takead.data.schema import (
    FORMAT_VERSION,
    MESSAGE_ENCODING,
    SCHEMA_ENCODING,
    SCHEMA_NAME,
    VERSION,
    DataError,
    SampleSchema,
)

SAMPLE_TOPIC = "/takead/sample"
SCENE_TOPIC = "/takead/scene"
SCALARS_TOPIC = "/takead/scalars"
METADATA_NAME = "takead"  # the file's metadata record: format_version, split, round, config ...
PathLike = str | os.PathLike


def file_hint(path: PathLike) -> str:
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
