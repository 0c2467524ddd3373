"""Reading samples from MCAP files: whole files, directories, a file's metadata and its sample count."""

from __future__ import annotations

import io
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Schema

from takead.data.mcap_io import METADATA_NAME, RECOVERED, SAMPLE_TOPIC, PathLike, file_hint, readable
from takead.data.schema import (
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


class ForeignFile(DataError):
    """A readable file that is not a TakeAD sample file (recovery cannot help)."""


@dataclass(frozen=True)
class SampleChannel:
    """A file's sample schema and the message format its sample channel uses (1 or 2)."""

    schema: SampleSchema
    format: int

    def decode(self, data: bytes) -> tuple[dict[str, np.ndarray], dict]:
        return self.schema.decode(data) if self.format == 2 else self.schema.decode_raw_v1(data)

    def decode_many(self, messages, fields=None) -> tuple[dict[str, np.ndarray], list[dict]]:
        if self.format == 2:
            return self.schema.decode_many(messages, fields)
        return self.schema.decode_many_raw_v1(messages, fields)


def sample_channel(where: str, schema: Schema | None, channel: Channel) -> SampleChannel:
    """Validate the sample channel's schema and encodings; refuse anything but ours, by name."""
    try:
        return _parse_schema(where, schema, channel)
    except DataError as exc:
        raise ForeignFile(str(exc)) from None


def _parse_schema(where: str, schema: Schema | None, channel: Channel) -> SampleChannel:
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
        return SampleChannel(SampleSchema.from_json(schema.data, where=f"{where}: schema {schema.name!r}"), 1)
    got = channel.metadata.get("format_version")
    if got != str(FORMAT_VERSION):
        raise DataError(f"{where}: channel {channel.topic} has format_version {got!r}, this takead reads {FORMAT_VERSION}")
    if "sample_schema" not in channel.metadata:
        raise DataError(f"{where}: channel {channel.topic} lacks its sample_schema metadata")
    sample = SampleSchema.from_json(channel.metadata["sample_schema"].encode(), where=f"{where}: sample_schema")
    if bytes(schema.data) != sample.proto.descriptor_set:
        raise DataError(f"{where}: the protobuf schema of {channel.topic} is not the one its sample_schema metadata "
                        "describes (the file was altered or written by another tool)")
    return SampleChannel(sample, 2)


def corrupt_error(path: PathLike, exc: BaseException) -> DataError:
    """The error of a file the ``mcap`` readers cannot read (bad magic, a torn chunk, a CRC)."""
    return DataError(f"{path}: truncated or corrupt MCAP file ({type(exc).__name__}: {exc}); {file_hint(path)}")


class OpenedFile:
    """A seeking reader over a complete file, with its summary and sample channel resolved."""

    codec: SampleChannel

    def __init__(self, path: PathLike, f: io.BufferedReader):
        self.path = str(path)
        try:
            self.reader = SeekingReader(f, validate_crcs=True)
            self.summary = self.reader.get_summary()
        except Exception as exc:  # mcap raises McapError, struct.error, ValueError, ... on bad bytes
            raise corrupt_error(path, exc) from None
        if self.summary is None or self.summary.statistics is None:
            raise DataError(f"{path}: MCAP file has no summary statistics (not finished?); {file_hint(path)}")
        chans = [c for c in self.summary.channels.values() if c.topic == SAMPLE_TOPIC]
        if len(chans) != 1:
            raise ForeignFile(f"{path}: expected one {SAMPLE_TOPIC} channel, found {len(chans)}")
        self.channel = chans[0]
        self.codec = sample_channel(self.path, self.summary.schemas.get(self.channel.schema_id), self.channel)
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
            raise DataError(f"{self.path}: summary counts {self.n_samples} samples, read {len(payloads)}; {file_hint(self.path)}")
        try:
            arrays, meta = self.codec.decode_many(payloads, fields)
        except DataError as exc:
            raise DataError(f"{self.path}: {exc}; {file_hint(self.path)}") from None
        split = self.channel.metadata.get("split")
        return SampleBatch(arrays, meta, self.schema, {self.path: split} if split else {})


def read_samples(path: PathLike, fields: list[str] | None = None) -> SampleBatch:
    """Every sample of one finished file (CRCs checked; its recovered copy if it has one), optionally
    only ``fields``."""
    path = readable(path)
    with open(path, "rb") as f:
        return OpenedFile(path, f).samples(fields)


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
        opened = OpenedFile(path, f)
        try:
            records = [dict(r.metadata) for r in opened.reader.iter_metadata() if r.name == METADATA_NAME]
        except Exception as exc:
            raise corrupt_error(path, exc) from None
    return records[-1] if records else {}


def count_samples(path: PathLike) -> int:
    """Samples in a finished file (or its recovered copy), from its summary statistics (nothing is decoded)."""
    path = readable(path)
    with open(path, "rb") as f:
        return OpenedFile(path, f).n_samples
