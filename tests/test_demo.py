"""Expert demonstrations: recorded to MCAP, resumable without duplicates, readable for training."""

import json

import numpy as np

from actors.demo import INDEX, collect_demos, load_index
from takead.cli import main
from takead.data import read_dir, read_samples


def test_demos_are_recorded_and_resume_without_duplicates(tmp_path):
    first = collect_demos(str(tmp_path), samples=150, workers=1)
    kept = [r for r in first if r.status == "kept"]
    assert kept and sum(r.samples for r in kept) >= 150
    shards = sorted(p.name for p in tmp_path.glob("*.mcap"))
    again = collect_demos(str(tmp_path), samples=150, workers=1)  # already enough: nothing new
    assert sorted(p.name for p in tmp_path.glob("*.mcap")) == shards and len(again) == len(first)
    more = collect_demos(str(tmp_path), samples=400, workers=1)
    names = [(r.scenario, r.seed) for r in more]
    assert len(names) == len(set(names)) and len(list(tmp_path.glob("*.mcap"))) > len(shards)
    lines = [json.loads(x) for x in (tmp_path / INDEX).read_text().splitlines()]
    assert len(lines) == len({(x["scenario"], x["seed"]) for x in lines})
    batch = read_dir(tmp_path)
    assert len(batch) == sum(r.samples for r in more if r.status == "kept")
    assert batch.arrays["obs/agents"].shape[1:] == (16, 10) and batch.arrays["expert/bins"].dtype == np.int64
    assert np.isfinite(batch.arrays["expert/plan"]).all()
    assert batch.arrays["truth/future_valid"].any()
    assert {m["trigger"] for m in batch.meta} == {"demo"}


def test_a_shard_without_an_index_line_is_counted_not_redone(tmp_path):
    collect_demos(str(tmp_path), samples=50, workers=1)
    (tmp_path / INDEX).unlink()
    done = load_index(tmp_path)
    assert len(done) == len(list(tmp_path.glob("*.mcap")))
    for result in done.values():
        assert result.status == "kept" and len(read_samples(tmp_path / result.file)) == result.samples


def test_demo_command(tmp_path, capsys):
    assert main(["demo", "--samples", "40", "--workers", "1", "--out", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "samples/s" in out and "samples per ability" in out
    assert main(["data", "check", str(tmp_path)]) == 0
    assert main(["demo", "--samples", "0", "--out", str(tmp_path)]) == 2
