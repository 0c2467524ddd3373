"""End to end on real demonstrations: record, pre-train (3 stages), evaluate the checkpoint."""

import json

import numpy as np
import pytest

from takead.app.cli import main
from takead.config import PretrainConfig
from takead.policy.checkpoint import load_checkpoint
from takead.policy.dataset import load_samples
from takead.policy.train import STAGES, pretrain
from takead.presets import load_preset

TINY = ["demos.samples=300", "model.vocab_size=16", "model.d_model=16", "model.ffn=32", "pretrain.batch_size=32"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("pretrain")
    argv = ["pretrain", "--data", str(root / "demos"), "--out", str(root / "ckpt"), "--preset", "smoke",
            "--collect", "--workers", "1", "--quiet"]
    for s in TINY:
        argv += ["--set", s]
    assert main(argv) == 0
    return root


def test_pretrain_writes_a_loadable_checkpoint_with_a_report(trained, capsys):
    ck = load_checkpoint(trained / "ckpt")
    report = ck.meta
    assert set(report["stages"]) == set(STAGES) and report["train_samples"] + report["val_samples"] >= 300
    val = report["stages"]["control"]["val"]
    assert {"loss", "l2/mean", "l2/3s", "traj/acc", "ctrl/steer_acc", "det/pos_err_m", "pred/minade_m"} <= set(val)
    assert all(np.isfinite(v) for v in val.values())
    assert ck.model.vocab.shape == (16, 6, 2) and ck.policy["mode"] == "hybrid"
    assert report["preset"] == "smoke" and report["overrides"] == TINY  # what it was trained with
    assert report["data"] == "../demos"  # its demos, relative to the checkpoint: no absolute path of this machine
    assert list((trained / "ckpt" / "tensorboard").glob("events.out.tfevents.*"))


def test_training_reduces_the_validation_loss(trained):
    data = load_samples(trained / "demos")
    preset = load_preset("smoke", TINY)
    cfg = PretrainConfig(**{**preset.pretrain.__dict__, "perception_epochs": 0, "trajectory_epochs": 0,
                            "control_epochs": 8, "lr": 1e-3})
    _, report = pretrain(data, preset.model, cfg)
    untrained_cfg = PretrainConfig(**{**cfg.__dict__, "control_epochs": 0})
    _, before = pretrain(data, preset.model, untrained_cfg)
    after, untrained = report["stages"]["control"]["val"], before["stages"]["control"]["val"]
    assert after["ctrl/kl"] < 0.7 * untrained["ctrl/kl"] and after["l2/mean"] < 0.7 * untrained["l2/mean"]


@pytest.mark.e2e
def test_eval_and_ablation_run_a_checkpoint(trained, tmp_path, capsys):
    ckpt = str(trained / "ckpt")
    out = tmp_path / "eval.json"
    assert main(["eval", "--policy", ckpt, "--routes", "2", "--workers", "1", "--quiet", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["policy"] == ckpt and doc["n_routes"] == 2 and all(r["ended"] != "error" for r in doc["routes"])
    abl = tmp_path / "ablation.json"
    assert main(["ablate-policy", "--policy", ckpt, "--routes", "1", "--workers", "1", "--json", str(abl),
                 "--paper-only"]) == 0
    rows = json.loads(abl.read_text())
    assert [r["variant"] for r in rows] == ["trajectory only", "control only", "hybrid", "hybrid + creeping"]
    assert "hybrid + creeping" in capsys.readouterr().out
    # the full table adds the control-layer options, each one a distinct policy config
    from takead.app.paper import ABLATIONS, PAPER_ABLATIONS

    assert [label for label, _ in ABLATIONS[:PAPER_ABLATIONS]] == [r["variant"] for r in rows]
    assert len({q for _, q in ABLATIONS}) == len(ABLATIONS) and any("ensemble=mean" in q for _, q in ABLATIONS)


def test_a_checkpoint_with_a_bad_policy_override_is_refused(trained, capsys):
    assert main(["eval", "--policy", f"{trained / 'ckpt'}?mode=both", "--routes", "1", "--workers", "1"]) == 2
    assert "policy.mode = 'both'" in capsys.readouterr().err  # the path of the override


def test_inference_is_deterministic(trained):
    from takead.actors.policies import make_policy
    from takead.evaluate import run_route
    from takead.scenarios import RouteSpec

    spec = RouteSpec("cut_in", 1_000_000, "test")
    a = run_route(make_policy(str(trained / "ckpt")), spec)
    b = run_route(make_policy(str(trained / "ckpt")), spec)
    assert a.ended != "error" and a.distance == b.distance and a.completion == b.completion


def test_progress_lines_log_each_tenth_of_a_stage_once():
    from takead.progress import progress_lines

    lines = []
    progress = progress_lines(lines.append)
    for step in range(1, 28):
        progress("control", step, 27, {"loss": 1.0, "samples_per_s": 100.0})
    assert len(lines) == 10 and lines[-1].startswith("pretrain control: 100 % (step 27/27), loss 1.000")
    lines.clear()
    for step in range(1, 4):  # fewer steps than tenths: every step
        progress("perception", step, 3, {"loss": 2.0, "samples_per_s": 10.0})
    assert len(lines) == 3


@pytest.mark.e2e
def test_pre_training_sizes_the_model_from_the_demonstrations_observation_and_records_it(tmp_path):
    from dataclasses import replace

    from takead.actors.demo import collect_demos
    from takead.config import DemoConfig, ObservationConfig
    from takead.data import DataError
    from takead.policy.train import demo_observation, pretrain_checkpoint

    seen = ObservationConfig(max_agents=6, siren_range=0.0)  # v1-like: no siren feature, fewer slots
    collect_demos(str(tmp_path / "demos"), DemoConfig(samples=60, scene=False), perception=seen)
    preset = load_preset("smoke", TINY)
    cfg = replace(preset.pretrain, perception_epochs=1, trajectory_epochs=1, control_epochs=1)
    pretrain_checkpoint(str(tmp_path / "demos"), str(tmp_path / "ckpt"), preset.model, cfg, {})
    ck = load_checkpoint(tmp_path / "ckpt")
    assert ck.observation == seen  # what it will be driven with
    assert (ck.model.cfg.n_agents, ck.model.cfg.ego_features) == (6, 3)  # sized from that observation
    data = load_samples(str(tmp_path / "demos"))
    with pytest.raises(DataError, match=r"observation 'ego' has shape \(4,\), its recorded perception gives \(3,\)"):
        demo_observation(str(tmp_path / "demos"), {**data.obs_shapes, "ego": (4,)})
