"""Property tests of the three readers of untrusted input: any bytes or any value gives the
reader's own error (an ``InputError``: exit 2 at the CLI, one line naming the problem), never
another exception. A fixed example budget, derandomised: the same examples on every run."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from takead.config import ConfigError, LearnerConfig, ModelConfig, ObservationConfig, RolloutConfig, from_dict
from takead.data.mcap_check import check_file
from takead.data.mcap_io import SampleWriter
from takead.data.mcap_read import read_samples
from takead.data.schema import DataError, sample_schema
from takead.errors import InputError
from takead.policy.checkpoint import (
    Checkpoint,
    CheckpointError,
    load_checkpoint,
    pack_checkpoint,
    save_checkpoint,
    unpack_checkpoint,
)
from takead.policy.model import DrivingModel
from takead.presets import load_preset

BUDGET = settings(max_examples=150, deadline=None, derandomize=True,
                  suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
SCHEMA = sample_schema({"agents": (16, 10), "lanes": (12, 10, 2), "lane_attrs": (12, 10), "ego": (4,), "command": (7,)})
JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
                    max_leaves=8)


def _message() -> bytes:
    arrays = {f.name: np.zeros(f.shape, dtype=f.np_dtype) for f in SCHEMA.fields}
    return SCHEMA.encode(arrays, {"scenario": "merge", "seed": 3, "split": "train", "step": 0})


def _mutated(data: bytes, cuts: list[tuple[int, int]]) -> bytes:
    """``data`` with bytes overwritten (position, value), then cut to a length if the last is negative."""
    b = bytearray(data)
    for pos, val in cuts:
        if val < 0:
            del b[pos % (len(b) + 1):]
        elif b:
            b[pos % len(b)] = val
    return bytes(b)


EDITS = st.lists(st.tuples(st.integers(0, 1 << 20), st.integers(-1, 255)), max_size=6)


@BUDGET
@given(data=st.binary(max_size=600))
def test_any_bytes_decode_as_a_sample_or_a_data_error(data):
    try:
        SCHEMA.decode(data)
    except DataError:
        pass


@BUDGET
@given(edits=EDITS)
def test_a_damaged_sample_message_decodes_or_is_refused(edits):
    msg = _mutated(_message(), edits)
    try:
        arrays, meta = SCHEMA.decode(msg)
    except DataError:
        return
    assert isinstance(meta, dict) and set(arrays) == {f.name for f in SCHEMA.fields}


@BUDGET
@given(data=st.binary(max_size=400))
def test_any_file_reads_as_samples_or_a_data_error(data, tmp_path):
    path = tmp_path / "shard.mcap"
    path.write_bytes(data)
    with pytest.raises(InputError):  # no bytes this short hold a sample
        read_samples(path)


@functools.cache
def shard() -> bytes:
    """A finished shard of 3 samples, as bytes (chunk size 1 kB: several chunks to damage)."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "s.mcap"
        arrays = {f.name: np.zeros(f.shape, dtype=f.np_dtype) for f in SCHEMA.fields}
        with SampleWriter(path, SCHEMA, scene=False, scalars=False, chunk_size=1024) as w:
            for i in range(3):
                w.write(arrays, {"scenario": "merge", "seed": 3, "split": "train", "step": i}, i * 100_000_000)
        return path.read_bytes()


@BUDGET
@given(edits=EDITS)
def test_a_damaged_shard_reads_or_is_refused_and_its_check_never_raises(edits, tmp_path):
    path = tmp_path / "shard.mcap"
    path.write_bytes(_mutated(shard(), edits))
    try:
        batch = read_samples(path)
        assert len(batch) <= 3
    except InputError:
        pass
    result = check_file(path, recover=False)  # the reader of `takead data check`: a verdict, never a traceback
    assert result.ok or result.error


@functools.cache
def packed() -> dict[str, bytes]:
    """A small model's packed checkpoint (built once; not a fixture: hypothesis would print it)."""
    torch.manual_seed(0)
    cfg = ModelConfig(d_model=8, heads=2, encoder_layers=1, ffn=8, modes=2, vocab_size=4)
    return pack_checkpoint(Checkpoint(DrivingModel(cfg, torch.randn(4, cfg.plan_points, 2)), ObservationConfig()))


@BUDGET
@given(key=st.sampled_from(["config", "vocab", "weights"]), edits=EDITS)
def test_a_damaged_packed_checkpoint_loads_or_is_refused(key, edits):
    blob = {**packed(), key: _mutated(packed()[key], edits)}
    try:
        unpack_checkpoint(blob)
    except CheckpointError:
        pass


@BUDGET
@given(doc=JSON)
def test_any_json_as_a_checkpoint_config_is_refused_or_loads(doc):
    try:
        unpack_checkpoint({**packed(), "config": json.dumps(doc).encode()})
    except CheckpointError:
        pass


@BUDGET
@given(cls=st.sampled_from([LearnerConfig, RolloutConfig, ModelConfig, ObservationConfig]),
       data=st.dictionaries(st.sampled_from(["batch_size", "dagger_lr", "envs", "scenarios", "d_model", "heads",
                                             "range_m", "nosuch", "simpo", "takeover"]), JSON, max_size=3))
def test_any_values_build_a_config_or_a_config_error(cls, data):
    try:
        from_dict(cls, data)
    except ConfigError:
        pass


@BUDGET
@given(items=st.lists(st.text(alphabet="learnr.pomt_sizb=0123456789-e[]{}:,' \"nan", max_size=24), max_size=3))
def test_any_set_overrides_build_a_preset_or_a_config_error(items):
    try:
        load_preset("smoke", items)
    except ConfigError:
        pass


@BUDGET
@given(key=st.sampled_from(["files", "version", "model", "observation", "policy", "meta", "format_version"]),
       value=JSON)
def test_a_checkpoint_directory_with_any_value_in_its_config_loads_or_is_refused(key, value, tmp_path_factory):
    d = tmp_path_factory.mktemp("ckpt") / "c"
    save_checkpoint(d, unpack_checkpoint(packed()))
    doc = json.loads((d / "config.json").read_text())
    (d / "config.json").write_text(json.dumps({**doc, key: value}))
    try:
        load_checkpoint(d)
    except CheckpointError:
        pass
