"""``takead data export``: sample files as a parquet dataset, read back with pyarrow and pandas
(the same arrays and labels as :func:`takead.data.read_samples`)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from takead.data import SampleWriter, read_samples, sample_schema
from takead.data.export import column, export_parquet
from takead.errors import InputError

OBS = {"agents": (16, 10), "lanes": (12, 10, 2), "lane_attrs": (12, 10), "ego": (3,), "command": (7,)}


def _write(path, schema, metas, seed, split=None):
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    with SampleWriter(path, schema, scene=False, split=split) as w:
        for i, m in enumerate(metas):
            a = {f.name: (rng.standard_normal(f.shape) if f.np_dtype.kind == "f" else rng.integers(0, 3, f.shape))
                 for f in schema.fields}
            w.write(a, m, log_time_ns=i * 200_000_000)


@pytest.fixture()
def store(tmp_path):
    """A replay store's layout: two rounds of shards of takeover, pre and policy samples."""
    schema = sample_schema(OBS, policy_fields={"traj_probs": (4,), "bins": (3,)})
    root = tmp_path / "store"
    kinds = ["takeover", "pre", "takeover", "policy"]
    for r in (1, 2):
        metas = [{"scenario": "merge", "seed": 100 * r + i // 2, "split": "train", "step": i, "time": 0.2 * i,
                  "round": r, "policy_version": r - 1, "actor": "a-0", "trigger": "steer" if kinds[i % 4] != "policy"
                  else "", "segment": i // 4, "driver": "expert", "kind": kinds[i % 4]} for i in range(10 + r)]
        _write(root / f"round-{r:02d}" / "shard-0000.mcap", schema, metas, seed=r, split="train")
    (root / "index.jsonl").write_text("")
    return root


def test_export_round_trips_every_array_and_label(store, tmp_path):
    report = export_parquet(store, tmp_path / "ds")
    want = {r: read_samples(store / f"round-{r:02d}" / "shard-0000.mcap") for r in (1, 2)}
    assert report.samples == 23 and report.splits == {"train": 23}
    assert report.kinds == {"takeover": 12, "pre": 6, "policy": 5}
    df = pd.read_parquet(tmp_path / "ds" / "data")
    table = pq.read_table(tmp_path / "ds" / "data")
    shapes = json.loads(pq.read_schema(report.files[0]).metadata[b"takead"])["columns"]
    assert len(df) == len(table) == 23
    for r, batch in want.items():
        rows = df[df["round"] == r].sort_values("index")
        assert list(rows["source"].unique()) == [f"round-{r:02d}/shard-0000.mcap"]
        for f in batch.schema.fields:
            got = np.stack(rows[column(f.name)].to_numpy()).reshape(len(rows), *shapes[column(f.name)])
            np.testing.assert_array_equal(got, batch.arrays[f.name])
            assert got.dtype == batch.arrays[f.name].dtype
        assert rows["kind"].tolist() == [m["kind"] for m in batch.meta]
        assert rows["trigger"].tolist() == [m["trigger"] for m in batch.meta]
        assert rows["policy_version"].tolist() == [m["policy_version"] for m in batch.meta]
        assert rows["perturbed"].isna().all()  # a key the samples do not carry: null
    card = (tmp_path / "ds" / "README.md").read_text()
    assert card.startswith("---\nconfigs:") and "path: data/train-*.parquet" in card
    assert "| `obs.agents` | <f4 | [16, 10] |" in card and "takeover 12, pre 6, policy 5" in card

    one = export_parquet(store, tmp_path / "r2", rounds=[2])
    assert one.samples == 12 and pd.read_parquet(tmp_path / "r2" / "data")["round"].unique().tolist() == [2]


def test_demos_are_kind_demo_and_splits_go_to_their_files(tmp_path):
    schema = sample_schema(OBS)
    demos = tmp_path / "demos"
    for k, split in enumerate(("train", "val")):
        metas = [{"scenario": "cut_in", "seed": k, "split": split, "step": i, "time": 0.2 * i, "driver": "expert"}
                 for i in range(5)]
        _write(demos / f"demo-{k}.mcap", schema, metas, seed=k)
    report = export_parquet(demos, tmp_path / "ds")
    assert report.splits == {"train": 5, "val": 5} and report.kinds == {"demo": 10}
    assert sorted(p.name for p in report.files) == ["train-00000.parquet", "val-00000.parquet"]
    val = pd.read_parquet(tmp_path / "ds" / "data" / "val-00000.parquet")
    assert val["kind"].unique().tolist() == ["demo"] and val["split"].unique().tolist() == ["val"]
    assert "policy.traj_probs" not in val.columns  # demos carry no policy outputs
    assert "- split: val\n    path: data/val-*.parquet" in (tmp_path / "ds" / "README.md").read_text()


def test_export_refuses_what_it_cannot_do_and_writes_nothing(store, tmp_path, capsys):
    from takead.app.cli import main

    out = tmp_path / "full"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(InputError, match="not empty"):
        export_parquet(store, out)
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    with pytest.raises(InputError, match="no sample files"):
        export_parquet(store, tmp_path / "none", rounds=[7])
    assert not (tmp_path / "none").exists()
    assert main(["data", "export", str(tmp_path / "missing"), "--out", str(tmp_path / "x")]) == 2
    assert "takead data export: error:" in capsys.readouterr().err and not (tmp_path / "x").exists()
    assert main(["data", "export", str(store), "--out", str(tmp_path / "ok"), "--round", "1", "--quiet"]) == 0
    assert capsys.readouterr().out.startswith("wrote 11 samples (train 11; by kind: policy 2, pre 3, takeover 6)")


def test_every_metadata_key_has_a_column_type():
    from takead.data.export import META_TYPES
    from takead.data.schema import META_KEYS

    assert set(META_TYPES) == set(META_KEYS)  # a new key needs its type here, or exports would guess it per file


def test_a_damaged_shard_is_refused_by_name_then_read_from_its_recovered_copy(store, tmp_path):
    from takead.data import DataError, check_file, count_samples

    shard = store / "round-02" / "shard-0000.mcap"
    shard.write_bytes(shard.read_bytes()[:-300])  # a store that died mid-file: the summary is gone
    with pytest.raises(DataError, match=r"shard-0000.mcap.*takead data check"):
        export_parquet(store, tmp_path / "ds")
    assert not (tmp_path / "ds").exists() and not (tmp_path / "ds.partial").exists()  # nothing half-written
    result = check_file(shard)
    assert result.recovered_path and count_samples(result.recovered_path) == 12
    report = export_parquet(store, tmp_path / "ds2")
    assert report.samples == 23 and [p.name for p in report.recovered] == ["shard-0000.recovered.mcap"]
    assert "read from their recovered copies" in (tmp_path / "ds2" / "README.md").read_text()
