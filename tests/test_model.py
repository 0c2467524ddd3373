"""The driving model, its losses, checkpoints and the learned policy at run time."""

import json
import math

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from takead.config import ConfigError, ModelConfig, ObservationConfig, PolicyConfig
from takead.control import BRAKE_BINS, STEER_BINS, THROTTLE_BINS, Control
from takead.policy.agent import ControlState, Distributions, PolicyNet, has_leader
from takead.policy.checkpoint import Checkpoint, CheckpointError, load_checkpoint, save_checkpoint
from takead.policy.dataset import _check_finite, vocab_targets
from takead.policy.follower import TrajectoryFollower, ensemble
from takead.policy.losses import control_kl, detection_loss, kl, prediction_loss, trajectory_kl
from takead.policy.model import DrivingModel, control_log_probs, trajectory_log_probs
from takead.policy.vocab import Vocabulary
from takead.presets import load_preset, preset_names

CFG = ModelConfig(d_model=16, heads=2, encoder_layers=1, ffn=32, modes=3, vocab_size=8)


def _vocab(k=8):
    speeds = np.linspace(0, 20, k)
    return torch.tensor([[[v * 0.5 * j, 0.0] for j in range(1, 7)] for v in speeds], dtype=torch.float32)


def _obs(b=4, seed=0, empty=False):
    g = torch.Generator().manual_seed(seed)
    agents = torch.randn(b, 16, 10, generator=g) * 5
    agents[..., -1] = 0.0 if empty else (torch.rand(b, 16, generator=g) > 0.5).float()
    attrs = torch.zeros(b, 12, 10)
    attrs[..., 0] = 0.0 if empty else 1.0
    cmd = torch.zeros(b, 7)
    cmd[:, 0] = 1
    return {"agents": agents, "lanes": torch.randn(b, 12, 10, 2, generator=g) * 10, "lane_attrs": attrs,
            "ego": torch.tensor([[10.0, 0.0, 0.0, 0.0]]).repeat(b, 1), "command": cmd}


def _model(seed=0):
    torch.manual_seed(seed)
    return DrivingModel(CFG, _vocab()).eval()


def test_forward_shapes_and_distributions_sum_to_one():
    out = _model()(_obs())
    assert out.traj_logits.shape == (4, 8)
    assert [x.shape for x in out.ctrl_logits] == [(4, 5), (4, 2), (4, 9)]
    assert out.det.shape == (4, 16, 9) and out.pred.shape == (4, 16, 3, 6, 2) and out.pred_logits.shape == (4, 16, 3)
    assert torch.allclose(trajectory_log_probs(out.traj_logits).exp().sum(-1), torch.ones(4))
    for lp in control_log_probs(out.ctrl_logits):
        assert torch.allclose(lp.exp().sum(-1), torch.ones(4))


@pytest.mark.parametrize("empty", [False, True])
def test_split_queries_give_the_reference_outputs_and_gradients(empty):
    """Training's route (the shared queries and the command part projected apart) computes what
    the reference route (nn.MultiheadAttention on their sum) does, padding masks included."""
    torch.manual_seed(0)
    model = DrivingModel(CFG, _vocab())
    obs = _obs(b=5, seed=3, empty=empty)
    obs["command"] = F.one_hot(torch.tensor([0, 1, 2, 3, 6]), 7).float()  # a different command part per sample
    outs, grads = [], []
    for split in (False, True):
        model.zero_grad()
        out = model(obs, heads=False, split_queries=split)
        ctrl = sum(lp[:, 0].sum() for lp in control_log_probs(out.ctrl_logits))
        (trajectory_log_probs(out.traj_logits)[:, 1].sum() + ctrl).backward()
        outs.append(torch.cat([out.traj_logits, *out.ctrl_logits], -1).detach())
        grads.append(torch.cat([p.grad.flatten() for p in model.parameters() if p.grad is not None]))
    assert torch.allclose(outs[0], outs[1], atol=1e-5, rtol=1e-5)
    assert len(grads[0]) == len(grads[1]) and torch.allclose(grads[0], grads[1], atol=1e-5, rtol=1e-4)
    assert not torch.equal(outs[0], outs[0].roll(1, 0)), "the samples differ (the check is not vacuous)"


def test_an_empty_scene_gives_finite_outputs():
    out = _model()(_obs(empty=True))
    assert all(torch.isfinite(t).all() for t in (out.traj_logits, out.det, out.pred, *out.ctrl_logits))


def test_model_refuses_a_vocabulary_or_observation_of_the_wrong_shape():
    with pytest.raises(ConfigError, match="vocabulary has shape"):
        DrivingModel(CFG, torch.zeros(5, 6, 2))
    shapes = {"agents": (8, 10), "lanes": (12, 5, 2), "lane_attrs": (12, 10), "ego": (3,), "command": (7,)}
    sized = CFG.with_inputs(shapes)
    assert sized.observation_shapes() == shapes and sized.d_model == CFG.d_model  # sized from the observation
    with pytest.raises(ConfigError, match=r"'agents' has shape \(8,\), the model reads one of rank 2"):
        CFG.with_inputs({**shapes, "agents": (8,)})
    with pytest.raises(ConfigError, match="heads"):
        ModelConfig(d_model=16, heads=3)


# -- losses ---------------------------------------------------------------------------------------
def test_kl_is_zero_at_the_target_and_positive_elsewhere():
    t = torch.tensor([[0.7, 0.3, 0.0]])
    assert kl(t, torch.log(torch.tensor([[0.7, 0.3, 1e-12]]))).item() == pytest.approx(0.0, abs=1e-6)
    assert kl(t, torch.log(torch.tensor([[0.2, 0.4, 0.4]]))).item() > 0.1


def test_vocab_targets_match_the_numpy_vocabulary_and_sum_to_one():
    vocab = _vocab().numpy()
    plans = vocab[[1, 5]] + 0.3
    t_np = Vocabulary(vocab).targets(plans, temperature=1.0)
    t, nearest = vocab_targets(torch.tensor(plans), torch.tensor(vocab), 1.0)
    assert np.allclose(t.numpy(), t_np, atol=1e-5) and torch.allclose(t.sum(-1), torch.ones(2))
    assert nearest.tolist() == [1, 5] == Vocabulary(vocab).nearest(plans).tolist()


def test_trajectory_and_control_kl():
    logits = torch.tensor([[5.0, -5.0, -5.0], [-5.0, -5.0, 5.0]])
    loss, m = trajectory_kl(logits, torch.eye(3)[[0, 2]], torch.tensor([0, 2]))
    assert m["traj/acc"] == 1.0 and loss.item() < 0.05
    ctrl = (torch.randn(2, 5), torch.randn(2, 2), torch.randn(2, 9))
    bins = torch.tensor([[1, 0, 4], [3, 1, 8]])
    loss, m = control_kl(ctrl, bins)
    want = sum(F.cross_entropy(c, b) for c, b in zip(ctrl, bins.unbind(-1)))
    assert loss.item() == pytest.approx(want.item()) and set(m) >= {"ctrl/kl", "ctrl/steer_acc"}


def test_detection_loss_is_zero_only_for_a_perfect_denoiser():
    truth = torch.zeros(1, 2, 10)
    truth[0, 0, :8] = torch.tensor([10.0, 2.0, 5.0, 0.0, 1.0, 0.0, 5.0, 2.0])
    truth[0, 0, -1] = 1
    det = torch.zeros(1, 2, 9)
    det[0, 0, :8] = truth[0, 0, :8] / torch.tensor([20.0, 20, 20, 20, 1, 1, 5, 2])
    det[0, :, -1] = torch.tensor([30.0, -30.0])
    loss, m = detection_loss(det, truth)
    assert loss.item() < 1e-6 and m["det/exist_acc"] == 1.0 and m["det/pos_err_m"] < 1e-5
    det[0, 0, 0] += 0.5
    assert detection_loss(det, truth)[0].item() > 0.05


def test_prediction_loss_takes_the_winning_mode():
    future = torch.tensor([[i * 2.0, 0.0] for i in range(1, 7)])[None, None]  # (1, 1, 6, 2)
    valid = torch.ones(1, 1, 6)
    pred = torch.stack([future[0, 0] + 5.0, future[0, 0], future[0, 0] - 5.0])[None, None]  # mode 1 is exact
    logits = torch.tensor([[[-9.0, 9.0, -9.0]]])
    loss, m = prediction_loss(pred, logits, future, valid)
    assert m["pred/minade_m"] == pytest.approx(0.0, abs=1e-6) and m["pred/mode_acc"] == 1.0 and loss.item() < 1e-3
    loss2, m2 = prediction_loss(pred, torch.tensor([[[9.0, -9.0, -9.0]]]), future, valid)
    assert m2["pred/mode_acc"] == 0.0 and loss2.item() > 10
    zero, _ = prediction_loss(pred, logits, future, torch.zeros(1, 1, 6))  # no valid future: nothing to learn
    assert zero.item() == 0.0


# -- checkpoints ----------------------------------------------------------------------------------
def _save(tmp_path, seed=0, version=3):
    model = _model(seed)
    return save_checkpoint(tmp_path / "ckpt", Checkpoint(model, ObservationConfig(), {"mode": "hybrid"}, version,
                                                        {"note": "test"})), model


def test_checkpoint_round_trip_is_bit_exact(tmp_path):
    d, model = _save(tmp_path)
    ck = load_checkpoint(d)
    a, b = model.state_dict(), ck.model.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert ck.version == 3 and ck.meta == {"note": "test"} and ck.observation == ObservationConfig()
    obs = _obs()
    with torch.no_grad():
        assert torch.equal(model(obs).traj_logits, ck.model(obs).traj_logits)


def test_a_corrupted_weights_file_is_refused_by_name(tmp_path):
    d, _ = _save(tmp_path)
    raw = bytearray((d / "model.safetensors").read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    (d / "model.safetensors").write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="model.safetensors: SHA-256"):
        load_checkpoint(d)


def test_a_truncated_vocabulary_is_refused_by_name(tmp_path):
    d, _ = _save(tmp_path)
    raw = (d / "vocab.safetensors").read_bytes()
    (d / "vocab.safetensors").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CheckpointError, match="vocab.safetensors"):
        load_checkpoint(d)


def test_a_mismatched_config_is_refused_by_name(tmp_path):
    d, _ = _save(tmp_path)
    doc = json.loads((d / "config.json").read_text())
    doc["model"]["ffn"] = 64
    (d / "config.json").write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match=r"shape mismatch agent_in.0.bias: file \(32,\) vs config \(64,\)"):
        load_checkpoint(d)
    doc["model"]["ffn"] = 32
    doc["model"]["colour"] = "red"
    (d / "config.json").write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match="unknown key.*colour"):
        load_checkpoint(d)
    with pytest.raises(CheckpointError, match="not a checkpoint directory"):
        load_checkpoint(tmp_path / "nowhere")


# -- run time -------------------------------------------------------------------------------------
def _net(tmp_path, **policy):
    d, _ = _save(tmp_path)
    return PolicyNet(load_checkpoint(d), PolicyConfig(**policy))


def _np_obs(seed=0):
    return {k: v[0].numpy() for k, v in _obs(1, seed).items()}


def test_policy_net_exposes_distributions_and_top1(tmp_path):
    net = _net(tmp_path)
    d = net([_np_obs(0), _np_obs(1)])
    assert d.traj_probs.shape == (2, 8) and np.allclose(d.traj_probs.sum(1), 1, atol=1e-5)
    assert (d.traj_index == d.traj_probs.argmax(1)).all()
    assert (d.bins == np.stack([d.throttle_probs.argmax(1), d.brake_probs.argmax(1), d.steer_probs.argmax(1)], 1)).all()
    assert np.array_equal(d.plans, net.model.vocab[d.traj_index].numpy())
    sampled = _net(tmp_path / "s", temperature=1.0, top_k=2)([_np_obs(0)] * 64)
    top2 = np.argsort(-d.traj_probs[0])[:2]
    assert set(sampled.traj_index) <= set(top2)


def test_policy_net_refuses_nan_and_stale_weights(tmp_path):
    net = _net(tmp_path)
    bad = _np_obs()
    bad["agents"][0, 0] = np.nan
    with pytest.raises(ValueError, match="'agents' has NaN"):
        net([bad])
    state = {k: v for k, v in net.model.state_dict().items() if k != "vocab"}
    with pytest.raises(ValueError, match="stale weights: version 2 is older than the loaded version 3"):
        net.load_state(2, state)
    net.load_state(4, state)
    assert net.version == 4


def _dist(traj_speed=10.0, bins=(3, 0, 6)):
    plan = np.array([[traj_speed * 0.5 * j, 0.0] for j in range(1, 7)], np.float32)
    return Distributions(np.ones((1, 8)) / 8, np.ones((1, 5)) / 5, np.ones((1, 2)) / 2, np.ones((1, 9)) / 9,
                         np.array([0]), np.array([bins]), plan[None])


def test_driver_modes_follow_the_paper():
    obs = _np_obs()
    obs["ego"] = np.array([10.0, 0.0, 0.0, 0.0], np.float32)
    obs["agents"][:, -1] = 0
    branch = Control(float(THROTTLE_BINS[3]), float(BRAKE_BINS[0]), float(STEER_BINS[6]))
    traj = TrajectoryFollower(0.5).control(_dist().plans[0], 10.0)
    for mode, want in (("control", branch), ("trajectory", traj), ("hybrid", ensemble(branch, traj))):
        out = ControlState(PolicyConfig(mode=mode, creeping=False), 0.2).control(obs, _dist())
        assert out.control == want and out.control_branch == branch
    with pytest.raises(ConfigError, match="PolicyConfig.mode = 'both'"):
        PolicyConfig(mode="both")


def test_creeping_in_the_driver_needs_no_leader():
    obs = _np_obs()
    obs["ego"] = np.array([0.0, 0.0, 0.0, 0.0], np.float32)
    obs["agents"][:, -1] = 0
    still = _dist(traj_speed=0.0, bins=(0, 1, 4))
    drv = ControlState(PolicyConfig(), 0.2)
    outs = [drv.control(obs, still) for _ in range(20)]
    fired = [o.creeping for o in outs]
    assert fired.index(True) == 12 and sum(fired[12:17]) == 5  # after 2.5 s (13 steps), for 1 s (5 steps)
    assert outs[12].control.throttle == 0.7 and outs[12].control.brake == 0.0
    obs["agents"][0, [0, 1, -1]] = [8.0, 0.3, 1.0]  # a leader 8 m ahead in our lane
    assert has_leader(obs["agents"], 30.0, 2.0)
    drv = ControlState(PolicyConfig(), 0.2)
    assert not any(drv.control(obs, still).creeping for _ in range(20))


def test_nan_in_training_data_is_refused_by_field_and_route():
    arrays = {"obs/ego": np.zeros((3, 3), np.float32)}
    arrays["obs/ego"][2, 1] = math.nan
    meta = [{"scenario": "merge", "seed": 7, "step": s} for s in range(3)]
    with pytest.raises(ValueError, match=r"x.mcap: field 'obs/ego' has NaN/inf in sample 2 \(scenario merge, seed 7, step 2\)"):
        _check_finite(arrays, meta, "x.mcap")


# -- presets --------------------------------------------------------------------------------------
def test_presets_load_and_refuse_unknown_keys():
    assert {"smoke", "default", "paper"} <= set(preset_names())
    for name in preset_names():
        load_preset(name)
    p = load_preset("smoke", ["pretrain.batch_size=7", "policy.mode=trajectory", "policy.follower.lookahead=2",
                              "pretrain.lr=1e-5"])
    assert p.pretrain.batch_size == 7 and p.policy.mode == "trajectory" and p.policy.follower.lookahead == 2
    assert p.pretrain.lr == 1e-5
    with pytest.raises(ConfigError, match="unknown key.*'pretrian'"):
        load_preset("smoke", ["pretrian.batch_size=7"])
    with pytest.raises(ConfigError, match="preset smoke.pretrain.lr = -1"):  # the path the user typed
        load_preset("smoke", ["pretrain.lr=-1"])
    with pytest.raises(ConfigError, match="no such file"):
        load_preset("nope")


def test_presets_are_named_by_their_data_and_extend_each_other(tmp_path, capsys):
    from takead.app.cli import main
    from takead.presets import preset_summary

    assert {"takead", "dagger-all", "paper", "smoke", "default"} <= set(preset_names())
    takead, oracle = load_preset("takead"), load_preset("dagger-all")
    assert load_preset("default") == takead  # the alias
    assert (takead.takeover.pre_window, takead.takeover.record_policy) == (0.0, False)  # takeover segments only
    assert oracle.takeover.record_policy and oracle.takeover.pre_window == 2.0  # every state labelled
    assert takead == load_preset("dagger-all", ["takeover.pre_window=0", "takeover.record_policy=false"])
    assert all(preset_summary(n) and "\n" not in preset_summary(n) for n in preset_names())
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = capsys.readouterr().out
    assert all(f"  {n} " in out for n in preset_names()) and "takeover segments only" in out
    (tmp_path / "a.yaml").write_text("extends: b.yaml\n")
    with pytest.raises(ConfigError, match="must name a preset"):
        load_preset(str(tmp_path / "a.yaml"))
    (tmp_path / "mine.yaml").write_text("extends: smoke\nrun:\n  rounds: 7\n")
    mine = load_preset(str(tmp_path / "mine.yaml"))
    assert mine.run.rounds == 7 and mine.model == load_preset("smoke").model
    with pytest.raises(ConfigError, match="no such file"):
        load_preset(str(tmp_path / "x.yaml"))


def test_paper_post_overrides_turn_any_preset_back_into_the_papers_post_optimisation():
    from dataclasses import asdict

    from takead.app.paper import paper_post_overrides
    from takead.config import LearnerConfig, TakeoverConfig

    mine = ["takeover.plan_trigger=true", "takeover.pre_window=2", "learner.simpo_pairs=disagree",
            "learner.simpo_lr=1e-5", "learner.seed=3", "run.samples=99"]
    over = paper_post_overrides(load_preset("default", mine))
    assert "learner.seed=0" not in " ".join(over) and not any(o.startswith("run.samples") for o in over)
    paper = load_preset("default", [*mine, *over])
    assert asdict(paper.takeover) == asdict(TakeoverConfig())
    assert asdict(paper.learner) == asdict(LearnerConfig(seed=3)) and paper.run.collect_below == 60
    assert paper.run.samples == 99 and paper_post_overrides(paper) == []  # budgets stay; nothing left to change


def test_balance_weights_favour_rare_manoeuvres_and_average_one():
    from takead.policy.dataset import balance_weights

    bins = torch.tensor([[1, 0, 4]] * 9 + [[0, 1, 4]])  # nine cruising samples, one braking
    w = balance_weights(bins, 0.5)
    assert w.mean().item() == pytest.approx(1.0) and w[-1].item() == pytest.approx(3 * w[0].item())
    assert torch.equal(balance_weights(bins, 0.0), torch.ones(10))


def test_weighted_losses_reduce_to_the_mean_with_equal_weights():
    ctrl = (torch.randn(3, 5), torch.randn(3, 2), torch.randn(3, 9))
    bins = torch.tensor([[1, 0, 4], [3, 1, 8], [0, 0, 0]])
    plain, _ = control_kl(ctrl, bins)
    assert control_kl(ctrl, bins, torch.full((3,), 2.0))[0].item() == pytest.approx(plain.item())
    only_first = control_kl(ctrl, bins, torch.tensor([1.0, 0.0, 0.0]))[0]
    want = sum(F.cross_entropy(c[:1], b[:1]) for c, b in zip(ctrl, bins.unbind(-1)))
    assert only_first.item() == pytest.approx(want.item())
