"""Data-parallel gradients (takead.policy.parallel): the whole batch's loss, metrics and gradient,
over helper processes, as one process computes them; helpers that go away stop the step, loudly."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from takead.config import LearnerConfig, ModelConfig, PretrainConfig
from takead.learner.learning import Learner
from takead.policy.checkpoint import load_checkpoint
from takead.policy.dataset import synthetic_samples, vocab_targets
from takead.policy.losses import control_kl, detection_loss, trajectory_kl
from takead.policy.model import DrivingModel
from takead.policy.parallel import LocalGradients, ParallelGradients, gradients, layout
from takead.policy.train import pretrain

CFG = ModelConfig(d_model=16, heads=2, encoder_layers=1, ffn=32, modes=3, vocab_size=16)


def _model(seed=0):
    torch.manual_seed(seed)
    return DrivingModel(CFG, torch.randn(CFG.vocab_size, CFG.plan_points, 2) * 5)


def _loss(model, batch, out):
    target, nearest = vocab_targets(batch.plan, model.vocab, 1.0)
    loss, m = trajectory_kl(out.traj_logits, target, nearest, batch.weight)
    ctrl, mc = control_kl(out.ctrl_logits, batch.bins, batch.weight)
    loss = loss + ctrl
    if out.det is not None:
        det, md = detection_loss(out.det, batch.truth)
        loss, mc = loss + det, {**mc, **md}
    return loss, {**m, **mc}


@pytest.fixture(scope="module")
def pair():
    """One model, its in-process gradients and the same over 2 processes."""
    model = _model()
    par = ParallelGradients(model, 2)
    yield model, LocalGradients(model), par
    par.close()


def _grads(model, g, batch, heads):
    model.zero_grad(set_to_none=True)
    loss, m = g.backward(batch.obs, lambda out: _loss(model, batch, out), heads, True)
    return loss.item(), m, [None if p.grad is None else p.grad.clone() for p in model.parameters()]


@pytest.mark.parametrize("n", [1, 7, 64])
@pytest.mark.parametrize("heads", [False, True])
def test_two_processes_give_one_process_s_loss_metrics_and_gradient(pair, n, heads):
    model, local, par = pair
    data = synthetic_samples(64, CFG, seed=n)
    data.data["weight"] = torch.rand(64) + 0.5  # a weighted mean: the shards' sizes must not matter
    batch = data.batch(np.arange(n))
    want, got = _grads(model, local, batch, heads), _grads(model, par, batch, heads)
    # the loss of the whole batch's outputs (a shard's forward may round differently from the batch's)
    assert got[0] == pytest.approx(want[0], rel=1e-5) and got[1] == pytest.approx(want[1], rel=1e-5)
    for a, b in zip(want[2], got[2]):
        assert (a is None) == (b is None)  # the heads' parameters keep no gradient without heads
        if a is not None:
            torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6)
    names = [k for k, _ in model.named_parameters()]
    grad = dict(zip(names, got[2]))
    assert (grad["det_head.0.weight"] is None) != heads  # with heads: the detection loss reaches its head
    assert grad["pred_head.0.weight"] is None  # the loss uses no prediction: an output no gradient flows through


def test_a_frozen_parameter_gets_no_gradient_and_the_rest_still_match(pair):
    model, local, par = pair
    batch = synthetic_samples(16, CFG).batch(np.arange(16))
    model.traj_embed.requires_grad_(False)
    try:
        want, got = _grads(model, local, batch, False), _grads(model, par, batch, False)
    finally:
        model.traj_embed.requires_grad_(True)
    names = [k for k, _ in model.named_parameters()]
    assert got[2][names.index("traj_embed")] is None
    for a, b in zip(want[2], got[2]):
        if a is not None:
            torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6)


@pytest.mark.e2e
def test_more_processes_than_samples_leave_a_shard_empty():
    model = _model(1)
    batch = synthetic_samples(2, CFG).batch(np.arange(2))
    want = _grads(model, LocalGradients(model), batch, False)
    with_three = ParallelGradients(model, 3)
    try:
        got = _grads(model, with_three, batch, False)
    finally:
        with_three.close()
    assert got[0] == pytest.approx(want[0], rel=1e-5)
    for a, b in zip(want[2], got[2]):
        if a is not None:
            torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6)
    assert all(h.returncode == 0 for h in with_three.helpers)  # closed: every helper exited on the stop header


@pytest.mark.e2e
def test_dagger_over_two_processes_matches_one_and_repeats_bit_for_bit(tiny_ckpt):
    def run(processes):
        torch.manual_seed(0)
        ck = load_checkpoint(tiny_ckpt)
        data = synthetic_samples(96, ck.model.cfg, seed=3)
        learner = Learner(ck, LearnerConfig(dagger_epochs=2, dagger_lr=1e-3, batch_size=32, device="cpu"),
                          processes=processes)
        try:
            out = learner.dagger(data)
        finally:
            learner.close()
        return out, torch.cat([p.detach().reshape(-1).clone() for p in learner.model.parameters()])

    start = torch.cat([p.detach().reshape(-1) for p in load_checkpoint(tiny_ckpt).model.parameters()])
    (one, w1), (two, w2), (again, w3) = run(1), run(2), run(2)
    timeless = lambda m: {k: v for k, v in m.items() if k != "samples_per_s"}  # noqa: E731
    assert timeless(again) == timeless(two)  # the metrics repeat too
    assert one["samples"] == two["samples"] == 192
    assert two["loss"] == pytest.approx(one["loss"], rel=1e-4)
    # Adam's early steps are ~lr·sign(g): where the true gradient is ~0 (a key bias, a logit shift
    # under softmax) rounding picks the sign, so single weights may part by a step; the whole
    # parts by a small fraction of what training moved it
    assert (w2 - w1).norm() < 0.05 * (w1 - start).norm()
    assert torch.equal(w3, w2)  # deterministic for a fixed number of processes


@pytest.mark.e2e
def test_pretraining_over_two_processes_matches_one():
    data = synthetic_samples(120, CFG, seed=4)
    data.routes = [f"train-{i // 10}" for i in range(len(data))]
    cfg = PretrainConfig(perception_epochs=1, trajectory_epochs=1, control_epochs=1, batch_size=32, device="cpu",
                         val_fraction=0.25)
    reports = {}
    for processes in (1, 2):
        _, reports[processes] = pretrain(data, CFG, PretrainConfig(**{**cfg.__dict__, "processes": processes}))
        assert reports[processes]["processes"] == processes
    # every stage's validation metrics: the weights themselves part by up to a step where the true
    # gradient is 0 (a key bias, a logit shift under softmax), which Adam takes at full size
    for stage, one in reports[1]["stages"].items():
        two = reports[2]["stages"][stage]["val"]
        assert one["val"].keys() == two.keys()
        for k, v in one["val"].items():
            assert two[k] == pytest.approx(v, rel=1e-3, abs=1e-4), (stage, k)


def test_layout_splits_threads_into_processes_on_the_cpu_only():
    cpu, gpu = torch.device("cpu"), torch.device("cuda")
    assert layout(0, 2, cpu) == (2, 1)  # one process per thread
    assert layout(3, 2, cpu) == (3, 1)
    assert layout(1, 2, cpu) == (1, 2)  # one process, its threads
    assert layout(0, 1, cpu) == (1, 1)
    assert layout(0, 8, gpu) == (1, 8)
    assert isinstance(gradients(_model(), 1), LocalGradients)


@pytest.mark.e2e
def test_a_helper_that_dies_fails_the_step_by_name():
    model = _model()
    par = ParallelGradients(model, 2)
    batch = synthetic_samples(8, CFG).batch(np.arange(8))
    par.helpers[0].kill()
    par.helpers[0].wait()
    with pytest.raises(RuntimeError, match=r"lost a helper: rank 1 \(pid \d+\) exited with code -9"):
        _grads(model, par, batch, False)
    with pytest.raises(RuntimeError, match="closed"):
        _grads(model, par, batch, False)


PARENT = """
import sys, time, torch
from takead.config import ModelConfig
from takead.policy.model import DrivingModel
from takead.policy.parallel import ParallelGradients
cfg = ModelConfig(d_model=16, heads=2, encoder_layers=1, ffn=32, modes=3, vocab_size=16)
g = ParallelGradients(DrivingModel(cfg, torch.zeros(16, 6, 2)), 2)
print(g.helpers[0].pid, flush=True)
time.sleep(600)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, its parent gone before reaping it) counts as gone
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split(")")[-1].split()[0] != "Z"


@pytest.mark.e2e
def test_helpers_exit_when_rank_0_is_killed():
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True)
    try:
        helper = int(parent.stdout.readline())
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 60  # a bound for a hang, not a timing: they go within seconds
        while _alive(helper) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not _alive(helper), "a helper outlived its rank 0"
    finally:
        parent.kill()
