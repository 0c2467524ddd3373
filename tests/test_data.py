"""takead.data: the sample schema, its MCAP round trip, truncation/recovery, scene messages, CLI."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import Writer

from takead.data import (
    MESSAGE_ENCODING,
    SAMPLE_TOPIC,
    SCALARS_TOPIC,
    SCENE_TOPIC,
    SCHEMA_ENCODING,
    SCHEMA_NAME,
    DataError,
    FieldSpec,
    SampleSchema,
    SampleWriter,
    check_file,
    count_samples,
    inspect,
    read_dir,
    read_samples,
    sample_schema,
)
from takead.data.scene import SCALARS_JSON_SCHEMA, SCALARS_SCHEMA_NAME, step_scalars
from takead.data.schema import LEGACY_MESSAGE_ENCODING, LEGACY_SCHEMA_ENCODING

OBS = {"agents": (16, 10), "lanes": (12, 10, 2), "lane_attrs": (12, 10), "ego": (3,), "command": (7,)}
POLICY = {"traj_scores": (256,), "throttle": (5,), "brake": (2,), "steer": (9,), "action": (2,)}
N = 300
SMALL_CHUNK = 16 * 1024


def random_sample(schema: SampleSchema, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """float64 for float fields (exercising the float64 -> float32 cast), Python-int-like int64 otherwise."""
    out = {}
    for f in schema.fields:
        if f.np_dtype.kind == "f":
            out[f.name] = rng.standard_normal(f.shape)
        elif f.name == "expert/bins":
            out[f.name] = np.array([rng.integers(0, 5), rng.integers(0, 2), rng.integers(0, 9)])
        elif f.dtype == "|u1":
            out[f.name] = rng.random(f.shape) < 0.5  # bool -> uint8
        else:
            out[f.name] = rng.integers(-1, 1000, f.shape)
    return out


def meta_for(i: int) -> dict:
    return {"scenario": ["cut_in", "hard_brake", "merge"][i % 3], "seed": 1000 + i, "split": "train", "step": i,
            "time": i * 0.2, "driver": "idm", "trigger": "ttc" if i % 7 == 0 else "none", "segment": i // 50}


def scene_for(i: int) -> dict:
    vehicles = [(i * 1.0, 0.0, 0.1, 5.0, 2.0, (0.2, 0.4, 1.0, 1.0), "ego")]
    if i % 10 < 5:  # a vehicle that comes and goes
        vehicles.append((i + 10.0, 3.5, -0.2, 4.5, 1.8, (1.0, 0.5, 0.0, 1.0), "v7"))
    lanes = [[(0.0, 0.0), (100.0, 0.0)], [(0.0, 3.5), (50.0, 3.6), (100.0, 4.0)]] if i == 0 else None
    extra = {"paths": [("plan/policy", [(0.0, 0.0), (10.0, 0.5)], (1.0, 0.2, 0.2, 1.0))],
             "labels": [("takeover", "steer", 0.0, 0.0)]} if i == 0 else {}
    return {"vehicles": vehicles, "lanes": lanes, "frame": "world", **extra}


def write_file(path: Path, schema: SampleSchema, n: int = N, chunk_size: int = SMALL_CHUNK, scene: bool = True, seed: int = 0):
    rng = np.random.default_rng(seed)
    samples = [random_sample(schema, rng) for _ in range(n)]
    metas = [meta_for(i) for i in range(n)]
    with SampleWriter(path, schema, scene=scene, chunk_size=chunk_size) as w:
        for i, (a, m) in enumerate(zip(samples, metas)):
            w.write(a, m, log_time_ns=i * 200_000_000, scene=scene_for(i))
    return samples, metas


@pytest.fixture(scope="module")
def schema() -> SampleSchema:
    return sample_schema(OBS, policy_fields=POLICY)


@pytest.fixture(scope="module")
def written(tmp_path_factory, schema):
    path = tmp_path_factory.mktemp("data") / "run.mcap"
    samples, metas = write_file(path, schema)
    return path, samples, metas


def assert_equal_prefix(batch, samples, metas, schema):
    k = len(batch)
    assert batch.meta == metas[:k]
    for f in schema.fields:
        got = batch.arrays[f.name]
        assert got.dtype == f.np_dtype and got.shape == (k, *f.shape), f.name
        want = np.stack([np.asarray(s[f.name]).astype(f.np_dtype) for s in samples[:k]]) if k else got
        assert np.array_equal(got, want), f.name


# ------------------------------------------------------------------------------- schema
def test_standard_schema_layout(schema):
    names = [f.name for f in schema.fields]
    assert names[:5] == ["obs/agents", "obs/lanes", "obs/lane_attrs", "obs/ego", "obs/command"]
    assert names[5:13] == ["expert/action", "expert/control", "expert/bins", "expert/plan",
                           "truth/agents", "truth/agent_ids", "truth/future", "truth/future_valid"]
    assert names[13:] == [f"policy/{k}" for k in POLICY]
    by = schema.by_name
    assert by["expert/bins"].dtype == "<i8" and by["truth/future_valid"].dtype == "|u1"
    assert by["truth/future"].shape == (16, 6, 2) and by["expert/plan"].shape == (6, 2)
    assert schema.name == SCHEMA_NAME and schema.version == 1
    assert "policy_version" in schema.meta_keys and "trigger" in schema.meta_keys
    demo = sample_schema(OBS, traj_points=8, n_agents=4)
    assert not any(f.name.startswith("policy/") for f in demo.fields)
    assert demo.by_name["truth/future"].shape == (4, 8, 2)
    assert SampleSchema.from_json(schema.to_json(), "x") == schema
    assert schema.record_size == sum(f.nbytes for f in schema.fields)
    with pytest.raises(DataError, match="obs_shapes"):
        sample_schema({"agents": (16, 10)})


@pytest.mark.parametrize("doc, needle", [
    (b"not json", "not valid UTF-8 JSON"),
    (b"[]", "JSON object"),
    (b'{"name":"takead.Sample","version":1,"fields":[]}', "meta_keys"),
    (b'{"name":"takead.Sample","version":2,"fields":[],"meta_keys":[]}', "version 2 is not supported"),
    (b'{"name":"takead.Sample","version":1,"fields":[{"name":"obs/ego","dtype":"<f9","shape":[3]}],"meta_keys":[]}',
     "'obs/ego'"),
    (b'{"name":"takead.Sample","version":1,"fields":[{"name":"obs/ego","dtype":"<f4","shape":[-1]}],"meta_keys":[]}',
     "'obs/ego'"),
    (b'{"name":"s","version":1,"fields":[{"name":"a","dtype":"<f4","shape":[1]},{"name":"a","dtype":"<f4","shape":[1]}],'
     b'"meta_keys":[]}', "duplicate"),
])
def test_from_json_refuses_malformed(doc, needle):
    with pytest.raises(DataError, match="run.mcap") as e:
        SampleSchema.from_json(doc, where="run.mcap")
    assert needle in str(e.value)


def test_encode_decode_and_casts(schema):
    rng = np.random.default_rng(1)
    a = random_sample(schema, rng)
    data = schema.encode(a, meta_for(3))
    arrays, meta = schema.decode(data)
    assert meta == meta_for(3)
    for f in schema.fields:
        assert arrays[f.name].dtype == f.np_dtype and np.array_equal(arrays[f.name], np.asarray(a[f.name]).astype(f.dtype))
    # int32 -> int64 and Python lists are fine; bins given as a list of ints
    ok = dict(a, **{"expert/bins": [1, 0, 4], "truth/agent_ids": np.arange(16, dtype=np.int32)})
    schema.decode(schema.encode(ok, {}))
    for bad in (data[:-1], data + b"\0", b"\1"):  # truncated, a trailing byte, a lone byte
        with pytest.raises(DataError, match="not a valid takead.Sample protobuf message"):
            schema.decode(bad)


@pytest.mark.parametrize("name, value, needle", [
    ("obs/agents", np.zeros((15, 10)), "expected shape (16, 10), got (15, 10)"),
    ("expert/plan", np.zeros(12), "expected shape (6, 2), got (12,)"),
    ("expert/bins", np.array([1.0, 0.0, 2.0]), "expected dtype <i8 (int64), got <f8 (float64)"),
    ("truth/future_valid", np.full((16, 6), 300), "expected dtype |u1 (uint8), got <i8 (int64)"),
    ("obs/ego", np.array(["a", "b", "c"]), "expected dtype <f4 (float32), got <U1"),
    ("obs/ego", np.array([0.0, np.nan, 1.0]), "NaN or inf"),
    ("policy/traj_scores", np.full(256, np.inf), "NaN or inf"),
    ("expert/action", np.array([1e39, 0.0]), "NaN or inf"),  # overflows float32
])
def test_encode_refusals_name_the_field(schema, name, value, needle):
    a = random_sample(schema, np.random.default_rng(2))
    a[name] = value
    with pytest.raises(DataError) as e:
        schema.encode(a, {})
    assert f"field {name!r}" in str(e.value) and needle in str(e.value)


def test_encode_refuses_missing_unknown_and_bad_meta(schema):
    a = random_sample(schema, np.random.default_rng(3))
    with pytest.raises(DataError, match="'obs/ego': missing"):
        schema.encode({k: v for k, v in a.items() if k != "obs/ego"}, {})
    with pytest.raises(DataError, match="obs/egoo"):
        schema.encode(dict(a, **{"obs/egoo": np.zeros(3)}), {})
    with pytest.raises(DataError, match="weather"):
        schema.encode(a, {"weather": "rain"})
    with pytest.raises(DataError, match="'seed'"):
        schema.encode(a, {"seed": [1, 2]})
    with pytest.raises(DataError, match="'time'"):
        schema.encode(a, {"time": float("nan")})
    with pytest.raises(DataError, match="'step': expected a int64 value, got 0.5"):  # typed (META_TYPES)
        schema.encode(a, {"step": 0.5})
    assert schema.decode(schema.encode(a, {"seed": np.int64(4), "time": np.float32(0.5)}))[1] == {"seed": 4, "time": 0.5}


# ---------------------------------------------------------------------------- round trip
@pytest.mark.parametrize("policy", [True, False])
def test_round_trip(tmp_path, policy):
    schema = sample_schema(OBS, policy_fields=POLICY if policy else None)
    path = tmp_path / "rt.mcap"
    samples, metas = write_file(path, schema, scene=policy)
    batch = read_samples(path)
    assert len(batch) == N and batch.schema == schema
    assert_equal_prefix(batch, samples, metas, schema)
    assert count_samples(path) == N
    chunks = sum(isinstance(r, Chunk) for r in StreamReader(str(path), emit_chunks=True).records)
    assert chunks > 20  # the small chunk size gives many chunks
    sub = read_samples(path, fields=["expert/bins", "obs/ego"])
    assert set(sub.arrays) == {"expert/bins", "obs/ego"} and np.array_equal(sub.arrays["obs/ego"], batch.arrays["obs/ego"])
    with pytest.raises(DataError, match="nope"):
        read_samples(path, fields=["nope"])
    r = check_file(path)
    assert r.ok and r.messages == (3 * N if policy else 2 * N) and r.recovered_path is None  # + scalars, + scene


def test_read_dir(tmp_path, schema):
    s1, m1 = write_file(tmp_path / "b.mcap", schema, n=20, seed=1)
    s0, m0 = write_file(tmp_path / "a.mcap", schema, n=30, seed=0)
    batch = read_dir(tmp_path)
    assert len(batch) == 50
    assert_equal_prefix(batch, s0 + s1, m0 + m1, schema)
    write_file(tmp_path / "c.mcap", sample_schema(OBS), n=2)
    with pytest.raises(DataError, match=r"c\.mcap.*a\.mcap"):
        read_dir(tmp_path)
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="no \\*.mcap"):
        read_dir(tmp_path / "empty")


# ------------------------------------------------------------------ truncation / recovery
def chunk_ends(path: Path) -> list[tuple[int, int, int]]:
    """(end offset, messages, sample messages) of every chunk of a file, from a plain stream scan."""
    out, sample_ids = [], set()
    with open(path, "rb") as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                inner = breakup_chunk(rec)
                sample_ids |= {r.id for r in inner if isinstance(r, Channel) and r.topic == SAMPLE_TOPIC}
                msgs = [r for r in inner if isinstance(r, Message)]
                out.append((f.tell(), len(msgs), sum(m.channel_id in sample_ids for m in msgs)))
    return out


def test_truncated_files_refused_and_recovered(tmp_path, written, schema):
    path, samples, metas = written
    data = path.read_bytes()
    ends = chunk_ends(path)
    assert sum(e[1] for e in ends) == 3 * N and sum(e[2] for e in ends) == N  # sample, scalars, scene
    mid_chunk = (ends[len(ends) // 2 - 1][0] + ends[len(ends) // 2][0]) // 2
    cuts = [len(data) - 8, len(data) - 1, len(data) - 200, ends[-1][0], ends[len(ends) // 3][0], mid_chunk, 400]
    for cut in cuts:
        bad = tmp_path / f"cut{cut}.mcap"
        bad.write_bytes(data[:cut])
        digest = hashlib.sha256(bad.read_bytes()).hexdigest()
        with pytest.raises(DataError) as e:
            read_samples(bad)
        assert str(bad) in str(e.value) and "takead data check" in str(e.value)
        with pytest.raises(DataError, match="takead data check"):
            count_samples(bad)

        r = check_file(bad)
        expected = sum(n for end, n, _ in ends if end <= cut)
        expected_samples = sum(k for end, _, k in ends if end <= cut)
        assert not r.ok and r.error
        assert r.recovered_messages == expected, cut
        if expected == 0:  # not even the first chunk (with the schemas and channels) survived
            assert r.recovered_path is None and not (tmp_path / f"cut{cut}.recovered.mcap").exists()
            continue
        assert r.recovered_path == str(tmp_path / f"cut{cut}.recovered.mcap")
        assert hashlib.sha256(bad.read_bytes()).hexdigest() == digest  # the original is untouched
        rec = read_samples(r.recovered_path)
        assert len(rec) == expected_samples
        assert_equal_prefix(rec, samples, metas, schema)
        assert check_file(r.recovered_path).ok
        assert not check_file(bad, recover=False).recovered_path
    assert {c: 0 for c in cuts if sum(n for end, n, _ in ends if end <= c) == 0} == {400: 0}


def test_following_each_damage_message_ends_in_success_or_a_final_message(tmp_path, written, capsys, caplog):
    import logging
    import shlex

    from takead.app.cli import main
    from takead.data import read_dir

    path, _, _ = written
    data = path.read_bytes()
    demos = tmp_path / "demos"
    demos.mkdir()
    shutil.copy(path, demos / "a.mcap")
    bad = demos / "b.mcap"
    bad.write_bytes(data[:len(data) // 2])
    # a reader refuses the damaged file by name and says what to run …
    with pytest.raises(DataError) as e:
        read_dir(demos)
    assert str(bad) in str(e.value)
    advice = re.search(r"`(takead data check [^`]+)`", str(e.value)).group(1)
    assert main(shlex.split(advice)[1:]) == 1  # … which recovers its complete chunks (1: a file was damaged)
    assert f"recovered {bad}" in capsys.readouterr().out
    with caplog.at_level(logging.WARNING, logger="takead.data"):  # … and then every reader reads the copy
        batch = read_dir(demos)
        assert len(read_dir(demos)) == len(batch) == N + count_samples(bad.with_name("b.recovered.mcap"))
        assert main(["data", "inspect", str(demos)]) == 0
    assert sum("reading its recovered copy" in r.getMessage() for r in caplog.records) == 1  # said once
    capsys.readouterr()
    # a file of which nothing can be kept: the check says so and what to do, and doing it ends the errors
    junk = demos / "c.mcap"
    junk.write_bytes(data[:400])
    with pytest.raises(DataError, match="takead data check"):
        read_dir(demos)
    assert main(["data", "check", str(junk)]) == 1
    out = capsys.readouterr().out
    assert f"failed: {junk}" in out and "nothing in it could be kept" in out and f"move {junk} out" in out
    junk.rename(tmp_path / "c.mcap")
    assert len(read_dir(demos)) == len(batch)


def test_flush_bounds_crash_loss(tmp_path, schema):
    """A writer that dies without close(): everything before the last flush() is recoverable."""
    path, crashed = tmp_path / "live.mcap", tmp_path / "crashed.mcap"
    rng = np.random.default_rng(5)
    samples = [random_sample(schema, rng) for _ in range(60)]
    w = SampleWriter(path, schema)  # 1 MiB chunks: nothing reaches disk without a flush
    for i in range(50):
        w.write(samples[i], meta_for(i), i)
    w.flush()
    for i in range(50, 60):
        w.write(samples[i], meta_for(i), i)
    shutil.copyfile(path, crashed)  # the bytes a crash would leave behind
    w.close()
    with pytest.raises(DataError, match="takead data check"):
        read_samples(crashed)
    r = check_file(crashed)
    assert r.recovered_messages == 2 * 50 and r.messages == -1  # samples and their scalars
    assert_equal_prefix(read_samples(r.recovered_path), samples, [meta_for(i) for i in range(60)], schema)
    assert len(read_samples(path)) == 60


def test_corrupt_chunk_crc(tmp_path, written, schema):
    path, samples, metas = written
    data = bytearray(path.read_bytes())
    ends = chunk_ends(path)
    data[ends[5][0] - 20] ^= 0xFF  # inside the compressed data of chunk 5
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(DataError, match="takead data check"):
        read_samples(bad)
    r = check_file(bad)
    assert not r.ok and r.messages == 3 * N and r.recovered_messages == sum(e[1] for e in ends[:5])
    assert_equal_prefix(read_samples(r.recovered_path), samples, metas, schema)


# ---------------------------------------------------------------------- foreign files
def write_foreign(path: Path, schema_name="foo.Bar", schema_encoding=SCHEMA_ENCODING, message_encoding=MESSAGE_ENCODING,
                  schema_data: bytes | None = None):
    schema = sample_schema(OBS)
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(schema_name, schema_encoding, schema_data or schema.to_json())
        cid = w.register_channel(SAMPLE_TOPIC, message_encoding, sid, {"schema_version": "1"})
        w.add_message(cid, log_time=0, data=schema.encode(random_sample(schema, np.random.default_rng(0)), {}), publish_time=0)
        w.finish()


@pytest.mark.parametrize("kwargs, needle", [
    ({"schema_name": "foo.Bar"}, "'foo.Bar'"),
    ({"schema_name": SCHEMA_NAME, "message_encoding": "cdr"}, "'cdr'"),
    ({"schema_name": SCHEMA_NAME, "schema_encoding": "jsonschema"}, "'jsonschema'"),
    ({"schema_name": SCHEMA_NAME}, "format_version None"),  # protobuf, but not written by takead
    ({"schema_name": SCHEMA_NAME, "schema_encoding": LEGACY_SCHEMA_ENCODING, "message_encoding": LEGACY_MESSAGE_ENCODING,
      "schema_data": b'{"name":"x","version":7,"fields":[],"meta_keys":[]}'}, "version 7"),
])
def test_foreign_files_refused(tmp_path, kwargs, needle):
    path = tmp_path / "foreign.mcap"
    write_foreign(path, **kwargs)
    with pytest.raises(DataError) as e:
        read_samples(path)
    assert str(path) in str(e.value) and needle in str(e.value)
    r = check_file(path)
    assert not r.ok and needle in r.error and r.recovered_path is None
    assert not (tmp_path / "foreign.recovered.mcap").exists()


# ------------------------------------------------------------------------------ scene
def _proto_class(schema_rec):
    """The message class of a protobuf schema record, built from the FileDescriptorSet it carries
    (what Foxglove does): proves the file is self-describing."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema_rec.data).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_rec.name))


def test_scene_messages(written):
    path = written[0]
    schema_rec = next(r for r in StreamReader(str(path)).records if getattr(r, "name", None) == "foxglove.SceneUpdate")
    assert schema_rec.encoding == "protobuf"
    scene_cls = _proto_class(schema_rec)
    msgs = [(rec.log_time, scene_cls.FromString(rec.data)) for rec in _records(path, SCENE_TOPIC)]
    assert len(msgs) == N
    for t, m in msgs:
        for e in m.entities:
            assert (e.timestamp.seconds, e.timestamp.nanos) == (t // 10**9, t % 10**9) and e.frame_id == "world"
            assert (e.lifetime.seconds, e.lifetime.nanos) == (0, 0) and e.frame_locked is False
    first = {e.id: e for e in msgs[0][1].entities}
    assert set(first) == {"ego", "v7", "lanes", "plan/policy", "takeover"}
    cube = first["ego"].cubes[0]
    assert (cube.size.x, cube.size.y, cube.size.z) == (5.0, 2.0, 1.5)
    assert (cube.color.r, cube.color.g, cube.color.b, cube.color.a) == pytest.approx((0.2, 0.4, 1.0, 1.0))
    q = cube.pose.orientation
    assert (q.x, q.y) == (0.0, 0.0) and np.isclose(q.z, np.sin(0.05)) and np.isclose(q.w, np.cos(0.05))
    lines = first["lanes"].lines
    assert len(lines) == 2 and lines[0].type == 0 and lines[0].thickness == pytest.approx(0.15)
    assert (lines[1].points[1].x, lines[1].points[1].y) == pytest.approx((50.0, 3.6)) and not lines[0].scale_invariant
    assert [(p.x, p.y) for p in first["plan/policy"].lines[0].points] == [(0.0, 0.0), (10.0, 0.5)]
    assert first["takeover"].texts[0].text == "steer" and first["takeover"].texts[0].billboard
    assert all("lanes" not in {e.id for e in m.entities} for _, m in msgs[1:])  # lanes are sent once
    gone = msgs[5][1].deletions
    assert [(d.id, d.type, d.timestamp.seconds, d.timestamp.nanos) for d in gone] == [("v7", 0, 1, 0)]
    assert len(msgs[6][1].deletions) == 0


def test_every_sample_has_plotable_scalars(written):
    path, samples, metas = written
    schema_rec = next(r for r in StreamReader(str(path)).records if getattr(r, "name", None) == SCALARS_SCHEMA_NAME)
    assert schema_rec.encoding == "jsonschema" and json.loads(schema_rec.data) == SCALARS_JSON_SCHEMA
    rows = [json.loads(r.data) for r in _records(path, SCALARS_TOPIC)]
    assert len(rows) == N
    first = rows[0]
    assert first["speed"] == pytest.approx(float(samples[0]["obs/ego"][0]), rel=1e-6)
    assert [first[f"expert_{k}"] for k in ("throttle", "brake", "steer")] == \
        pytest.approx([float(v) for v in samples[0]["expert/control"]], rel=1e-6)
    assert set(first) <= set(SCALARS_JSON_SCHEMA["properties"]) and first["scenario"] == metas[0]["scenario"]


def test_rollout_scalars_carry_the_policys_choice_and_the_takeover():
    arrays = {"obs/ego": np.array([12.0, 0.0, 0.0]), "expert/control": np.array([0.0, 1.0, 0.1]),
              "policy/control": np.array([0.7, 0.0, 0.0]), "policy/traj_probs": np.array([0.1, 0.6, 0.3]),
              "policy/brake_probs": np.array([0.8, 0.2])}
    got = step_scalars(arrays, {"kind": "takeover", "trigger": "speed", "driver": "expert"})
    assert got["policy_throttle"] == 0.7 and got["expert_brake"] == 1.0 and got["policy_top1_traj"] == 0.6
    assert got["policy_top1_brake"] == 0.8 and got["takeover"] == 1.0 and got["trigger"] == "speed"
    assert step_scalars(arrays, {"kind": "policy", "driver": "policy"})["takeover"] == 0.0


def _records(path, topic):
    recs = list(StreamReader(str(path)).records)
    ids = {r.id for r in recs if getattr(r, "topic", None) == topic}
    return [r for r in recs if isinstance(r, Message) and r.channel_id in ids]


def test_no_scene_channel(tmp_path, schema):
    path = tmp_path / "noscene.mcap"
    write_file(path, schema, n=3, scene=False)
    info = inspect(path)["files"][0]
    assert [c["topic"] for c in info["channels"]] == [SAMPLE_TOPIC, SCALARS_TOPIC]


# -------------------------------------------------------------------------- inspect / CLI
def test_inspect(written, schema):
    path, samples, metas = written
    info = inspect(path)
    assert info["path"] == str(path) and len(info["files"]) == 1
    f = info["files"][0]
    assert f["samples"] == N and f["messages"] == 3 * N
    assert {c["topic"]: c["messages"] for c in f["channels"]} == {SAMPLE_TOPIC: N, SCENE_TOPIC: N, SCALARS_TOPIC: N}
    assert f["schema"] == {"name": SCHEMA_NAME, "version": 1}
    assert f["time"]["start_ns"] == 0 and f["time"]["end_ns"] == (N - 1) * 200_000_000
    ego = np.stack([s["obs/ego"] for s in samples]).astype(np.float32).astype(np.float64)
    st = f["fields"]["obs/ego"]
    assert st["shape"] == [3] and st["dtype"] == "<f4"
    assert np.isclose(st["mean"], ego.mean()) and np.isclose(st["std"], ego.std()) and st["max"] == ego.max()
    bins = np.stack([s["expert/bins"] for s in samples])
    vc = f["fields"]["expert/bins"]["value_counts"]
    assert set(vc) == {"throttle", "brake", "steer"}
    assert vc["brake"] == {str(v): int((bins[:, 1] == v).sum()) for v in np.unique(bins[:, 1])}
    assert f["scenario"] == {"cut_in": 100, "hard_brake": 100, "merge": 100}
    assert f["trigger"]["ttc"] == sum(1 for m in metas if m["trigger"] == "ttc")
    json.dumps(info)  # JSON-serialisable


def run_cli(argv: list[str]) -> int:
    from takead.app.cli import main

    return main(argv)


def test_cli(tmp_path, written, capsys):
    path = written[0]
    d = tmp_path / "dir"
    d.mkdir()
    shutil.copyfile(path, d / "a.mcap")
    assert run_cli(["data", "inspect", str(d / "a.mcap")]) == 0
    assert "obs/agents" in capsys.readouterr().out
    assert run_cli(["data", "inspect", str(d), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["files"][0]["samples"] == N
    assert run_cli(["data", "check", str(d)]) == 0
    assert capsys.readouterr().out.startswith("ok: ")

    data = path.read_bytes()
    (d / "b.mcap").write_bytes(data[: len(data) // 2])
    assert run_cli(["data", "inspect", str(d / "b.mcap")]) == 2  # bad input: exit 2, as every command
    assert "takead data check" in capsys.readouterr().err
    (d / "noise.bin").write_bytes(np.random.default_rng(0).bytes(5000))
    assert run_cli(["data", "frame", str(d / "noise.bin"), "--out", str(tmp_path / "f.png")]) == 2
    assert "truncated or corrupt MCAP file (InvalidMagic" in capsys.readouterr().err
    (d / "noise.bin").unlink()
    assert run_cli(["data", "check", str(d), "--no-recover"]) == 1
    assert "failed: " in capsys.readouterr().out and not (d / "b.recovered.mcap").exists()
    assert run_cli(["data", "check", str(d)]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("ok: ") and out[1].startswith(f"recovered {d / 'b.mcap'}: kept ")
    assert re.search(r"kept (\d+) messages, how many were lost is unknown|kept (\d+) of (\d+) messages, lost \d+", out[1])
    assert out[1].endswith("b.recovered.mcap") and out[2].startswith("  damage: ") and len(out) == 3
    assert (d / "b.recovered.mcap").exists()
    store = tmp_path / "store"  # a replay store keeps its shards one level down, per round
    (store / "round-001").mkdir(parents=True)
    shutil.copyfile(path, store / "round-001" / "shard.mcap")
    assert run_cli(["data", "check", str(store)]) == 0
    assert capsys.readouterr().out.startswith(f"ok: {store / 'round-001' / 'shard.mcap'}")
    assert run_cli(["data", "inspect", str(store), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["files"][0]["samples"] == N

    write_foreign(tmp_path / "foreign.mcap")
    assert run_cli(["data", "check", str(tmp_path / "foreign.mcap")]) == 1
    assert "failed: " in capsys.readouterr().out
    assert run_cli(["data", "check", str(tmp_path / "missing.mcap")]) == 2
    (tmp_path / "empty").mkdir()
    assert run_cli(["data", "check", str(tmp_path / "empty")]) == 2


def test_writer_misuse(tmp_path, schema):
    w = SampleWriter(tmp_path / "w.mcap", schema, scene=False)
    a = random_sample(schema, np.random.default_rng(0))
    with pytest.raises(DataError, match="log_time_ns"):
        w.write(a, {}, -1)
    w.close()
    w.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        w.write(a, {}, 0)
    assert count_samples(tmp_path / "w.mcap") == 0 and len(read_samples(tmp_path / "w.mcap")) == 0
    with SampleWriter(tmp_path / "x.mcap", schema) as w2, pytest.raises(DataError, match="'scenario'"):
        w2.write(a, {"scenario": None}, 0)
    with pytest.raises(DataError, match="colour"):
        with SampleWriter(tmp_path / "y.mcap", schema) as w3:
            w3.write(a, {}, 0, scene={"vehicles": [(0, 0, 0, 5, 2, (255, 0, 0, 255), "ego")], "lanes": None})
    with pytest.raises(DataError, match="shape"):
        FieldSpec("x", "<f4", (-1,))


def test_data_scene_adds_an_ego_frame_scene_to_a_recording_without_one(tmp_path, schema, capsys):
    path = tmp_path / "d" / "noscene.mcap"
    path.parent.mkdir()
    samples, metas = write_file(path, schema, n=5, scene=False)
    before = read_samples(path)
    assert run_cli(["data", "scene", str(tmp_path / "d")]) == 0
    assert "added 5 scenes (frame ego)" in capsys.readouterr().out
    after = read_samples(path)
    assert all(np.array_equal(after.arrays[k], before.arrays[k]) for k in before.arrays) and after.meta == before.meta
    counts = {c["topic"]: c["messages"] for c in inspect(path)["files"][0]["channels"]}
    assert counts == {SAMPLE_TOPIC: 5, SCALARS_TOPIC: 5, SCENE_TOPIC: 5}  # scalars kept, not doubled
    schema_rec = next(r for r in StreamReader(str(path)).records if getattr(r, "name", None) == "foxglove.SceneUpdate")
    scene = _proto_class(schema_rec).FromString(_records(path, SCENE_TOPIC)[0].data)
    ids = {e.id for e in scene.entities}
    assert {"ego", "lanes", "plan/expert"} <= ids and all(e.frame_id == "ego" for e in scene.entities)
    assert run_cli(["data", "frame", str(path), "--index", "2", "--out", str(tmp_path / "f.png")]) == 0
    assert (tmp_path / "f.png").is_file() and "entities" in capsys.readouterr().out
    assert run_cli(["data", "scene", str(path)]) == 0
    assert "has a scene channel already" in capsys.readouterr().out
    assert run_cli(["data", "scene", str(tmp_path / "missing")]) == 2
