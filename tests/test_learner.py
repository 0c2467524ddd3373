"""The preference loss and the learner's DAgger/SimPO steps."""

import numpy as np
import pytest
import torch

from takead.config import ConfigError, LearnerConfig, PolicyConfig
from takead.learner.learning import Learner, Passes
from takead.policy.agent import PolicyNet
from takead.policy.checkpoint import load_checkpoint
from takead.policy.losses import simpo_loss


def test_simpo_is_exactly_zero_when_the_expert_is_already_the_argmax():
    lp = torch.log_softmax(torch.tensor([[2.0, 0.0, -1.0], [0.0, 3.0, 0.0]]), -1).requires_grad_()
    loss, m = simpo_loss(lp, torch.tensor([0, 1]), beta=0.1, gamma=0.1)
    assert loss.item() == 0.0 and m["agree"] == 1.0
    loss.backward()
    assert torch.count_nonzero(lp.grad) == 0


def test_simpo_prefers_the_expert_over_the_current_argmax():
    logits = torch.tensor([[2.0, 0.0, -1.0]], requires_grad=True)
    lp = torch.log_softmax(logits, -1)
    loss, m = simpo_loss(lp, torch.tensor([1]), beta=0.1, gamma=0.1)
    margin = 0.1 * (lp[0, 1] - lp[0, 0])
    want = -torch.nn.functional.logsigmoid(margin - 0.1) + torch.nn.functional.logsigmoid(torch.tensor(-0.1))
    assert loss.item() == pytest.approx(want.item()) and loss.item() > 0 and m["margin"] < 0
    loss.backward()
    assert logits.grad[0, 1] < 0 < logits.grad[0, 0]  # a step raises y_w and lowers y_l


def _data(ck, n=256, seed=0):
    from takead.policy.dataset import synthetic_samples

    data = synthetic_samples(n, ck.model.cfg, seed)
    data.data["expert/plan"] = ck.model.vocab[torch.randint(0, ck.model.cfg.vocab_size, (n,))] + 0.05
    return data


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dagger_and_simpo_move_the_policy_to_the_expert(tiny_ckpt, seed):
    torch.manual_seed(seed)  # independent of what ran before in the session
    ck = load_checkpoint(tiny_ckpt)
    data = _data(ck, seed=seed)
    cfg = LearnerConfig(dagger_epochs=3, dagger_lr=3e-3, simpo_epochs=15, simpo_lr=3e-3, batch_size=64, device="cpu")
    learner = Learner(ck, cfg)
    first = learner.dagger(data)
    later = learner.dagger(data)
    assert later["traj/kl"] < first["traj/kl"] and later["ctrl/kl"] < first["ctrl/kl"]
    before = learner.simpo(data.subset(np.arange(64)))
    after = learner.simpo(data.subset(np.arange(64)))
    # SimPO's objective: the expert's choice gains on the argmax (the margin rises towards 0), the
    # loss falls; agreement itself need not rise (flattening the lead also lowers the loss)
    assert after["loss"] < before["loss"] and after["traj/margin"] > before["traj/margin"]
    margins = lambda m: sum(m[f"{k}/margin"] for k in ("throttle", "brake", "steer"))  # noqa: E731
    assert margins(after) > margins(before)


def test_publish_bumps_the_version_and_loads_into_a_policy(tiny_ckpt):
    ck = load_checkpoint(tiny_ckpt)
    learner = Learner(ck, LearnerConfig(device="cpu"))
    version, blob = learner.publish()
    assert version == ck.version + 1 and isinstance(blob, bytes)
    from safetensors.torch import load

    net = PolicyNet(load_checkpoint(tiny_ckpt), PolicyConfig())
    net.load_state(version, load(blob))
    assert net.version == version
    with pytest.raises(ConfigError, match="at least one branch"):
        LearnerConfig(trajectory=False, control=False)


def test_learner_state_round_trip_resumes_identically(tiny_ckpt, tmp_path):
    ck = load_checkpoint(tiny_ckpt)
    data = _data(ck, 128)
    cfg = LearnerConfig(dagger_epochs=1, dagger_lr=1e-3, batch_size=32, device="cpu")
    a = Learner(ck, cfg)
    a.dagger(data)
    a.save_state(tmp_path)
    from takead.policy.checkpoint import Checkpoint, save_checkpoint

    save_checkpoint(tmp_path / "ckpt", Checkpoint(a.model, ck.observation, {}, a.version))
    b = Learner(load_checkpoint(tmp_path / "ckpt"), cfg)
    b.load_state(tmp_path)
    ra, rb = a.dagger(data), b.dagger(data)  # the same next epoch: same shuffles, same moments
    assert ra["loss"] == pytest.approx(rb["loss"], rel=1e-5)
    sa, sb = a.model.state_dict(), b.model.state_dict()
    assert all(torch.allclose(sa[k], sb[k], atol=1e-6) for k in sa)


def test_each_stage_anneals_its_learning_rate_from_the_initial_one(tiny_ckpt):
    ck = load_checkpoint(tiny_ckpt)
    data = _data(ck, 128)
    seen: dict[str, list[float]] = {"dagger": [], "simpo": []}
    progress = lambda tag, k, total, m: seen[tag].append(m["lr"])  # noqa: E731
    learner = Learner(ck, LearnerConfig(dagger_epochs=2, dagger_lr=1e-3, simpo_epochs=2, simpo_lr=1e-4, batch_size=32,
                                        device="cpu"))
    learner.dagger(data, progress)
    learner.simpo(data, progress)
    for tag, base in (("dagger", 1e-3), ("simpo", 1e-4)):
        lrs = seen[tag]
        assert len(lrs) == 8 and lrs[0] == pytest.approx(base)  # 2 epochs of 4 batches, from the initial LR
        assert all(a > b for a, b in zip(lrs, lrs[1:])) and lrs[-1] < 0.05 * base  # cosine, to ~0
    flat: list[float] = []
    Learner(load_checkpoint(tiny_ckpt), LearnerConfig(dagger_lr=1e-3, batch_size=32, lr_schedule="constant",
                                                      device="cpu")).dagger(data, lambda t, k, n, m: flat.append(m["lr"]))
    assert flat == [1e-3] * 4
    with pytest.raises(ConfigError, match="LearnerConfig.lr_schedule"):
        LearnerConfig(lr_schedule="linear")


def _with_kinds(data, rollout: int):
    """The last ``rollout`` samples marked as takeovers (KINDS index 1), the rest demos."""
    kinds = torch.zeros(len(data), dtype=torch.long)
    kinds[len(data) - rollout:] = 1
    data.data["meta/kind"] = kinds
    return data


def test_mixed_batches_hold_the_rollout_share_and_pass_over_every_demo_once():
    from takead.learner.learning import mixed_batches

    rng = np.random.default_rng(0)
    demos, rollout = np.arange(0, 200), np.arange(200, 210)
    batches = mixed_batches(demos, rollout, 64, 0.3, rng)
    k = round(0.3 * 64)
    assert all(np.sum(b >= 200) == k for b in batches)  # the share, in every batch
    seen = np.concatenate([b[b < 200] for b in batches])
    assert sorted(seen.tolist()) == demos.tolist()  # each demo once per epoch
    drawn = np.concatenate([b[b >= 200] for b in batches])
    counts = np.bincount(drawn - 200, minlength=10)
    assert counts.max() - counts.min() <= 1  # the few rollout samples cycled evenly


def test_dagger_batches_carry_the_configured_takeover_share(tiny_ckpt):
    ck = load_checkpoint(tiny_ckpt)
    data = _with_kinds(_data(ck, 256), 16)
    shares: list[float] = []
    cfg = LearnerConfig(dagger_epochs=1, dagger_lr=1e-4, batch_size=32, takeover_share=0.25, device="cpu")
    out = Learner(ck, cfg).dagger(data, lambda tag, k, n, m: shares.append(m["rollout_share"]))
    assert shares and all(s == pytest.approx(0.25) for s in shares) and out["rollout_share"] == pytest.approx(0.25)
    plain: list[float] = []  # the paper: batches of the union, about 16/256 rollout samples each
    Learner(load_checkpoint(tiny_ckpt), LearnerConfig(dagger_epochs=1, batch_size=32, device="cpu")).dagger(
        data, lambda tag, k, n, m: plain.append(m["rollout_share"]))
    assert np.mean(plain) == pytest.approx(16 / 256)
    with pytest.raises(ConfigError, match="LearnerConfig.takeover_share"):
        LearnerConfig(takeover_share=1.0)


def test_a_demo_share_passes_over_a_fresh_subset_of_the_demos_each_epoch(tiny_ckpt):
    ck = load_checkpoint(tiny_ckpt)
    learner = Learner(ck, LearnerConfig(batch_size=32, device="cpu"))
    data = _with_kinds(_data(ck, 256), 16)  # 240 demos, 16 rollout samples
    for share in (0.0, 0.25):  # the union's batches, and batches with a rollout share
        epochs = [np.concatenate(learner._orders(data, Passes(1, 1e-3, share, demo_share=0.25))) for _ in range(2)]
        for seen in epochs:
            demos = seen[seen < 240]
            assert len(demos) == 60 and len(set(demos.tolist())) == 60  # a quarter of the demos, each once
            assert set(range(240, 256)) <= set(seen.tolist())  # every rollout sample stays
        assert set(epochs[0][epochs[0] < 240].tolist()) != set(epochs[1][epochs[1] < 240].tolist())  # a fresh subset
    full = np.concatenate(learner._orders(data, Passes(1, 1e-3, 0.25)))
    assert sorted(full[full < 240].tolist()) == list(range(240))  # the default: every demo
    with pytest.raises(ConfigError, match="LearnerConfig.demo_share"):
        LearnerConfig(demo_share=0.0)


def test_a_rollout_cap_passes_over_a_fresh_subset_of_the_rollout_samples_each_epoch(tiny_ckpt):
    ck = load_checkpoint(tiny_ckpt)
    data = _with_kinds(_data(ck, 256), 64)  # 192 demos, 64 rollout samples
    for demo_share in (1.0, 0.5):
        learner = Learner(ck, LearnerConfig(batch_size=32, device="cpu"))
        epochs = [np.concatenate(learner._orders(data, Passes(1, 1e-3, 0.0, demo_share, rollout_cap=16))) for _ in range(2)]
        for seen in epochs:
            rolls = seen[seen >= 192]
            assert len(rolls) == 16 and len(set(rolls.tolist())) == 16  # the cap, each once
            assert (seen < 192).sum() == round(demo_share * 192)  # the demos as without a cap
        assert set(epochs[0][epochs[0] >= 192].tolist()) != set(epochs[1][epochs[1] >= 192].tolist())
    for cap in (64, 1000):  # at or above the rollout count: the same batches as no cap
        a = Learner(ck, LearnerConfig(batch_size=32, device="cpu"))._orders(data, Passes(2, 1e-3, 0.0, 0.5, rollout_cap=cap))
        b = Learner(ck, LearnerConfig(batch_size=32, device="cpu"))._orders(data, Passes(2, 1e-3, 0.0, 0.5))
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    with pytest.raises(ConfigError, match="LearnerConfig.rollout_cap"):
        LearnerConfig(rollout_cap=-1)


def test_simpo_with_its_own_optimiser_leaves_daggers_state_and_resumes(tiny_ckpt, tmp_path):
    from takead.policy.checkpoint import Checkpoint, save_checkpoint

    ck = load_checkpoint(tiny_ckpt)
    data = _data(ck, 128)
    cfg = LearnerConfig(dagger_epochs=1, dagger_lr=1e-3, simpo_epochs=1, simpo_lr=1e-3, batch_size=32, device="cpu",
                        simpo_optimizer="own")
    a = Learner(ck, cfg)
    a.dagger(data)
    moments = {k: v.clone() for k, v in a.opt.state[next(iter(a.model.parameters()))].items()}
    out = a.simpo(data)
    kept = a.opt.state[next(iter(a.model.parameters()))]
    assert all(torch.equal(moments[k], kept[k]) for k in moments)  # SimPO did not touch DAgger's moments
    assert a.simpo_opt is not a.opt and len(a.simpo_opt.state) > 0
    assert {"before/traj/agree", "after/traj/agree", "before/steer/margin", "after/steer/margin"} <= set(out)
    a.save_state(tmp_path)
    assert (tmp_path / "simpo_optimizer.safetensors").is_file()
    save_checkpoint(tmp_path / "ckpt", Checkpoint(a.model, ck.observation, {}, a.version))
    b = Learner(load_checkpoint(tmp_path / "ckpt"), cfg)
    b.load_state(tmp_path)
    ra, rb = a.simpo(data), b.simpo(data)  # the same next SimPO epoch: same moments, same shuffles
    assert ra["loss"] == pytest.approx(rb["loss"], rel=1e-5)
    sa, sb = a.model.state_dict(), b.model.state_dict()
    assert all(torch.allclose(sa[k], sb[k], atol=1e-6) for k in sa)
    shared = Learner(load_checkpoint(tiny_ckpt), LearnerConfig(device="cpu"))
    assert shared.simpo_opt is shared.opt  # the default: one AdamW for both stages (as before)


def test_simpo_over_disagreeing_pairs_only_is_the_mean_of_the_nonzero_terms(tiny_ckpt):
    ck = load_checkpoint(tiny_ckpt)
    data = _data(ck, 64)
    batch = data.batch(np.arange(64))
    learner = {p: Learner(load_checkpoint(tiny_ckpt), LearnerConfig(device="cpu", simpo_pairs=p, trajectory=False))
               for p in ("all", "disagree")}
    (la, ma), (ld, md) = (learner[p].simpo_loss(batch) for p in ("all", "disagree"))
    agree = md["steer/agree"]
    assert 0 < agree < 1  # some samples agree already: "all" dilutes the loss by them
    assert la.item() < ld.item()


def test_blend_keeps_that_share_of_the_rounds_step(tiny_ckpt):
    """``learner.blend=0.25``: the checkpoint is the start + a quarter of the step a plain round takes."""
    ck = load_checkpoint(tiny_ckpt)
    start = {k: v.clone() for k, v in ck.model.state_dict().items()}
    data = _data(ck, 128)
    runs = {}
    for blend in (1.0, 0.25):
        torch.manual_seed(0)
        learner = Learner(load_checkpoint(tiny_ckpt), LearnerConfig(dagger_epochs=1, dagger_lr=1e-3, batch_size=32,
                                                                    blend=blend, device="cpu"))
        learner.dagger(data)
        m = learner.blend_with_start()
        runs[blend] = ({k: v.clone() for k, v in learner.model.state_dict().items()}, m)
    full, part = runs[1.0][0], runs[0.25][0]
    assert runs[1.0][1] == {}  # the paper's setting: nothing changed after training
    assert any(not torch.equal(full[k], start[k]) for k in full)
    for k, v in part.items():
        if v.is_floating_point():
            assert torch.allclose(v, start[k] + 0.25 * (full[k] - start[k]), atol=1e-6), k
    m = runs[0.25][1]
    step = sum(float((full[k] - start[k]).pow(2).sum()) for k in full if full[k].is_floating_point()) ** 0.5
    assert m["blend"] == 0.25 and m["step_norm"] == pytest.approx(step, rel=1e-4) and step > 0
    with pytest.raises(ConfigError, match=r"LearnerConfig\.blend.*must be in \(0, 1\]"):
        LearnerConfig(blend=0.0)


def test_simpo_against_a_recorded_rejection_and_with_an_anchor():
    logits = torch.tensor([[2.0, 0.0, -1.0], [0.0, 1.0, 0.5]], requires_grad=True)
    lp = torch.log_softmax(logits, -1)
    preferred, recorded = torch.tensor([1, 1]), torch.tensor([2, 1])  # the second: the policy took y_w itself
    loss, m = simpo_loss(lp, preferred, beta=0.1, gamma=0.1, rejected=recorded)
    margin = 0.1 * (lp[0, 1] - lp[0, 2])  # y_l is what it took (2), not its argmax (0)
    want = (-torch.nn.functional.logsigmoid(margin - 0.1) + torch.nn.functional.logsigmoid(torch.tensor(-0.1))) / 2
    assert loss.item() == pytest.approx(want.item()) and m["agree"] == 0.5 and m["argmax_agree"] == 0.5
    anchored, _ = simpo_loss(lp, preferred, beta=0.1, gamma=0.1, rejected=recorded, anchor=0.5)
    assert anchored.item() == pytest.approx(loss.item() + 0.5 * float(-lp[[0, 1], [1, 1]].mean()))
    alone, _ = simpo_loss(lp, preferred, beta=0.1, gamma=0.1, rejected=recorded, anchor=0.5, preference=0.0)
    assert alone.item() == pytest.approx(0.5 * float(-lp[[0, 1], [1, 1]].mean()))  # the anchor arm: no preference
    (g,) = torch.autograd.grad(alone, logits, retain_graph=True)
    nll = torch.autograd.grad(0.5 * -lp[[0, 1], [1, 1]].mean(), logits)[0]
    assert torch.allclose(g, nll)


def _rollout(data, kinds: list[int], choice: torch.Tensor | None = None):
    data.data["meta/kind"] = torch.tensor(kinds, dtype=torch.long)
    if choice is not None:
        data.data["policy/choice"] = choice
    return data


def test_simpo_learns_only_from_takeover_samples_when_asked(tiny_ckpt):
    ck = load_checkpoint(tiny_ckpt)
    n = 96
    data = _rollout(_data(ck, n), [1] * 32 + [2] * 32 + [3] * 32)  # takeover, pre, policy
    seen: list[int] = []
    progress = lambda tag, k, total, m: seen.append(k)  # noqa: E731
    out = Learner(ck, LearnerConfig(simpo_epochs=1, simpo_lr=1e-4, batch_size=16, device="cpu",
                                    simpo_data="takeover")).simpo(data, progress)
    assert out["samples"] == 32 and len(seen) == 2  # the 32 takeover samples only: 2 batches of 16
    every = Learner(load_checkpoint(tiny_ckpt), LearnerConfig(simpo_epochs=1, simpo_lr=1e-4, batch_size=16,
                                                              device="cpu")).simpo(data)
    assert every["samples"] == n
    with pytest.raises(ConfigError, match="LearnerConfig.simpo_data"):
        LearnerConfig(simpo_data="policy")


def test_simpo_with_recorded_rejections_uses_the_stored_choice(tiny_ckpt):
    ck = load_checkpoint(tiny_ckpt)
    data = _data(ck, 64)
    batch = data.batch(np.arange(64))
    learner = Learner(ck, LearnerConfig(device="cpu", simpo_rejected="recorded", trajectory=False))
    with pytest.raises(ValueError, match="recorded choices"):
        learner.simpo_loss(batch)  # a sample set without the policy's choices
    batch.policy_choice = torch.cat([torch.zeros(64, 1, dtype=torch.long), batch.bins], 1)  # it took the expert's bins
    loss, m = learner.simpo_loss(batch)
    assert loss.item() == 0.0 and m["steer/agree"] == 1.0  # every pair a tie: nothing to prefer



def test_a_rounds_learning_is_logged_as_one_line_per_stage():
    import json
    from pathlib import Path

    from takead.learner.round_losses import RoundLosses
    from takead.run.loop import learning_lines

    run = Path(__file__).resolve().parents[1] / "results" / "runs" / "t5-both-s0" / "round-01" / "config.json"
    lines = learning_lines(RoundLosses.from_json(json.loads(run.read_text())["meta"]["losses"]))
    assert len(lines) == 4 and lines[2].split()[:2] == ["dagger", "234,760"] and lines[3].split()[0] == "simpo"
    assert "0.63 → 0.64" in lines[3]  # SimPO's trajectory agreement with the expert before → after
    assert all(len(line) < 140 for line in lines)  # no wrapped wall of numbers
