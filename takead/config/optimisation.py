"""Configs of training: the fields pre-training and the learner share, the learner's rounds, pre-training."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from takead.config.fields import DEVICE, AtLeastOne, Count, NonNegative, Positive, check_field
from takead.validation import OneOf, Range, validate


@dataclass(frozen=True)
class TrainingConfig:
    """The fields pre-training and the learner share: the batch and the optimiser step's shape, the
    seed, where it runs. ``processes``, ``split_queries``, ``device`` and ``threads`` change how a
    step is computed, not what is learned (beyond float rounding)."""

    batch_size: AtLeastOne = 64
    weight_decay: NonNegative = 0.0
    """AdamW's decoupled weight decay."""
    grad_clip: NonNegative = 1.0
    """Max global gradient norm (0 = off)."""
    target_temperature: Positive = 1.0
    """τ of the trajectory target softmax(−d²/τ) [m²]."""
    seed: Count = 0
    device: Annotated[str, DEVICE] = "auto"
    """``auto`` (a GPU when present, else CPU), ``cpu``, ``cuda``, ``cuda:1`` ..."""
    threads: Count = 0
    """Torch threads on the CPU (0 = one per CPU of the node it runs on). Training is
    bit-reproducible for the same data, config, seed and thread and process counts."""
    processes: Count = 1
    """Data-parallel training processes on the CPU (:mod:`takead.policy.parallel`): each batch split
    across them, one torch thread each, the gradient summed; the same step up to float rounding.
    0 = one per thread it would have (``threads``, else one per CPU); 1 = one process with
    ``threads`` torch threads (the default: on the 2-vCPU machine it was measured on, 2 processes
    gave 0.84-1.04x the samples/s of 1 process with 2 threads, ``python -m benchmarks.learner``,
    which measures it on yours). On a GPU, training runs in one process."""
    split_queries: bool = True
    """Project each branch's shared queries and their per-sample command part apart in training
    (``DrivingModel.forward(split_queries=True)``): the same outputs up to float rounding, ~1.1x
    the samples/s of the reference route (``false``, the learner before it; kept for the benchmark)."""


@dataclass(frozen=True)
class LearnerConfig(TrainingConfig):
    """Post-optimisation per round. Every default reproduces the paper (the presets tune them).

    The paper's own fields (with the paper's values): ``dagger``, ``simpo``,
    ``trajectory``, ``control``, ``dagger_epochs`` (1), ``dagger_lr`` (5e-5), ``simpo_epochs`` (10),
    ``simpo_lr`` (1e-6), ``beta`` (0.1), ``gamma`` (0.1), ``batch_size`` (the paper's is 48; 64 here).
    This project's, each off or neutral by default: the sample weights and shares
    (``takeover_weight``, ``pre_weight``, ``policy_weight``, ``balance``, ``takeover_share``,
    ``demo_share``, ``rollout_cap``), SimPO's variants (``simpo_optimizer``, ``simpo_pairs``,
    ``simpo_data``, ``simpo_rejected``, ``simpo_anchor``, ``simpo_preference``), ``blend``,
    ``lr_schedule`` (cosine: this project's reading of the paper's "initial learning rates") and
    the base's execution fields. The ones measured and lost: ARCHITECTURE.md, "Knobs that lost"."""

    dagger: bool = True
    simpo: bool = True
    trajectory: bool = True
    """Post-optimise the trajectory branch."""
    control: bool = True
    """Post-optimise the control branch."""
    dagger_epochs: Count = 1
    dagger_lr: Positive = 5e-5
    takeover_weight: Positive = 1.0
    """DAgger loss weight of a takeover sample relative to a demo sample (1 = the paper's plain
    union of the data)."""
    pre_weight: Positive = 1.0
    """DAgger loss weight of a ``pre`` sample (the policy's own step before a trigger, ``takeover.pre_window``)."""
    policy_weight: Positive = 1.0
    """DAgger loss weight of a ``policy`` sample (any policy step, ``takeover.record_policy``)."""
    balance: NonNegative = 0.0
    """DAgger weights each sample by the frequency of its expert bins to the power −balance, as
    pre-training does (``pretrain.balance``); 0 = the paper's plain KL."""
    takeover_share: Annotated[float, Range(ge=0, lt=1)] = 0.0
    """Share of every DAgger batch drawn from the rollout samples (takeover, pre, policy), the rest
    from the demos; an epoch is one pass over the demos. 0 = the paper: batches of the plain union."""
    demo_share: Annotated[float, Range(gt=0, le=1)] = 1.0
    """Not in the paper (1 = the paper: every demo in every DAgger epoch): each DAgger epoch passes
    over a fresh random subset of this share of the demos (the rollout samples all stay), so a
    round's learning costs this share of the time."""
    rollout_cap: Count = 0
    """Not in the paper (0 = the paper: every rollout sample of every round in every DAgger epoch):
    each DAgger epoch passes over at most this many rollout samples (takeover, pre, policy), a
    fresh random subset of all rounds' each epoch, so a round's learning stops growing with the
    rounds. A round with fewer keeps them all (the same batches as 0)."""
    simpo_epochs: Count = 10
    simpo_lr: Positive = 1e-6
    simpo_optimizer: Annotated[str, OneOf("shared", "own")] = "shared"
    """``shared``: SimPO steps DAgger's AdamW (its moments carry over; the paper is silent);
    ``own``: SimPO has its own AdamW state, saved and resumed with the learner's."""
    simpo_pairs: Annotated[str, OneOf("all", "disagree")] = "all"
    """``all``: the loss is averaged over every sample, those whose expert choice already is the
    argmax counting 0 (the paper's mean); ``disagree``: averaged over the others only."""
    simpo_data: Annotated[str, OneOf("round", "takeover")] = "round"
    """Which of the current round's samples SimPO learns from: ``round`` — every sample the round
    stored (its takeover segments, and ``pre`` / ``policy`` samples where the tier records them);
    ``takeover`` — only the states of the segments the expert drove (the paper's D_takeover)."""
    simpo_rejected: Annotated[str, OneOf("argmax", "recorded")] = "argmax"
    """SimPO's dispreferred action y_l: ``argmax`` — the current policy's top-1, recomputed at every
    step (the paper); ``recorded`` — what the policy chose at that state when it was collected
    (stored with every rollout sample)."""
    simpo_anchor: NonNegative = 0.0
    """Not in the paper (0 = the paper): weight of an NLL term on y_w added to SimPO's loss, against
    lowering the loss by flattening the whole distribution (as CPO / SimPO+SFT do)."""
    simpo_preference: NonNegative = 1.0
    """Weight of SimPO's preference term (1 = the paper; 0 with ``simpo_anchor`` > 0: the NLL anchor
    alone, the control arm that shows what the preference itself adds)."""
    beta: Positive = 0.1
    gamma: NonNegative = 0.1
    blend: Annotated[float, Range(gt=0, le=1)] = 1.0
    """Not in the paper (1 = the paper: the trained weights as they are): the round's checkpoint is
    ``blend`` × the weights it trained to + (1 − ``blend``) × the weights the round started from
    (weight-space averaging as in WiSE-FT, Wortsman et al. 2022; over rounds an exponential moving
    average), which keeps what the round moved in common and damps the rest."""
    lr_schedule: Annotated[str, OneOf("cosine", "constant")] = "cosine"
    """Within each stage: ``cosine`` anneals from ``dagger_lr`` / ``simpo_lr`` to 0 (the paper's
    "initial learning rates", read as its pre-training's cosine annealing); ``constant`` keeps them."""

    def __post_init__(self) -> None:
        validate(self)
        check_field(self.trajectory or self.control, "LearnerConfig", "control", self.control,
                    "at least one branch must be trained")


@dataclass(frozen=True)
class PretrainConfig(TrainingConfig):
    """Three-stage imitation pre-training."""

    perception_epochs: Count = 8
    """Stage 1: detection denoising + multi-modal prediction."""
    trajectory_epochs: Count = 3
    """Stage 2: + trajectory branch (KL to the vocabulary targets)."""
    control_epochs: Count = 3
    """Stage 3: + control branch (KL to the expert's bins)."""
    batch_size: AtLeastOne = 128
    lr: Positive = 2e-4
    """Initial learning rate of every stage's cosine schedule."""
    weight_decay: NonNegative = 0.01
    aux_weight: NonNegative = 1.0
    """Weight of the earlier stages' losses in the later stages."""
    balance: NonNegative = 0.5
    """Weight each sample by the frequency of its expert bins to the power −balance in the branch
    losses (0 = off): braking is 3 % of the demos, steering 16 %."""
    val_fraction: Annotated[float, Range(ge=0, lt=1)] = 0.1
    """Share of demo routes held out for validation."""

    def __post_init__(self) -> None:
        validate(self)

    def epochs(self, stage: str) -> int:
        return getattr(self, f"{stage}_epochs")
