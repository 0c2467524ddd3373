"""``takead data export --format minari`` and the parquet export read by Hugging Face ``datasets``:
what each library loads is what :func:`takead.data.read_samples` reads."""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pyarrow.parquet as pq
import pytest

from takead.config import ObservationConfig
from takead.data import SampleWriter, read_samples
from takead.data.export import column, export_parquet
from takead.data.minari_export import export_minari
from takead.data.replay_schema import demo_schema
from takead.errors import InputError

PERCEPTION = ObservationConfig(front=60.0)  # not the default: the env spec must carry the recorded one


def _write(path, schema, metas, seed, split, perception=PERCEPTION):
    rng = np.random.default_rng(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    info = {} if perception is None else {"perception": asdict(perception)}
    with SampleWriter(path, schema, scene=False, split=split, metadata=info) as w:
        for i, m in enumerate(metas):
            a = {f.name: (rng.uniform(-1, 1, f.shape) if f.np_dtype.kind == "f" else rng.integers(0, 3, f.shape))
                 for f in schema.fields}
            w.write(a, m, log_time_ns=i * 200_000_000)


@pytest.fixture()
def store(tmp_path):
    """One round of a store: two takeover segments (pre steps then the expert's) and a run of the
    policy's own steps on one route, two segments on another (one of a single step)."""
    schema = demo_schema(PERCEPTION, {"traj_probs": (4,), "bins": (3,)})
    base = {"split": "train", "round": 1, "policy_version": 3, "actor": "actor-0", "driver": "expert"}
    metas = [{**base, "scenario": "merge", "seed": 7, "step": s, "time": 0.2 * s, "segment": 0,
              "kind": "pre" if s < 12 else "takeover", "trigger": "steer"} for s in range(10, 16)]
    metas += [{**base, "scenario": "merge", "seed": 7, "step": s, "time": 0.2 * s, "segment": -1, "kind": "policy",
               "trigger": "", "driver": "policy"} for s in range(20, 24)]
    metas += [{**base, "scenario": "exit", "seed": 9, "step": s, "time": 0.2 * s, "segment": 0, "kind": "takeover",
               "trigger": "stall"} for s in range(3, 6)]
    metas += [{**base, "scenario": "merge", "seed": 7, "step": s, "time": 0.2 * s, "segment": 1, "kind": "takeover",
               "trigger": "plan"} for s in range(30, 33)]
    metas += [{**base, "scenario": "exit", "seed": 9, "step": 40, "time": 8.0, "segment": 5, "kind": "takeover",
               "trigger": "plan"}]  # a one-step takeover: no Minari episode (it needs a step)
    _write(tmp_path / "store" / "round-01" / "shard-0000.mcap", schema, metas, seed=1, split="train")
    return tmp_path / "store"


def _load(root, dataset_id, monkeypatch):
    import minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root.resolve()))
    return minari.load_dataset(dataset_id)


def test_a_stores_segments_load_as_minari_episodes_with_the_recorded_env(store, tmp_path, monkeypatch):
    report = export_minari(store, tmp_path / "mx")
    assert report.single == 1 and report.samples == 16
    assert report.datasets == {"takead/exit/takeover-train-v0": {"episodes": 1, "steps": 2, "samples": 3},
                               "takead/merge/takeover-train-v0": {"episodes": 3, "steps": 10, "samples": 13}}
    batch = read_samples(store / "round-01" / "shard-0000.mcap")
    ds = _load(tmp_path / "mx", "takead/merge/takeover-train-v0", monkeypatch)
    metas = list(ds.storage.get_episode_metadata(range(len(ds))))
    assert [(m["segment"], m["start_step"], m["kinds"]) for m in metas] == [
        (0, 10, {"pre": 2, "takeover": 4}), (-1, 20, {"policy": 4}), (1, 30, {"takeover": 3})]
    assert {(m["seed"], m["round"], m["policy_version"], m["source"]) for m in metas} == {
        (7, 1, 3, "round-01/shard-0000.mcap")}
    starts = {0: 0, 1: 6, 2: 13}  # the episodes' first rows in the shard
    for k, ep in enumerate(ds.iterate_episodes()):
        rows = np.arange(starts[k], starts[k] + len(ep.rewards) + 1)
        for key in ("agents", "lanes", "lane_attrs", "ego", "command"):
            np.testing.assert_array_equal(ep.observations[key], batch.arrays[f"obs/{key}"][rows])
        np.testing.assert_array_equal(ep.actions, batch.arrays["expert/action"][rows[:-1]])  # the expert's labels
        np.testing.assert_array_equal(ep.infos["expert_action"], batch.arrays["expert/action"][rows])  # the last too
        np.testing.assert_array_equal(ep.infos["policy_traj_probs"], batch.arrays["policy/traj_probs"][rows])
        assert list(ep.infos["kind"]) == [batch.meta[i]["kind"] for i in rows]
        assert list(ep.infos["step"]) == [batch.meta[i]["step"] for i in rows]
        assert ep.truncations[-1] and not ep.terminations.any() and np.isnan(ep.rewards).all()
        policy_drove = np.array([batch.meta[i]["kind"] in ("pre", "policy") for i in rows])
        assert np.isnan(ep.infos["executed_action"][policy_drove]).all()
        np.testing.assert_array_equal(ep.infos["executed_action"][~policy_drove],
                                      batch.arrays["expert/action"][rows][~policy_drove])
    env = ds.recover_environment()  # the env the data was recorded in, with its perception
    assert env.spec.id == "takead/merge-v0" and env.unwrapped.config["split"] == "train"
    assert env.unwrapped.config["perception"] == asdict(PERCEPTION)
    obs, _ = env.reset(seed=7)
    assert {k: v.shape for k, v in obs.items()} == {k: v.shape[1:] for k, v in ep.observations.items()}
    assert ds.spec.action_space.shape == (2,) and ep.actions.dtype == np.float32


def test_demos_are_whole_routes_and_perturbed_steps_keep_what_the_ego_did(tmp_path, monkeypatch):
    schema = demo_schema(ObservationConfig())
    metas = [{"scenario": "cut_in", "seed": 4, "split": "val", "step": s, "time": 0.2 * s, "round": 0,
              "policy_version": 0, "actor": "demo-0", "trigger": "demo", "segment": -1, "driver": "expert+noise"}
             for s in range(8)]
    for s in (2, 3):
        metas[s].update(perturbed=True, executed_acceleration=0.5, executed_steering=-0.25)
    _write(tmp_path / "demos" / "demo-cut_in-0400004.mcap", schema, metas, seed=2, split="val", perception=None)
    report = export_minari(tmp_path / "demos", tmp_path / "mx")
    assert list(report.datasets) == ["takead/cut_in/demos-val-v0"] and len(report.assumed_default) == 1
    ds = _load(tmp_path / "mx", "takead/cut_in/demos-val-v0", monkeypatch)
    (ep,) = list(ds.iterate_episodes())
    assert len(ep.rewards) == 7 and ep.id == 0
    executed = ep.infos["executed_action"]
    np.testing.assert_array_equal(executed[2:4], np.array([[0.5, -0.25]] * 2, np.float32))
    batch = read_samples(tmp_path / "demos" / "demo-cut_in-0400004.mcap")
    np.testing.assert_array_equal(executed[4:], batch.arrays["expert/action"][4:])
    assert list(ep.infos["perturbed"]) == [False, False, True, True, False, False, False, False]
    assert ds.recover_environment().unwrapped.config["perception"] == asdict(ObservationConfig())


def test_minari_export_refuses_what_it_cannot_do_and_writes_nothing(store, tmp_path, capsys):
    from takead.app.cli import main

    other = demo_schema(ObservationConfig(max_agents=8), {"traj_probs": (4,), "bins": (3,)})
    bad = tmp_path / "bad"
    _write(bad / "round-01" / "shard-0000.mcap", other, [{"scenario": "merge", "seed": 1, "step": 0}], seed=0,
           split="train", perception=PERCEPTION)  # 8 agents recorded, the recorded perception says 16
    with pytest.raises(InputError, match=r"its observations have shapes .* its env's observation space"):
        export_minari(bad, tmp_path / "x")
    assert not (tmp_path / "x").exists() and not (tmp_path / "x.partial").exists()
    assert main(["data", "export", str(store), "--out", str(tmp_path / "ok"), "--format", "minari", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "takead/merge/takeover-train-v0: 3 episodes, 10 steps (13 samples)" in out and "MINARI_DATASETS_PATH=" in out
    assert main(["data", "export", str(store), "--out", str(tmp_path / "p"), "--name", "x"]) == 2
    assert "--name names Minari datasets" in capsys.readouterr().err


def test_the_parquet_export_loads_with_hugging_face_datasets(store, tmp_path):
    import datasets

    export_parquet(store, tmp_path / "hf")
    ds = datasets.load_dataset(str(tmp_path / "hf"), cache_dir=str(tmp_path / "cache"))
    batch = read_samples(store / "round-01" / "shard-0000.mcap")
    train = ds["train"].with_format("numpy")
    assert len(train) == len(batch) and list(ds) == ["train"]
    shapes = json.loads(pq.read_schema(tmp_path / "hf" / "data" / "train-00000.parquet").metadata[b"takead"])["columns"]
    order = np.argsort(train["index"])
    for f in batch.schema.fields:
        got = np.stack(train[column(f.name)])[order].reshape(len(batch), *shapes[column(f.name)])
        np.testing.assert_array_equal(got, batch.arrays[f.name])
    assert [train["kind"][i] for i in order] == [m["kind"] for m in batch.meta]
