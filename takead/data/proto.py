"""A sample as a protobuf message: the ``/takead/sample`` channel any MCAP tool can decode.

:func:`sample_descriptor` turns a :class:`~takead.data.schema.SampleSchema` into a protobuf
message type ``takead.Sample`` (proto2), whose serialized ``FileDescriptorSet`` is the MCAP schema
record (encoding ``protobuf``), as Foxglove and ``mcap-protobuf-support`` expect:

* every array field is one field, numbered in schema order from 1, named with ``_`` for ``/``
  (``obs/agents`` → ``obs_agents``): a packed ``repeated float`` / ``double`` / ``sfixed64`` /
  ``fixed64`` / ``sfixed32`` / ``fixed32`` for ``<f4`` / ``<f8`` / ``<i8`` / ``<u8`` / ``<i4`` /
  ``<u4`` (the values in C order; the shape is in the sample schema), and ``bytes`` (the raw
  little-endian values) for the one- and two-byte dtypes;
* every metadata key is an ``optional`` field numbered from 1000 in ``meta_keys`` order, typed
  as :data:`~takead.data.schema.META_TYPES` says (``string``, ``int64``, ``double``, ``bool``;
  a key not in that table is a ``string`` holding the value's JSON); an absent key is unset.

:class:`ProtoCodec` encodes and decodes such messages itself, with numpy: the array fields are
fixed-width little-endian bytes on the wire, so a batch of messages in the canonical layout (the
fields in number order, packed: what ``google.protobuf`` itself writes) decodes with one copy per
field, and any other valid encoding of the message (reordered, split runs, unknown fields) through
a whole parse with ``google.protobuf`` (which also decodes the metadata). The tests check both directions
against ``google.protobuf``'s own parser.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from functools import cached_property
from typing import Any

import numpy as np

from takead.errors import DataError

PACKAGE, MESSAGE = "takead", "Sample"
META_BASE = 1000  # the first metadata field number

# dtype → FieldDescriptorProto type of a packed repeated field (fixed-width: its bytes are the array's)
_PACKED = {"<f4": 2, "<f8": 1, "<i8": 16, "<u8": 6, "<i4": 15, "<u4": 7}  # float double sfixed64 fixed64 sfixed32 fixed32
_BYTES_TYPE = 12
_META_PROTO = {"string": 9, "int64": 3, "double": 1, "bool": 8, "json": 9}


def proto_name(name: str) -> str:
    """The protobuf field name of a schema field or metadata key."""
    out = "".join(c if c.isalnum() or c == "_" else "_" for c in name)
    return out if out and not out[0].isdigit() else "_" + out


def _varint(value: int) -> bytes:
    value &= (1 << 64) - 1
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


class ProtoCodec:
    """Encode/decode one schema's samples as ``takead.Sample`` protobuf messages."""

    def __init__(self, schema):  # a takead.data.schema.SampleSchema (which builds its codec: no import here)
        self.schema = schema
        names = [proto_name(f.name) for f in schema.fields] + [proto_name(k) for k in schema.meta_keys]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise DataError(f"schema {schema.name!r}: names {dup} collide as protobuf fields ('/' and other "
                            "characters become '_')")
        self.meta_types = schema.meta_types
        self.meta_attrs = {k: proto_name(k) for k in schema.meta_keys}
        self.meta_names = {v: k for k, v in self.meta_attrs.items()}
        # the canonical layout: each array's tag and length, then its bytes, in schema order
        heads, pos = [], 0
        self.layout: list[tuple[int, int]] = []  # (start, nbytes) of each field's values in the message
        for j, f in enumerate(schema.fields):
            head = _varint(((j + 1) << 3) | 2) + _varint(f.nbytes) if f.nbytes else b""
            heads.append(head)
            self.layout.append((pos + len(head), f.nbytes))
            pos += len(head) + f.nbytes
        self.heads = heads
        self.array_size = pos  # bytes of the arrays' part of a canonical message
        self._head_pos = np.array([start - len(h) + i for h, (start, _) in zip(heads, self.layout) for i in range(len(h))],
                                  dtype=np.int64)
        self._head_bytes = np.frombuffer(b"".join(heads), dtype=np.uint8)

    # ------------------------------------------------------------------ schema
    @cached_property
    def descriptor_set(self) -> bytes:
        """The serialized ``FileDescriptorSet`` of ``takead.Sample`` (the MCAP schema record's data)."""
        from google.protobuf import descriptor_pb2

        fdp = descriptor_pb2.FileDescriptorProto(name="takead/sample.proto", package=PACKAGE, syntax="proto2")
        msg = fdp.message_type.add(name=MESSAGE)
        label = descriptor_pb2.FieldDescriptorProto
        for j, f in enumerate(self.schema.fields):
            if f.dtype in _PACKED:
                msg.field.add(name=proto_name(f.name), number=j + 1, type=_PACKED[f.dtype],
                              label=label.LABEL_REPEATED).options.packed = True
            else:
                msg.field.add(name=proto_name(f.name), number=j + 1, type=_BYTES_TYPE, label=label.LABEL_OPTIONAL)
        for j, k in enumerate(self.schema.meta_keys):
            msg.field.add(name=proto_name(k), number=META_BASE + j, type=_META_PROTO[self.meta_types[k]],
                          label=label.LABEL_OPTIONAL)
        return descriptor_pb2.FileDescriptorSet(file=[fdp]).SerializeToString(deterministic=True)

    @cached_property
    def message_class(self):
        """``takead.Sample`` as a ``google.protobuf`` message class (from :attr:`descriptor_set`)."""
        from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

        pool = descriptor_pool.DescriptorPool()
        for fd in descriptor_pb2.FileDescriptorSet.FromString(self.descriptor_set).file:
            pool.Add(fd)
        return message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{PACKAGE}.{MESSAGE}"))

    def __getstate__(self) -> dict:  # the message class is rebuilt where the codec is unpickled
        return {k: v for k, v in self.__dict__.items() if k != "message_class"}

    # ------------------------------------------------------------------ encode
    def encode(self, arrays: dict[str, np.ndarray], meta: dict) -> bytes:
        """One message in the canonical layout; arrays and metadata checked as the schema says."""
        s = self.schema
        unknown = sorted(set(arrays) - set(s.by_name))
        if unknown:
            raise DataError(f"fields {unknown} are not in schema {s.name!r}")
        parts = []
        for f, head in zip(s.fields, self.heads):
            if f.name not in arrays:
                raise DataError(f"field {f.name!r}: missing")
            if head:
                parts += [head, np.ascontiguousarray(s._checked(f, arrays[f.name])).tobytes()]
        tail = self.message_class()
        for k, v in s.clean_meta(meta).items():
            kind = self.meta_types[k]
            if kind == "json":
                v = json.dumps(v, ensure_ascii=False)
            elif (kind == "bool") != isinstance(v, bool) or (kind == "int64" and isinstance(v, float)):
                raise DataError(f"meta {k!r}: expected a {kind} value, got {v!r}")
            try:
                setattr(tail, self.meta_attrs[k], v)
            except (TypeError, ValueError) as exc:
                raise DataError(f"meta {k!r}: expected a {kind} value, got {v!r} ({exc})") from None
        parts.append(tail.SerializeToString(deterministic=True))
        return b"".join(parts)

    # ------------------------------------------------------------------ decode
    def decode(self, data: bytes) -> tuple[dict[str, np.ndarray], dict]:
        """One message: the arrays (read-only views of ``data`` where it is canonical) and the metadata."""
        arrays, metas = self.decode_many([data])
        return {k: v[0] for k, v in arrays.items()}, metas[0]

    def decode_many(self, messages: Sequence[bytes], fields: Sequence[str] | None = None
                    ) -> tuple[dict[str, np.ndarray], list[dict]]:
        """Many messages into arrays stacked along a new first axis (one copy per field)."""
        s = self.schema
        specs = s.fields if fields is None else tuple(s.by_name[n] for n in fields)
        n = len(messages)
        head = np.zeros((n, self.array_size), dtype=np.uint8)
        sized = np.array([len(d) >= self.array_size for d in messages], dtype=bool)
        for i in np.flatnonzero(sized):
            head[i] = np.frombuffer(messages[i], dtype=np.uint8, count=self.array_size)
        canonical = sized & (head[:, self._head_pos] == self._head_bytes).all(axis=1)
        metas: list[dict] = [{}] * n
        odd: dict[int, dict[str, np.ndarray]] = {}  # any other valid encoding, parsed whole
        for i, data in enumerate(messages):
            if canonical[i]:
                msg = self._parse(memoryview(data)[self.array_size:])
                if any(d.number < META_BASE for d, _ in msg.ListFields()):  # more array values after the canonical part
                    msg, canonical[i] = self._parse(data), False
            else:
                msg = self._parse(data)
            metas[i] = self._meta(msg)
            if not canonical[i]:
                odd[i] = self._arrays(msg)
        arrays = {}
        for f in specs:
            start, nbytes = self.layout[s.fields.index(f)]
            block = np.ascontiguousarray(head[:, start:start + nbytes])
            for i, got in odd.items():
                block[i] = got[f.name]
            arrays[f.name] = block.view(f.np_dtype).reshape((n, *f.shape))
        return arrays, metas

    def _parse(self, data):
        from google.protobuf.message import DecodeError

        try:
            return self.message_class.FromString(bytes(data))
        except DecodeError as exc:
            raise DataError(f"not a valid {PACKAGE}.{MESSAGE} protobuf message ({exc})") from None

    def _meta(self, msg) -> dict[str, Any]:
        meta = {}
        for d, v in msg.ListFields():
            k = self.meta_names.get(d.name) if d.number >= META_BASE else None
            if k is not None:
                if self.meta_types[k] == "json":
                    try:
                        v = json.loads(v)
                    except json.JSONDecodeError as exc:
                        raise DataError(f"meta {k!r}: not valid JSON ({exc})") from None
                meta[k] = v
        return meta

    def _arrays(self, msg) -> dict[str, np.ndarray]:
        """Each field's values as raw bytes (uint8), from a message parsed whole; lengths checked."""
        out = {}
        for f in self.schema.fields:
            v = getattr(msg, proto_name(f.name))
            raw = (bytes(v) if f.dtype not in _PACKED else np.asarray(list(v), dtype=f.np_dtype).tobytes())
            if len(raw) != f.nbytes:
                raise DataError(f"field {f.name!r}: {len(raw) // f.np_dtype.itemsize} values in the message, "
                                f"shape {f.shape} needs {f.size}")
            out[f.name] = np.frombuffer(raw, dtype=np.uint8)
        return out
