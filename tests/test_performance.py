"""The performance work changes no result: every fast path is pinned against the plain one it
replaces, bit for bit (the collision test's prefilter, inference without the perception heads and
with the vocabulary's queries cached, the learner's losses without the heads, a whole rollout)."""

import numpy as np
import pytest
import torch

from takead.actors import forecast
from takead.actors.forecast import boxes_overlap, separating_axes
from takead.policy.model import DrivingModel


def _plain_overlap(c1, h1, l1, w1, c2, h2, l2, w2):
    """The test before the prefilter: separating axes on every pair."""
    return separating_axes(np.asarray(c2, float) - np.asarray(c1, float), h1, l1, w1, h2, l2, w2)


def test_collision_prefilter_answers_exactly_as_the_separating_axis_test():
    rng = np.random.default_rng(0)
    for spread in (2.0, 6.0, 30.0):  # mostly overlapping, borderline, mostly far apart
        k, t = 25, 15
        c1, h1 = rng.normal(0, spread, (1, t, 2)), rng.uniform(-np.pi, np.pi, (1, t))
        c2, h2 = rng.normal(0, spread, (k, t, 2)), rng.uniform(-np.pi, np.pi, (k, t))
        l1, w1 = np.full((k, 1), 5.0), np.full((k, 1), 2.0)
        l2, w2 = rng.uniform(0.5, 8, (k, 1)), rng.uniform(0.5, 3, (k, 1))
        fast, plain = boxes_overlap(c1, h1, l1, w1, c2, h2, l2, w2), _plain_overlap(c1, h1, l1, w1, c2, h2, l2, w2)
        assert fast.shape == plain.shape == (k, t)
        assert np.array_equal(fast, plain)
    # touching edges (the boundary case), a scalar ego against many, nothing near at all
    assert boxes_overlap(np.zeros(2), 0.0, 4.0, 2.0, np.array([[4.0, 0.0], [4.0 + 1e-9, 0.0]]), np.zeros(2), 4.0,
                         2.0).tolist() == [True, False]
    far = boxes_overlap(np.zeros(2), 0.3, 5.0, 2.0, rng.normal(100, 5, (40, 2)), np.zeros(40), 5.0, 2.0)
    assert far.shape == (40,) and not far.any()


def _model(seed: int) -> DrivingModel:
    from takead.config import ModelConfig

    torch.manual_seed(seed)
    vocab = torch.cumsum(torch.rand(16, 6, 2), dim=1)
    return DrivingModel(ModelConfig(d_model=16, heads=2, encoder_layers=1, ffn=32, modes=3, vocab_size=16), vocab).eval()


def _observations(n: int, seed: int = 0) -> list[dict]:
    from takead.config import ModelConfig
    from takead.policy.dataset import synthetic_samples

    data = synthetic_samples(n, ModelConfig(vocab_size=16), seed)
    return [{k: data.data[f"obs/{k}"][i].numpy() for k in ("agents", "lanes", "lane_attrs", "ego", "command")}
            for i in range(n)]


def _reference(model: DrivingModel, observations: list[dict]):
    """The full forward (perception heads on, the vocabulary's queries recomputed)."""
    from takead.policy.model import control_log_probs, trajectory_log_probs

    with torch.inference_mode():
        obs = {k: torch.as_tensor(np.stack([o[k] for o in observations]), dtype=torch.float32) for k in observations[0]}
        out = model(obs)
        return [trajectory_log_probs(out.traj_logits).exp().numpy(),
                *(lp.exp().numpy() for lp in control_log_probs(out.ctrl_logits))]


def test_inference_without_heads_and_with_cached_queries_is_bit_identical():
    from takead.config import ObservationConfig, PolicyConfig
    from takead.policy.agent import PolicyNet
    from takead.policy.checkpoint import Checkpoint

    model = _model(0)
    # unpadded (block=0), as the reference runs: padding a batch to blocks of 8 changes the matmul
    # shapes and so the last bit (evaluation pads to be batch-invariant: test_evaluate)
    net = PolicyNet(Checkpoint(model, ObservationConfig()), PolicyConfig(block=0))
    for batch in (1, 4, 16):
        obs = _observations(batch, seed=batch)
        d = net(obs)
        for got, want in zip((d.traj_probs, d.throttle_probs, d.brake_probs, d.steer_probs), _reference(model, obs)):
            assert np.array_equal(got, want)
    # new weights (the vocabulary stays the checkpoint's): the cached queries follow them
    obs = _observations(4, seed=9)
    before = net(obs).traj_probs
    net.load_state(1, {k: v for k, v in _model(1).state_dict().items() if k != "vocab"})
    after = net(obs).traj_probs
    assert not np.array_equal(before, after)
    assert np.array_equal(after, _reference(net.model, obs)[0])


@pytest.mark.parametrize("stage", ["dagger", "simpo"])
def test_learner_losses_without_the_heads_are_bit_identical(stage, monkeypatch):
    from takead.config import LearnerConfig, ModelConfig, ObservationConfig
    from takead.learner.learning import Learner
    from takead.policy.checkpoint import Checkpoint
    from takead.policy.dataset import synthetic_samples

    data = synthetic_samples(32, ModelConfig(vocab_size=16))
    batch = data.batch(np.arange(32))
    results = []
    for heads in (False, True):
        model = _model(0).train()
        if heads:  # what the losses computed before: the full forward, heads included
            plain = DrivingModel.forward
            monkeypatch.setattr(DrivingModel, "forward",  # the heads back on; the query route kept
                                lambda self, obs, **kw: plain(self, obs, split_queries=kw["split_queries"]))
        learner = Learner(Checkpoint(model, ObservationConfig()), LearnerConfig(device="cpu"))
        loss, _ = getattr(learner, f"{stage}_loss")(batch)
        loss.backward()
        results.append((loss.detach(), {n: p.grad for n, p in model.named_parameters()}))
    (l0, g0), (l1, g1) = results
    assert torch.equal(l0, l1)
    assert g0.keys() == g1.keys()
    for n in g0:
        assert (g0[n] is None) == (g1[n] is None), n
        assert g0[n] is None or torch.equal(g0[n], g1[n]), n


def test_a_rollout_is_bit_identical_with_every_fast_path_off(tiny_ckpt, monkeypatch):
    """Same routes, same policy: the encoded takeover segments and the statistics are identical
    whether the rollout uses the fast paths or the plain ones."""
    from takead.actors.rollout import RolloutSpec, RolloutWorker, slot_routes
    from takead.config import RolloutConfig
    from takead.policy.checkpoint import load_checkpoint

    def rollout():
        cfg = RolloutConfig(envs=2)
        segs = []
        w = RolloutWorker("a0", load_checkpoint(tiny_ckpt), RolloutSpec(cfg), 1,
                          slot_routes(0, 1, cfg), segs.append)
        st = w.run(60)
        return [(s.trigger, s.scenario, s.seed, s.index, s.discarded, s.samples) for s in segs], \
            (st.env_steps, st.policy_steps, st.episodes, dict(st.takeovers), st.samples)

    fast = rollout()
    plain = DrivingModel.forward
    monkeypatch.setattr(DrivingModel, "forward", lambda self, obs, **kw: plain(self, obs))
    monkeypatch.setattr(forecast, "boxes_overlap", _plain_overlap)
    assert fast == rollout()
    assert fast[1][3], "the random policy should have caused takeovers (else this test checks little)"
