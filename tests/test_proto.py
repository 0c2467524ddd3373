"""The sample channel as protobuf (format 2): decoded by the ``mcap`` reader's protobuf decoder and by
``google.protobuf``, the run's facts as an MCAP metadata record, and format-1 files still read."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from takead.data import (
    FORMAT_VERSION,
    SAMPLE_TOPIC,
    DataError,
    SampleWriter,
    check_file,
    file_metadata,
    inspect_file,
    read_samples,
    sample_schema,
)
from takead.data.proto import proto_name

FIXTURE = Path(__file__).parent / "fixtures" / "takead-raw-v1.mcap"  # written by takead before format 2
OBS = {"agents": (16, 10), "lanes": (12, 10, 2), "lane_attrs": (12, 10), "ego": (3,), "command": (7,)}


@pytest.fixture(scope="module")
def schema():
    return sample_schema(OBS, policy_fields={"traj_probs": (8,), "bins": (3,)})


def _samples(schema, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        arrays = {f.name: (rng.standard_normal(f.shape) if f.np_dtype.kind == "f" else rng.integers(0, 2, f.shape))
                  for f in schema.fields}
        meta = {"scenario": "merge", "seed": 10 + i, "split": "train", "step": i, "time": 0.2 * i, "round": 2,
                "policy_version": 1, "segment": -1, "kind": ["takeover", "pre", "policy"][i % 3], "trigger": "steer"}
        if i % 2:
            meta.update(perturbed=True, executed_acceleration=0.25, executed_steering=-0.5)
        rows.append((arrays, meta))
    return rows


@pytest.fixture(scope="module")
def written(tmp_path_factory, schema):
    path = tmp_path_factory.mktemp("proto") / "round.mcap"
    rows = _samples(schema, 25)
    with SampleWriter(path, schema, scene=False, split="train", metadata={"round": 2, "config": {"envs": 4}}) as w:
        for i, (a, m) in enumerate(rows):
            w.write(a, m, log_time_ns=i * 200_000_000)
    return path, rows


def test_the_mcap_readers_protobuf_decoder_decodes_every_sample(written, schema):
    from mcap_protobuf.decoder import DecoderFactory

    path, rows = written
    with open(path, "rb") as f:
        decoded = [m for _, _, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=[SAMPLE_TOPIC])]
    assert len(decoded) == len(rows)
    for msg, (arrays, meta) in zip(decoded, rows):
        for fs in schema.fields:
            value = getattr(msg, proto_name(fs.name))
            got = np.frombuffer(value, fs.np_dtype) if isinstance(value, bytes) else np.array(list(value), fs.np_dtype)
            np.testing.assert_array_equal(got.reshape(fs.shape), np.asarray(arrays[fs.name]).astype(fs.np_dtype))
        assert {k: getattr(msg, proto_name(k)) for k in schema.meta_keys if msg.HasField(proto_name(k))} == meta


def _reordered(cls, data: bytes) -> bytes:
    """The same message with its fields written in reverse number order (valid protobuf)."""
    msg = cls.FromString(data)
    return b"".join(cls(**{d.name: v}).SerializeToString() for d, v in reversed(msg.ListFields()))


def test_any_valid_encoding_decodes_as_the_canonical_one(schema):
    """Ours is google.protobuf's own serialization (fields in number order, packed); the fields in
    another order, or one array split over packed runs, decode the same; a batch mixes them."""
    rows = _samples(schema, 6, seed=1)
    cls = schema.proto.message_class
    ours = [schema.encode(a, m) for a, m in rows]
    assert [cls.FromString(d).SerializeToString() for d in ours] == ours
    theirs = [_reordered(cls, d) for d in ours]
    assert all(a != b for a, b in zip(ours, theirs))  # another byte layout ...
    want_arrays, want_meta = schema.decode_many(ours)
    mixed = [theirs[i] if i % 2 else ours[i] for i in range(len(ours))]
    got_arrays, got_meta = schema.decode_many(mixed)  # ... the same samples
    assert got_meta == want_meta == [m for _, m in rows]
    for k in want_arrays:
        np.testing.assert_array_equal(got_arrays[k], want_arrays[k])
        assert got_arrays[k].dtype == want_arrays[k].dtype
    # one array's values split over two packed runs plus unpacked elements (valid protobuf)
    msg = cls.FromString(ours[0])
    action = list(msg.expert_action)
    tail = cls(**{k: getattr(msg, proto_name(k)) for k in schema.meta_keys if msg.HasField(proto_name(k))})
    odd = b"".join(cls(**{proto_name(f.name): getattr(msg, proto_name(f.name))}).SerializeToString()
                   for f in schema.fields if f.name != "expert/action")
    odd += cls(expert_action=action[:1]).SerializeToString() + cls(expert_action=action[1:]).SerializeToString()
    arrays, meta = schema.decode(odd + tail.SerializeToString())
    assert meta == rows[0][1]
    for k in want_arrays:
        np.testing.assert_array_equal(arrays[k], want_arrays[k][0])


def test_a_wrong_message_is_refused_naming_what_is_wrong(schema):
    cls = schema.proto.message_class
    arrays, meta = _samples(schema, 1)[0]
    msg = cls.FromString(schema.encode(arrays, meta))
    del msg.expert_action[:]
    msg.expert_action.extend([1.0, 2.0, 3.0])
    with pytest.raises(DataError, match=r"'expert/action': 3 values in the message, shape \(2,\) needs 2"):
        schema.decode(msg.SerializeToString())
    with pytest.raises(DataError, match="not a valid takead.Sample protobuf message"):
        schema.decode(b"\x0a\xff\xff\xff\x0f")
    with pytest.raises(DataError, match=r"meta 'seed': expected a int64 value, got 1.5"):
        schema.encode(arrays, {**meta, "seed": 1.5})
    with pytest.raises(DataError, match=r"meta 'perturbed': expected a bool value, got 1"):
        schema.encode(arrays, {**meta, "perturbed": 1})
    with pytest.raises(DataError, match=r"meta 'kind': expected a string value, got 3"):
        schema.encode(arrays, {**meta, "kind": 3})


def test_the_file_says_what_made_it(written):
    path, _ = written
    assert file_metadata(path) == {"format_version": str(FORMAT_VERSION), "split": "train", "round": "2",
                                   "config": '{"envs": 4}'}
    info = inspect_file(path)
    assert info["format"] == 2 and info["metadata"]["round"] == "2"
    sample = next(c for c in info["channels"] if c["topic"] == SAMPLE_TOPIC)
    assert sample["message_encoding"] == "protobuf"


def test_a_recovered_file_keeps_its_metadata_record(written, tmp_path):
    path, rows = written
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size - 300])  # no summary, no footer
    result = check_file(cut)
    assert not result.ok and result.recovered_path
    assert file_metadata(result.recovered_path)["round"] == "2"
    assert read_samples(result.recovered_path).meta == [m for _, m in rows][: result.recovered_messages // 2]


def test_an_altered_protobuf_schema_is_refused(written, schema, tmp_path):
    path, _ = written
    other = sample_schema(OBS)  # no policy fields: another message type under the same name
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    channel = next(c for c in summary.channels.values() if c.topic == SAMPLE_TOPIC)
    bad = tmp_path / "altered.mcap"
    with open(bad, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("takead.Sample", "protobuf", other.proto.descriptor_set)
        cid = w.register_channel(SAMPLE_TOPIC, "protobuf", sid, dict(channel.metadata))
        w.add_message(cid, log_time=0, publish_time=0, data=schema.encode(*_samples(schema, 1)[0]))
        w.finish()
    with pytest.raises(DataError, match="is not the one its sample_schema metadata describes"):
        read_samples(bad)


def test_a_format_1_file_still_reads():
    """A shard written before the protobuf channel (takead-raw-v1, schema as JSON): same samples."""
    batch = read_samples(FIXTURE)
    assert len(batch) == 6 and batch.splits == {str(FIXTURE): "train"}
    assert batch.meta[5] == {"scenario": "exit", "seed": 0, "split": "train", "round": 0, "policy_version": 0,
                             "actor": "demo-0", "trigger": "demo", "segment": -1, "driver": "expert", "step": 5,
                             "time": 1.0}
    digest = hashlib.sha256(b"".join(np.ascontiguousarray(batch.arrays[f.name]).tobytes() for f in batch.schema.fields))
    assert digest.hexdigest() == "9cd03dcbd660ef4cddc7788959ec24b8d76ce22336b2b10c3c929fc3500251ae"
    assert check_file(FIXTURE).ok
    info = inspect_file(FIXTURE)
    assert info["format"] == 1 and info["metadata"] == {}
