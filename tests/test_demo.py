"""Expert demonstrations: recorded to MCAP, resumable without duplicates, readable for training."""

import json
from dataclasses import asdict

import numpy as np
import pytest
from support import scene_messages

from takead.actors.demo import INDEX, collect_demos, load_index
from takead.app.cli import main
from takead.config import DemoConfig, ObservationConfig
from takead.data import file_metadata, read_dir, read_samples


@pytest.mark.e2e
def test_demos_are_recorded_and_resume_without_duplicates(tmp_path):
    first = collect_demos(str(tmp_path), DemoConfig(samples=150), workers=1)
    kept = [r for r in first if r.status == "kept"]
    assert kept and sum(r.samples for r in kept) >= 150
    shards = sorted(p.name for p in tmp_path.glob("*.mcap"))
    again = collect_demos(str(tmp_path), DemoConfig(samples=150), workers=1)  # already enough: nothing new
    assert sorted(p.name for p in tmp_path.glob("*.mcap")) == shards and len(again) == len(first)
    more = collect_demos(str(tmp_path), DemoConfig(samples=400), workers=1)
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
    shard = tmp_path / kept[0].file
    scenes = scene_messages(shard)  # a demo opens in Foxglove: one scene per sample, lanes in the first
    assert len(scenes) == kept[0].samples and "lanes" in {e.id for e in scenes[0].entities}
    assert all(e.frame_id == "world" and e.cubes for s in scenes for e in s.entities if e.id.startswith("v"))
    info = file_metadata(shard)  # what made it, for a reader without this run: the env's perception among it
    assert info["split"] == "train" and info["kind"] == "demonstrations" and int(info["seed"]) == kept[0].seed
    assert json.loads(info["perception"]) == asdict(ObservationConfig()) and "expert" in info and "noise" in info


@pytest.mark.e2e
def test_a_shard_without_an_index_line_is_counted_not_redone(tmp_path):
    collect_demos(str(tmp_path), DemoConfig(samples=50), workers=1)
    (tmp_path / INDEX).unlink()
    done = load_index(tmp_path)
    assert len(done) == len(list(tmp_path.glob("*.mcap")))
    for result in done.values():
        assert result.status == "kept" and len(read_samples(tmp_path / result.file)) == result.samples


@pytest.mark.e2e
def test_demo_command(tmp_path, capsys):
    assert main(["demo", "--samples", "40", "--workers", "1", "--out", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "samples/s" in out and "samples per ability" in out
    assert main(["data", "check", str(tmp_path)]) == 0
    assert main(["demo", "--samples", "0", "--out", str(tmp_path)]) == 2


@pytest.mark.e2e
def test_noise_injected_demos_carry_the_experts_label_at_the_perturbed_state(tmp_path):
    """DART: on a perturbed route the executed action differs from the label in bursts, and every
    label is what the expert itself does at the state reached (a replay of the executed actions
    with a fresh expert gives the same labels, step by step)."""
    from dataclasses import asdict

    from takead.actors.demo import DemoWorker
    from takead.actors.expert import Expert
    from takead.config import NoiseConfig, ObservationConfig
    from takead.scenarios import RouteSpec, make_env

    spec = RouteSpec("merge", 3, "train")
    worker = DemoWorker(scene=False, noise=NoiseConfig(share=1.0, rate=0.5))
    result, data = worker.run(spec)
    assert result.status in ("kept", "discarded")
    if data is None:  # the perturbation made the expert fail this route; the labels are still checked below
        worker = DemoWorker(scene=False, noise=NoiseConfig(share=1.0, rate=0.5, steer=0.05, accel=0.5))
        result, data = worker.run(spec)
    assert result.status == "kept", result
    (tmp_path / "demo.mcap").write_bytes(data)
    batch = read_samples(tmp_path / "demo.mcap")
    perturbed = [i for i, m in enumerate(batch.meta) if m.get("perturbed")]
    assert perturbed and len(perturbed) < len(batch)
    assert {m["driver"] for m in batch.meta} == {"expert+noise"}

    env = make_env(spec, perception=asdict(ObservationConfig())).unwrapped
    env.reset(seed=spec.seed)
    expert = Expert()
    expert.reset(env, env.tracker)
    for i, meta in enumerate(batch.meta):
        label = batch.arrays["expert/action"][i]
        out = expert.act(env)
        np.testing.assert_allclose(out.action, label, atol=1e-6)  # the expert's action at this very state
        executed = np.array([meta["executed_acceleration"], meta["executed_steering"]]) if meta.get("perturbed") \
            else out.action
        if meta.get("perturbed"):
            assert np.abs(executed - label).max() > 1e-4
        env.step(executed)
    clean, _ = DemoWorker(scene=False, noise=NoiseConfig(share=0.0)).run(spec)
    assert clean.status == "kept"


@pytest.mark.e2e
def test_test_split_demos_never_mix_with_train_demos_or_reach_training(tmp_path, capsys):
    from takead.data import DataError, SampleWriter, read_samples
    from takead.policy.dataset import load_samples

    test_dir = tmp_path / "test-demos"
    assert main(["demo", "--split", "test", "--samples", "20", "--workers", "1", "--out", str(test_dir), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["demo", "--split", "train", "--samples", "20", "--workers", "1", "--out", str(test_dir), "--quiet"]) == 2
    assert "holds demonstrations of the test split" in capsys.readouterr().err
    shards = sorted(test_dir.glob("*.mcap"))
    assert {s for f in shards for s in read_samples(f).splits.values()} == {"test"}  # in the sample channel's metadata
    with pytest.raises(DataError, match=r"\.mcap: a file of test-split routes \(its sample channel says so\)"):
        load_samples(test_dir, train_only=True)
    old = read_samples(shards[0])  # a file written before the split was recorded: each sample's seed says it
    (tmp_path / "older").mkdir()
    with SampleWriter(tmp_path / "older" / "x.mcap", old.schema, scene=False) as w:
        for i, m in enumerate(old.meta):
            w.write({k: v[i] for k, v in old.arrays.items()}, m, i)
    assert not read_samples(tmp_path / "older" / "x.mcap").splits
    with pytest.raises(DataError, match="a test route: training learns from train routes only"):
        load_samples(tmp_path / "older", train_only=True)
    assert len(load_samples(test_dir)) >= 20  # read as data, they load; only training refuses them
    assert main(["pretrain", "--data", str(test_dir), "--out", str(tmp_path / "ckpt"), "--preset", "smoke",
                 "--quiet"]) == 2
    assert "training learns from train routes only" in capsys.readouterr().err and not (tmp_path / "ckpt").exists()
