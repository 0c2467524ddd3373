"""The typed per-step sample record: its schema and its message layouts.

A :class:`SampleSchema` lists named, fixed-shape numpy fields plus a set of allowed scalar
metadata keys. One sample is one MCAP message. Files written now (format 2) encode it as the
protobuf message ``takead.Sample`` that :mod:`takead.data.proto` derives from the schema (message
and schema encoding ``protobuf``: the schema record carries its ``FileDescriptorSet``, so Foxglove
and the ``mcap`` readers decode it; the sample schema itself, with the fields' shapes, is the
channel's ``sample_schema`` metadata). Files of format 1 (message encoding
:data:`LEGACY_MESSAGE_ENCODING`, schema encoding :data:`LEGACY_SCHEMA_ENCODING`: the schema JSON)
still read; their layout was::

    uint32 (little-endian)  n = length of the metadata JSON
    n bytes                 compact UTF-8 JSON object of the metadata (keys from ``meta_keys``)
    record_size bytes       raw C-order bytes of every field, in schema order
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from takead.data.proto import ProtoCodec
from takead.errors import DataError

SCHEMA_NAME = "takead.Sample"
SCHEMA_ENCODING = MESSAGE_ENCODING = "protobuf"  # format 2 (takead.data.proto)
FORMAT_VERSION = 2  # of the sample channel's message layout (its ``format_version`` metadata)
LEGACY_SCHEMA_ENCODING, LEGACY_MESSAGE_ENCODING = "takead-schema-json", "takead-raw-v1"  # format 1: read only
VERSION = 1  # of the sample schema document (SampleSchema.to_json)

META_KEYS = ("scenario", "seed", "split", "step", "time", "round", "policy_version", "actor", "trigger", "segment", "driver",
             "perturbed", "executed_acceleration", "executed_steering", "kind")
# "kind" (rollout samples): takeover (the expert drove), pre (the policy drove, just before a trigger),
# policy (any other step the policy drove); every label is the expert's at the sample's state
# the last three only on demo steps whose executed (normalised) action was perturbed (DART); the label stays the expert's
META_TYPES = {"scenario": "string", "seed": "int64", "split": "string", "step": "int64", "time": "double",
              "round": "int64", "policy_version": "int64", "actor": "string", "trigger": "string", "segment": "int64",
              "driver": "string", "perturbed": "bool", "executed_acceleration": "double", "executed_steering": "double",
              "kind": "string"}
"""Each known metadata key's type in a format-2 message (any other key travels as its JSON text)."""
OBS_KEYS = ("agents", "lanes", "lane_attrs", "ego", "command")
BIN_COLUMNS = ("throttle", "brake", "steer")  # the columns of ``expert/bins``

_LEN = struct.Struct("<I")
# Plain numeric dtypes only, little-endian (or byte-order-free), as numpy's ``dtype.str`` spells them.
_DTYPES = frozenset({"|b1", "|i1", "|u1", "<i2", "<u2", "<i4", "<u4", "<i8", "<u8", "<f2", "<f4", "<f8"})


@dataclass(frozen=True)
class FieldSpec:
    """One fixed-shape array of a sample: ``name``, numpy dtype string (``"<f4"``) and ``shape``."""

    name: str
    dtype: str
    shape: tuple[int, ...]

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise DataError(f"field name must be a non-empty string, got {self.name!r}")
        if self.dtype not in _DTYPES:
            raise DataError(f"field {self.name!r}: dtype {self.dtype!r} is not one of {sorted(_DTYPES)}")
        shape = tuple(self.shape)
        if not all(isinstance(d, (int, np.integer)) and not isinstance(d, bool) and d >= 0 for d in shape):
            raise DataError(f"field {self.name!r}: shape must be non-negative ints, got {self.shape!r}")
        object.__setattr__(self, "shape", tuple(int(d) for d in shape))

    @property
    def np_dtype(self) -> np.dtype:
        return np.dtype(self.dtype)

    @property
    def size(self) -> int:
        """Number of elements."""
        return math.prod(self.shape)

    @property
    def nbytes(self) -> int:
        return self.size * self.np_dtype.itemsize


@dataclass(frozen=True)
class SampleSchema:
    """A named, versioned list of :class:`FieldSpec` plus the allowed metadata keys."""

    name: str
    version: int
    fields: tuple[FieldSpec, ...]
    meta_keys: tuple[str, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "fields", tuple(self.fields))
        object.__setattr__(self, "meta_keys", tuple(self.meta_keys))
        names = [f.name for f in self.fields]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise DataError(f"schema {self.name!r}: duplicate field names {dup}")
        if len(set(self.meta_keys)) != len(self.meta_keys) or not all(isinstance(k, str) for k in self.meta_keys):
            raise DataError(f"schema {self.name!r}: meta_keys must be distinct strings, got {self.meta_keys!r}")

    # ------------------------------------------------------------------ layout
    @cached_property
    def offsets(self) -> dict[str, int]:
        """Byte offset of every field inside the array part of a message."""
        out, pos = {}, 0
        for f in self.fields:
            out[f.name] = pos
            pos += f.nbytes
        return out

    @property
    def record_size(self) -> int:
        """Bytes of the array part of one message."""
        return sum(f.nbytes for f in self.fields)

    @cached_property
    def by_name(self) -> dict[str, FieldSpec]:
        return {f.name: f for f in self.fields}

    # ------------------------------------------------------------------- JSON
    def to_json(self) -> bytes:
        doc = {
            "name": self.name,
            "version": self.version,
            "fields": [{"name": f.name, "dtype": f.dtype, "shape": list(f.shape)} for f in self.fields],
            "meta_keys": list(self.meta_keys),
        }
        return json.dumps(doc, separators=(",", ":")).encode()

    @classmethod
    def from_json(cls, data: bytes, where: str) -> SampleSchema:
        """Parse and validate :meth:`to_json` output; ``where`` (a file name) prefixes every error."""
        try:
            doc = json.loads(bytes(data).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DataError(f"{where}: sample schema is not valid UTF-8 JSON ({exc})") from None
        if not isinstance(doc, dict):
            raise DataError(f"{where}: sample schema must be a JSON object, got {type(doc).__name__}")
        missing = {"name", "version", "fields", "meta_keys"} - doc.keys()
        if missing:
            raise DataError(f"{where}: sample schema lacks {sorted(missing)}")
        name, version = doc["name"], doc["version"]
        if not isinstance(name, str):
            raise DataError(f"{where}: sample schema name must be a string, got {name!r}")
        if not isinstance(version, int) or isinstance(version, bool):
            raise DataError(f"{where}: sample schema version must be an integer, got {version!r}")
        if version != VERSION:
            raise DataError(f"{where}: sample schema version {version} is not supported (this takead reads version {VERSION})")
        if not isinstance(doc["fields"], list):
            raise DataError(f"{where}: sample schema 'fields' must be a list")
        fields = []
        for i, f in enumerate(doc["fields"]):
            label = f"{where}: sample schema field {i}"
            if not isinstance(f, dict) or set(f) != {"name", "dtype", "shape"}:
                raise DataError(f"{label}: must be an object with exactly name, dtype, shape; got {f!r}")
            label += f" ({f['name']!r})"
            if not isinstance(f["shape"], list):
                raise DataError(f"{label}: shape must be a list, got {f['shape']!r}")
            try:
                fields.append(FieldSpec(f["name"], f["dtype"], tuple(f["shape"])))
            except DataError as exc:
                raise DataError(f"{label}: {exc}") from None
        meta_keys = doc["meta_keys"]
        if not isinstance(meta_keys, list):
            raise DataError(f"{where}: sample schema 'meta_keys' must be a list")
        try:
            return cls(name, version, tuple(fields), tuple(meta_keys))
        except DataError as exc:
            raise DataError(f"{where}: {exc}") from None

    # -------------------------------------------------------------- messages
    def clean_meta(self, meta: dict) -> dict[str, Any]:
        """``meta`` checked (known keys; int, float, str or bool; finite) with numpy scalars as Python's."""
        unknown = sorted(set(meta) - set(self.meta_keys))
        if unknown:
            raise DataError(f"meta keys {unknown} are not in the schema's meta_keys {list(self.meta_keys)}")
        clean: dict[str, Any] = {}
        for k, v in meta.items():
            if isinstance(v, np.generic):
                v = v.item()
            if not isinstance(v, (int, float, str, bool)):
                raise DataError(f"meta {k!r}: value must be int, float, str or bool, got {type(v).__name__}")
            if isinstance(v, float) and not math.isfinite(v):
                raise DataError(f"meta {k!r}: value must be finite, got {v}")
            clean[k] = v
        return clean

    def _checked(self, f: FieldSpec, value: Any) -> np.ndarray:
        arr = np.asarray(value)
        if arr.shape != f.shape:
            raise DataError(f"field {f.name!r}: expected shape {f.shape}, got {arr.shape}")
        target = f.np_dtype
        src = arr.dtype
        if src == target:
            out = arr
        elif target.kind == "f" and src.kind in "biuf":
            with np.errstate(over="ignore"):  # overflow becomes inf, refused below
                out = arr.astype(target)
        elif target.kind in "iu" and src.kind in "biu" and (
            np.can_cast(src, target, "safe")
            or arr.size == 0
            or (np.iinfo(target).min <= arr.min() and arr.max() <= np.iinfo(target).max)
        ):
            out = arr.astype(target)
        elif target.kind == "b" and src.kind == "b":
            out = arr.astype(target)
        else:
            raise DataError(f"field {f.name!r}: expected dtype {target.str} ({target.name}), got {src.str} ({src.name}), "
                            "which does not cast safely")
        if target.kind == "f" and not np.isfinite(out).all():
            raise DataError(f"field {f.name!r}: contains NaN or inf (or values beyond {target.name} range)")
        return out

    @cached_property
    def proto(self) -> ProtoCodec:
        """This schema's protobuf codec (:class:`takead.data.proto.ProtoCodec`)."""
        return ProtoCodec(self)

    @property
    def meta_types(self) -> dict[str, str]:
        """Each metadata key's type in a format-2 message (:data:`META_TYPES`; ``json`` for any other)."""
        return {k: META_TYPES.get(k, "json") for k in self.meta_keys}

    def encode(self, arrays: dict[str, np.ndarray], meta: dict) -> bytes:
        """One format-2 message (``takead.Sample``, protobuf); arrays and metadata checked."""
        return self.proto.encode(arrays, meta)

    def decode(self, data: bytes) -> tuple[dict[str, np.ndarray], dict]:
        """Inverse of :meth:`encode`; the arrays are read-only views of ``data``."""
        return self.proto.decode(data)

    def decode_many(self, messages: Sequence[bytes], fields: Sequence[str] | None = None
                    ) -> tuple[dict[str, np.ndarray], list[dict]]:
        """Decode many format-2 messages into arrays stacked along a new first axis (one copy per field)."""
        return self.proto.decode_many(messages, fields)

    # ---------------------------------------------------------- format 1 (read only)
    def _split(self, data: bytes) -> tuple[dict, memoryview]:
        view = memoryview(data)
        if len(view) < _LEN.size:
            raise DataError(f"message of {len(view)} bytes is too short for the length prefix")
        (n,) = _LEN.unpack_from(view)
        expected = _LEN.size + n + self.record_size
        if len(view) != expected:
            raise DataError(f"message is {len(view)} bytes, schema {self.name!r} needs {expected} "
                            f"({n} bytes of metadata + {self.record_size} of arrays)")
        try:
            meta = json.loads(bytes(view[_LEN.size:_LEN.size + n]).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DataError(f"message metadata is not valid UTF-8 JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise DataError(f"message metadata must be a JSON object, got {type(meta).__name__}")
        return meta, view[_LEN.size + n:]

    def decode_raw_v1(self, data: bytes) -> tuple[dict[str, np.ndarray], dict]:
        """One format-1 (``takead-raw-v1``) message; the arrays are read-only views of ``data``."""
        meta, body = self._split(data)
        arrays = {
            f.name: np.frombuffer(body, dtype=f.np_dtype, count=f.size, offset=self.offsets[f.name]).reshape(f.shape)
            for f in self.fields
        }
        return arrays, meta

    def decode_many_raw_v1(self, messages: Sequence[bytes], fields: Sequence[str] | None = None
                           ) -> tuple[dict[str, np.ndarray], list[dict]]:
        """Many format-1 messages into arrays stacked along a new first axis (one copy per field)."""
        specs = self.fields if fields is None else tuple(self.by_name[n] for n in fields)
        buf = np.empty((len(messages), self.record_size), dtype=np.uint8)
        metas = []
        for i, data in enumerate(messages):
            meta, body = self._split(data)
            buf[i] = np.frombuffer(body, dtype=np.uint8)
            metas.append(meta)
        arrays = {}
        for f in specs:
            start = self.offsets[f.name]
            block = np.ascontiguousarray(buf[:, start:start + f.nbytes])
            arrays[f.name] = block.view(f.np_dtype).reshape((len(messages), *f.shape))
        return arrays, metas


def sample_schema(
    obs_shapes: dict[str, tuple],
    traj_points: int = 6,
    n_agents: int = 16,
    policy_fields: dict[str, tuple] | None = None,
) -> SampleSchema:
    """The standard TakeAD per-step record.

    ``obs_shapes`` gives the observation shapes (keys :data:`OBS_KEYS`); ``policy_fields`` adds
    one float32 ``policy/<key>`` field per entry (policy outputs; absent for demonstrations).
    """
    if set(obs_shapes) != set(OBS_KEYS):
        raise DataError(f"obs_shapes must have exactly the keys {list(OBS_KEYS)}, got {sorted(obs_shapes)}")
    f4, i8, u1 = "<f4", "<i8", "|u1"
    fields = [FieldSpec(f"obs/{k}", f4, tuple(obs_shapes[k])) for k in OBS_KEYS]
    fields += [
        FieldSpec("expert/action", f4, (2,)),  # normalised env action [acc, steer]
        FieldSpec("expert/control", f4, (3,)),  # throttle, brake, steer (continuous)
        FieldSpec("expert/bins", i8, (3,)),  # throttle 0..4, brake 0..1, steer 0..8
        FieldSpec("expert/plan", f4, (traj_points, 2)),  # planned future ego positions, ego frame
        FieldSpec("truth/agents", f4, (n_agents, 10)),
        FieldSpec("truth/agent_ids", i8, (n_agents,)),
        FieldSpec("truth/future", f4, (n_agents, traj_points, 2)),
        FieldSpec("truth/future_valid", u1, (n_agents, traj_points)),
    ]
    for key, shape in (policy_fields or {}).items():
        if not isinstance(key, str) or not key or "/" in key:
            raise DataError(f"policy field key must be a non-empty string without '/', got {key!r}")
        fields.append(FieldSpec(f"policy/{key}", f4, tuple(shape)))
    return SampleSchema(SCHEMA_NAME, VERSION, tuple(fields), META_KEYS)
