"""The ONNX Runtime backend (``policy.backend=onnx``): the same distributions and choices as eager
PyTorch on observations the committed IL checkpoint met driving, and a new export per weight version."""

import numpy as np
import pytest
import torch

from takead.config import ConfigError, PolicyConfig
from takead.policy.agent import LearnedPolicy, PolicyNet
from takead.policy.checkpoint import load_checkpoint
from takead.scenarios import make_env

IL = "results/checkpoints/il"
TOL = 1e-4  # max |Δ log-probability| allowed between the backends


@pytest.fixture(scope="module")
def observations():
    """Observations the IL policy meets on three scenario types (80 steps each, fixed seeds)."""
    policy = LearnedPolicy.load(IL)
    out = []
    for scenario, seed in (("intersection", 3), ("obstacle_overtake", 5), ("merge", 7)):
        env = make_env(scenario, "train")
        obs, _ = env.reset(seed=seed)
        policy.reset(env.unwrapped)
        for _ in range(80):
            out.append(obs)
            obs, _, done, truncated, _ = env.step(policy.act(env.unwrapped, obs))
            if done or truncated:
                break
        env.close()
    return out


def _nets(threads=1):
    torch.set_num_threads(threads)
    ckpt = load_checkpoint(IL)
    eager = PolicyNet(ckpt, PolicyConfig(backend="eager"))
    onnx = PolicyNet(load_checkpoint(IL), PolicyConfig(backend="onnx"))
    return eager, onnx


@pytest.mark.parametrize("batch", [1, 16, 64])
def test_onnx_matches_eager_within_tolerance_and_chooses_the_same(observations, batch):
    eager, onnx = _nets()
    for i in range(0, len(observations) - batch + 1, max(batch, 16)):
        chunk = observations[i:i + batch]
        a, b = eager(chunk), onnx(chunk)
        for field in ("traj_probs", "throttle_probs", "brake_probs", "steer_probs"):
            la, lb = np.log(getattr(a, field)), np.log(getattr(b, field))
            assert np.abs(la - lb).max() <= TOL, (field, i, np.abs(la - lb).max())
        np.testing.assert_array_equal(a.traj_index, b.traj_index)
        np.testing.assert_array_equal(a.bins, b.bins)
        np.testing.assert_array_equal(a.plans, b.plans)


def test_new_weights_are_exported_again_and_stale_ones_refused(observations):
    eager, onnx = _nets()
    chunk = observations[:16]
    before = onnx(chunk).traj_probs
    torch.manual_seed(1)
    state = {k: v + 0.05 * torch.randn_like(v) for k, v in eager.model.state_dict().items() if k != "vocab"}
    eager.load_state(5, state)
    onnx.load_state(5, state)
    after_e, after_o = eager(chunk), onnx(chunk)
    assert np.abs(np.log(after_o.traj_probs) - np.log(before)).max() > 1e-2  # the new weights are in use
    assert np.abs(np.log(after_o.traj_probs) - np.log(after_e.traj_probs)).max() <= TOL
    with pytest.raises(ValueError, match="stale weights: version 4"):
        onnx.load_state(4, state)


def test_nan_observations_are_refused_by_the_onnx_backend_too(observations):
    _, onnx = _nets()
    bad = dict(observations[0])
    bad["ego"] = bad["ego"].copy()
    bad["ego"][0] = np.nan
    with pytest.raises(ValueError, match="observation 1: field 'ego' has NaN"):
        onnx([observations[1], bad])


def test_an_unknown_backend_or_onnx_off_the_cpu_is_refused():
    with pytest.raises(ConfigError, match="backend"):
        PolicyConfig(backend="tensorrt")
    with pytest.raises(ConfigError, match="CPU only"):
        PolicyNet(load_checkpoint(IL), PolicyConfig(backend="onnx"), device="meta")


def test_the_exported_trajectory_log_probs_are_eagers_without_underflow():
    from takead.policy.compiled import stable_trajectory_log_probs
    from takead.policy.model import trajectory_log_probs

    x = torch.cat([torch.linspace(-120, 40, 256)[None], torch.randn(4, 256) * 10])
    a, b = trajectory_log_probs(x), stable_trajectory_log_probs(x)
    assert torch.isfinite(b).all()
    assert (a - b).abs().max() <= 1e-5


@pytest.mark.e2e
def test_evaluation_drives_the_same_routes_with_either_backend_and_exports_once():
    """``takead eval --policy DIR?backend=onnx``: the policy is built afresh for every route, the
    compiled graph is not (one export per weight version per process); the routes end the same."""
    from takead.actors.policies import policy_spec
    from takead.evaluate import RouteWorker
    from takead.policy import compiled
    from takead.scenarios import split_routes

    specs = split_routes("val", n=2)
    perception = load_checkpoint(IL).observation
    eager = RouteWorker(policy_spec(IL), perception)
    onnx = RouteWorker(policy_spec(IL + "?backend=onnx"), perception)
    compiled._SESSIONS.clear()
    for item in enumerate(specs):
        (_, a), = eager.run((1, [item]))
        (_, b), = onnx.run((1, [item]))
        assert (a.ended, a.infractions, len(a.ego_x)) == (b.ended, b.infractions, len(b.ego_x)), item
        np.testing.assert_allclose(a.ego_x, b.ego_x, atol=1e-6)
    assert len(compiled._SESSIONS) == 1
