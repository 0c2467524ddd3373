"""Losses: pure functions of tensors returning ``(loss, metrics)``; no config, no Ray.

Distributions: the trajectory branch's is its sigmoid scores normalised to sum to 1
(:func:`takead.policy.model.trajectory_log_probs`); the control branch's is a softmax per group.
The imitation losses are ``KL(target ‖ policy)`` (forward KL, i.e. cross-entropy minus the
target's entropy): the paper writes ``D_KL(d ‖ d_expert)``, but the reverse direction is
undefined where the target puts zero mass, as a one-hot control label does everywhere but one
bin; the forward direction is the standard imitation objective and has the same minimiser.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torch.nn import functional as F

from takead.policy.model import DET_FEATURES, POS_SCALE, SPEED_SCALE, control_log_probs, trajectory_log_probs

Metrics = dict[str, float]
_DET_SCALE = (POS_SCALE, POS_SCALE, SPEED_SCALE, SPEED_SCALE, 1.0, 1.0, 5.0, 2.0)


def kl(target: Tensor, log_probs: Tensor) -> Tensor:
    """``KL(target ‖ exp(log_probs))`` per row (0·log 0 = 0)."""
    t = target.clamp_min(0)
    return (torch.xlogy(t, t) - t * log_probs).sum(-1)


def detection_loss(det: Tensor, truth: Tensor) -> tuple[Tensor, Metrics]:
    """Denoising of every agent slot: existence (BCE on the truth's ``valid``) and the noise-free
    state (smooth L1 in model units) where the agent exists.

    ``det`` (B, N, 9) from the model; ``truth`` (B, N, 10) ``truth/agents``."""
    exists = truth[..., -1]
    exist_loss = F.binary_cross_entropy_with_logits(det[..., -1], exists)
    scale = det.new_tensor(_DET_SCALE)
    err = F.smooth_l1_loss(det[..., :DET_FEATURES], truth[..., :DET_FEATURES] / scale, reduction="none").sum(-1)
    n = exists.sum().clamp_min(1)
    state_loss = (err * exists).sum() / n
    with torch.no_grad():
        pos_err = (((det[..., :2] * POS_SCALE - truth[..., :2]) ** 2).sum(-1).sqrt() * exists).sum() / n
        acc = ((det[..., -1] > 0).float() == exists).float().mean()
    loss = exist_loss + state_loss
    return loss, {"det/loss": loss.item(), "det/exist_acc": acc.item(), "det/pos_err_m": pos_err.item()}


def prediction_loss(pred: Tensor, pred_logits: Tensor, future: Tensor, valid: Tensor) -> tuple[Tensor, Metrics]:
    """Multi-modal future prediction, winner-takes-all: the mode nearest the true future (mean
    displacement over its valid points) is regressed (smooth L1), and classified (cross-entropy).

    ``pred`` (B, N, M, P, 2) metres; ``pred_logits`` (B, N, M); ``future`` (B, N, P, 2);
    ``valid`` (B, N, P) in {0, 1}. Agents with no valid future point are ignored."""
    v = valid.float()
    has = v.sum(-1) > 0  # (B, N)
    if not has.any():
        zero = pred.sum() * 0 + pred_logits.sum() * 0
        return zero, {"pred/loss": 0.0, "pred/minade_m": 0.0, "pred/mode_acc": 0.0}
    pred, logits, future, v = pred[has], pred_logits[has], future[has], v[has]  # (A, M, P, 2) ...
    disp = (pred - future[:, None]).norm(dim=-1)  # (A, M, P)
    ade = (disp * v[:, None]).sum(-1) / v.sum(-1, keepdim=True)  # (A, M)
    best = ade.argmin(dim=1)
    chosen = pred[torch.arange(len(best)), best]  # (A, P, 2)
    reg = (F.smooth_l1_loss(chosen / POS_SCALE, future / POS_SCALE, reduction="none").sum(-1) * v).sum() / v.sum()
    cls = F.cross_entropy(logits, best)
    loss = reg * 10.0 + cls
    with torch.no_grad():
        minade = ade.min(dim=1).values.mean()
        acc = (logits.argmax(-1) == best).float().mean()
    return loss, {"pred/loss": loss.item(), "pred/minade_m": minade.item(), "pred/mode_acc": acc.item()}


def _mean(x: Tensor, weight: Tensor | None) -> Tensor:
    return x.mean() if weight is None else (x * weight).sum() / weight.sum()


def trajectory_kl(traj_logits: Tensor, target: Tensor, nearest: Tensor, weight: Tensor | None = None
                  ) -> tuple[Tensor, Metrics]:
    """KL from the target distribution over the vocabulary (``(B, K)``, rows sum to 1) to the
    branch's, averaged with optional per-sample ``weight``; metric ``traj/acc``: top-1 is the
    entry nearest the expert plan (``nearest`` (B,))."""
    lp = trajectory_log_probs(traj_logits)
    loss = _mean(kl(target, lp), weight)
    with torch.no_grad():
        acc = (lp.argmax(-1) == nearest).float().mean()
    return loss, {"traj/kl": loss.item(), "traj/acc": acc.item()}


def control_kl(ctrl_logits: tuple[Tensor, Tensor, Tensor], bins: Tensor, weight: Tensor | None = None
               ) -> tuple[Tensor, Metrics]:
    """KL from the expert's one-hot bins (``(B, 3)``: throttle, brake, steer) to each control
    group's softmax, summed over the groups (optional per-sample ``weight``)."""
    total, metrics = 0.0, {}
    for name, lp, target in zip(("throttle", "brake", "steer"), control_log_probs(ctrl_logits), bins.unbind(-1)):
        loss = _mean(F.nll_loss(lp, target, reduction="none"), weight)  # KL to a one-hot target = its CE
        total = total + loss
        metrics[f"ctrl/{name}_acc"] = (lp.argmax(-1) == target).float().mean().item()
    metrics["ctrl/kl"] = float(total.item())
    return total, metrics


def simpo_loss(log_probs: Tensor, preferred: Tensor, beta: float, gamma: float,
               weight: Tensor | None = None, rejected: Tensor | None = None,
               anchor: float = 0.0, preference: float = 1.0) -> tuple[Tensor, Metrics]:
    """The paper's preference loss ``L_PO = L_SimPO + log σ(−γ)`` with |y| = 1, where
    ``L_SimPO = −log σ(β·log π(y_w|x) − β·log π(y_l|x) − γ)``.

    ``log_probs`` (B, K) is the current policy's distribution, ``preferred`` (B,) the expert's
    choice y_w; y_l is ``rejected`` (B,) when given (e.g. the action the policy took at that state
    when it was collected), else the current argmax, recomputed on every call (the paper). A sample
    whose y_l is y_w contributes exactly 0 (and no gradient). ``anchor`` > 0 adds ``anchor`` × the
    NLL of y_w (as CPO / SimPO+SFT do): without it the loss can fall by flattening the whole
    distribution rather than raising y_w. ``preference`` weighs the preference term (0: the anchor
    alone, the arm that tells what the preference itself adds)."""
    rejected = log_probs.detach().argmax(-1) if rejected is None else rejected
    lp_w = log_probs.gather(-1, preferred[:, None]).squeeze(-1)
    lp_l = log_probs.gather(-1, rejected[:, None]).squeeze(-1)
    margin = beta * (lp_w - lp_l)
    same = preferred == rejected
    per = torch.where(same, torch.zeros_like(margin), -F.logsigmoid(margin - gamma) + F.logsigmoid(margin.new_tensor(-gamma)))
    loss = preference * _mean(per, weight)
    if anchor:
        loss = loss + anchor * _mean(-lp_w, weight)
    with torch.no_grad():
        m = {"loss": loss.item(), "margin": margin.mean().item(), "agree": same.float().mean().item(),
             "argmax_agree": (log_probs.argmax(-1) == preferred).float().mean().item()}
    return loss, m
