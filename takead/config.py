"""Configuration: frozen dataclasses with docstring help, validated on construction.

Every field can be overridden from a dict (YAML preset, CLI ``--set key=value``); unknown keys
and out-of-range values raise :class:`ConfigError` naming the field.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Annotated, Any, TypeVar

import yaml

from takead.control import COAST, THROTTLE_ACC
from takead.validation import Check, ConfigError, OneOf, Range, field_specs, type_error, validate

__all__ = ["ConfigError", "from_dict", "parse_overrides"]  # and the config classes below

T = TypeVar("T")

# the rules most fields share, by name
Positive = Annotated[float, Range(gt=0)]
NonNegative = Annotated[float, Range(ge=0)]
Share = Annotated[float, Range(ge=0, le=1)]
AtLeastOne = Annotated[int, Range(ge=1)]
Count = Annotated[int, Range(ge=0)]

DEVICE = Check(lambda d: d == "auto" or d.startswith(("cpu", "cuda", "mps")), "must be auto, cpu, cuda[:i] or mps")
"""Where torch runs: ``auto`` (a GPU when present, else the CPU), ``cpu``, ``cuda``, ``cuda:1``, ``mps``."""
SEED_BASE = Range(ge=401_000, lt=1_000_000, why="must be a rollout training seed (401,000 <= seed < 1,000,000: below "
                  "are the demonstrations' seeds and the validation split's, takead.scenarios.VAL_SEED_END)")


def from_dict(cls: type[T], data: dict[str, Any] | None, where: str = "") -> T:
    """Build the frozen dataclass ``cls`` from ``data``, refusing unknown keys and wrong types by the
    path the user typed (``pretrain.batch_size = 64.5: must be an integer, got float``); the ranges
    are checked by the class itself."""
    where = where or cls.__name__
    if data is not None and not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping of fields, got {type(data).__name__} {data!r:.60}")
    data = dict(data or {})
    specs = field_specs(cls)
    unknown = sorted(set(data) - set(specs))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known keys: {sorted(specs)}")
    kwargs = {}
    for name, value in data.items():
        kind = specs[name][0]
        if dataclasses.is_dataclass(kind) and isinstance(value, dict):
            value = from_dict(kind, value, f"{where}.{name}")
        elif typing.get_origin(kind) is tuple and isinstance(value, list):
            value = tuple(value)
        elif kind is float and isinstance(value, str):  # YAML 1.1 reads 1e-5 as a string
            try:
                value = float(value)
            except ValueError:
                pass
        why = type_error(value, kind)
        if why:
            raise ConfigError(f"{where}.{name} = {value!r}: {why}")
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except ConfigError as exc:  # a rule of the class's own, named by the path the user typed
        text = str(exc)
        if where != cls.__name__ and text.startswith(f"{cls.__name__}."):
            raise ConfigError(f"{where}.{text.removeprefix(cls.__name__ + '.')}") from None
        raise


def parse_overrides(items: list[str], what: str = "--set") -> dict:
    """``["a.b=1", "c=x"]`` → ``{"a": {"b": 1}, "c": "x"}``; values parsed as YAML (``1e-5`` a number)."""

    out: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"{what} {item!r}: expected section.field=value")
        *parents, leaf = key.split(".")
        node = out
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"{what} {item!r}: {p!r} is a value, not a section")
        try:
            parsed = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{what} {item!r}: the value is not valid YAML ({str(exc).splitlines()[0]})") from None
        if isinstance(parsed, str):  # YAML 1.1 reads 1e-5 as a string; a number is meant
            try:
                parsed = float(parsed) if any(c in parsed for c in ".eE") else int(parsed)
            except ValueError:
                pass
        node[leaf] = parsed
    return out


def check_field(cond: bool, cls: str, name: str, value: Any, why: str) -> None:
    """A rule between fields (one field's rules are in its annotation)."""
    if not cond:
        raise ConfigError(f"{cls}.{name} = {value!r}: {why}")


@dataclass(frozen=True)
class ObservationConfig:
    """What the policy sees: an imperfect, range-limited, vectorised view in the ego frame.

    v2 (this default) sees 80 m ahead and 40 m behind and hears sirens; v1 checkpoints (40 m /
    20 m, no siren) keep their own observation, stored with their weights.

    The ego frame has x forward and y to the right (highway-env's convention: positive
    steering turns right). This is fixed by the benchmark: every reported number uses the
    defaults below.
    """

    max_agents: AtLeastOne = 16
    """N_a: agent slots, nearest first."""
    max_lanes: AtLeastOne = 12
    """N_m: lane centreline polylines, nearest first."""
    lane_points: Annotated[int, Range(ge=2)] = 10
    """P: points per polyline, resampled uniformly over the part inside the box."""
    front: Positive = 80.0
    """Box extent ahead of the ego [m] (120 m × 30 m box: 80 ahead, 40 behind, 15 each side; v1:
    40 and 20, shorter than what the expert reacts to, so its passing decisions were unlearnable)."""
    back: Positive = 40.0
    """Box extent behind the ego [m]."""
    siren_range: Annotated[float, Range(ge=0, why="must be >= 0 (0 = off)")] = 120.0
    """An ego feature ``siren``: 1 while an emergency vehicle is behind the ego within this range
    [m] — what a driver hears, and how far back the expert makes way for one. 0 = no such
    feature (v1 observations: ``ego`` has 3 values)."""
    side: Positive = 15.0
    """Box half-width [m]."""
    pos_noise: NonNegative = 0.2
    """Std of agent position noise [m] at the ego, growing by ``pos_noise_per_m`` per metre."""
    pos_noise_per_m: NonNegative = 0.01
    """Extra position noise std per metre of distance."""
    vel_noise: NonNegative = 0.3
    """Std of agent velocity noise [m/s]."""
    heading_noise: NonNegative = 0.03
    """Std of agent heading noise [rad]."""
    dropout: Annotated[float, Range(ge=0, lt=1)] = 0.05
    """Probability that a visible agent is missed in a step."""
    occlusion: bool = True
    """Drop agents hidden behind a nearer agent (angular shadow)."""
    lane_spacing: Positive = 2.0
    """Spacing of the cached lane samples [m]."""

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class TakeoverConfig:
    """When the expert takes over and for how long."""

    duration: Positive = 2.0
    """Takeover length [s], fixed."""
    steer_threshold: NonNegative = 0.2
    """Trigger when ``abs(steer_policy − steer_expert)`` exceeds this (normalised steer)."""
    risk_trigger: bool = True
    """Trigger when the expert forecasts that the policy's plan collides."""
    steer_trigger: bool = True
    """Trigger on the steering difference."""
    stuck_speed: NonNegative = 0.1
    """A segment where the ego stays below this speed [m/s] throughout ..."""
    stuck_allowed: bool = True
    """... is kept when the expert meant to stand (a red light, a queue); False discards it."""
    stall_trigger: bool = False
    """Not one of the paper's triggers (off by default): trigger when the ego has stood still (below
    ``stall_speed``) for ``stall_after`` seconds while the expert would drive off (throttle, no brake) —
    the imitation policy's inertia, which neither the collision nor the steering trigger sees."""
    stall_speed: NonNegative = 0.5
    """Speed [m/s] below which the ego counts as standing still, for the stall trigger."""
    stall_after: NonNegative = 1.0
    """Seconds standing still before the stall trigger may fire."""
    plan_trigger: bool = False
    """Not one of the paper's triggers (off by default): trigger when the policy's chosen plan leaves
    the expert's plan sideways by more than ``plan_threshold`` metres within ``plan_horizon`` seconds —
    a missed lane change or overtake, a turn cut or run wide, a drift off the lane centre."""
    plan_threshold: NonNegative = 1.0
    """Lateral distance [m] between the two plans' waypoints (same time) that fires the plan trigger."""
    plan_horizon: Annotated[float, Range(ge=0.5, le=3, why="must be in [0.5, 3] s (the plans' waypoints are 0.5 s "
                                                           "apart, 3 s long)")] = 2.0
    """The plan trigger compares the waypoints up to this time [s] (at most the plans' 3 s)."""
    speed_trigger: bool = False
    """Not one of the paper's triggers (off by default): trigger when the speed the policy's plan asks
    for over its first second differs from the expert's plan's by more than ``speed_threshold`` —
    going where the expert stops or brakes hard, standing or crawling where it drives on."""
    speed_threshold: NonNegative = 3.0
    """Speed difference [m/s] between the two plans (over their first second) that fires the speed trigger."""
    red_light_trigger: bool = False
    """A rule trigger (off by default; it needs no model of the expert's intent): the policy's plan
    crosses a stop line while its light is red, and the expert's plan does not."""
    stop_sign_trigger: bool = False
    """A rule trigger: the policy's plan crosses a stop-sign line the ego has not stopped at, without a
    full stop in the stop zone first, and the expert's plan does not."""
    speeding_trigger: bool = False
    """A rule trigger: over a whole second of the policy's plan, its speed is above what the infraction
    monitor tolerates (110 % of the lane's limit + 0.5 m/s) where it drives, and the expert's plan is not."""
    off_route_trigger: bool = False
    """A rule trigger: a waypoint of the policy's plan lies on no lane (off the drivable area) or more
    than ``route_margin`` from the route's lanes, and the expert's plan keeps to them."""
    emergency_trigger: bool = False
    """A rule trigger: an emergency vehicle is close behind in the ego's lane and the policy's plan is
    still in that lane at the rule horizon, while the expert's plan makes way."""
    rule_horizon: Annotated[float, Range(ge=0.5, le=3, why="must be in [0.5, 3] s (the plans' waypoints are 0.5 s "
                                                           "apart, 3 s long)")] = 2.0
    """The rule triggers look this far [s] along each plan."""
    route_margin: Positive = 4.0
    """Distance [m] from every lane of the route's current and next leg past which a plan's waypoint is off the route."""
    branches_trigger: bool = False
    """An uncertainty trigger (off by default; ThriftyDAgger's novelty, beyond the paper): the policy's
    two branches ask for different manoeuvres — steer ``branches_apart`` or more apart, or one brakes
    and the other does not."""
    branches_apart: NonNegative = 0.2
    """Steer difference (normalised) between the branches that counts as a different manoeuvre."""
    entropy_trigger: bool = False
    """An uncertainty trigger: the entropy of the policy's trajectory scores exceeds ``entropy_threshold``."""
    entropy_threshold: NonNegative = 3.0
    """Entropy [nats] of the trajectory scores above which the entropy trigger fires (a uniform
    score over 256 entries: 5.55)."""
    pre_window: Annotated[float, Range(ge=0, le=3, why="must be in [0, 3] s (a sample leaves the actor once its 3 s "
                                                       "future is known)")] = 0.0
    """Seconds of the policy's own driving just before each trigger to record too, each step labelled
    by the shadow expert at the policy's state (kind ``pre``: HG-DAgger with context; at most 3 s).
    0 = the paper: only the steps the expert drives (kind ``takeover``)."""
    record_policy: bool = False
    """Full DAgger: also record every step the policy drives, labelled by the shadow expert (kind
    ``policy``; no extra simulation). They do not count towards a round's takeover samples."""

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class RolloutConfig:
    """What each rollout actor runs."""

    envs: AtLeastOne = 1
    """Envs per actor (one batched policy forward per step across them)."""
    seed_base: Annotated[int, SEED_BASE] = 500_000
    """Takeover routes are training seeds from here (demos use seeds from 0, the val split 400,000–400,999),
    ``round_stride`` apart per round."""
    round_stride: AtLeastOne = 50_000
    chunk_steps: AtLeastOne = 100
    """Env steps per ``run`` call: one Ray call per chunk, never per step."""
    max_inflight: AtLeastOne = 4
    """Segments sent to the store and not yet acknowledged before the actor waits (back-pressure)."""
    slots: AtLeastOne = 256
    """The most rollout actors one round may start (scale-ups and replacements included); routes are
    disjoint between slots."""
    num_cpus: Positive = 1.0
    """CPUs each rollout actor reserves."""
    resource: Annotated[str, Check(lambda r: r not in ("CPU", "GPU", "memory"),
                                         "must be a custom resource name (CPUs are num_cpus)")] = ""
    """A custom resource each actor also asks one unit of (e.g. ``rollout``, declared by the cluster's
    rollout node type), so that rollout actors land on rollout nodes only; empty: CPUs only."""
    scenarios: tuple[str, ...] = ()
    """Collect on these scenario types only (empty: every type); ``run.collect_below`` sets it per round."""
    scene: bool = True
    """Store a Foxglove scene with every rollout sample (vehicles, lanes, the expert's and the
    policy's plans, who drives and why): a takeover shard opens and plays in Foxglove."""
    live_view: Annotated[int, Range(ge=0, lt=65536, why="must be a port number (0 = off)")] = 0
    """Port of a live Foxglove view (foxglove-sdk's WebSocket server) streaming the first actor's
    first env as it drives, takeovers included; 0 = off."""
    live_view_host: str = "127.0.0.1"
    """Address the live view binds to: loopback unless you say otherwise (e.g. 0.0.0.0 on a cluster node)."""

    def __post_init__(self) -> None:
        validate(self)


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
    """Post-optimisation per round (paper defaults; the presets tune them)."""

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
class RunConfig:
    """The round loop of ``takead run``."""

    rounds: AtLeastOne = 4
    """Post-optimisation rounds (the paper's gains saturate after 4)."""
    samples: AtLeastOne = 2000
    """Takeover samples to store per round."""
    actors: AtLeastOne = 2
    """Rollout actors."""
    eval_routes: Count = 0
    """Routes of ``eval_split`` evaluated after every round (0 = the whole split)."""
    eval_workers: AtLeastOne = 2
    eval_split: Annotated[str, OneOf("val", "test")] = "val"
    """The split every round is evaluated on, and the run's round chosen by (best DS): ``val``; ``test``
    evaluates every round on the test split (how the v1 results were made; no choice then)."""
    test_chosen: bool = True
    """After the last round, evaluate the round chosen on ``eval_split`` once on the test split
    (its ``eval.json``; ``chosen.json`` says which round and why)."""
    collect_below: Annotated[float, Range(ge=0, le=100, why="must be in [0, 100] (DS)")] = 0.0
    """Collect each round only on the scenario types whose DS in the previous round's evaluation is
    below this (the paper: 60); 0 = on every type."""
    wandb_project: str = ""
    """Also log every round's closed-loop and collection scalars (those of ``RUN/tensorboard/rounds``)
    to this Weights & Biases project (needs ``pip install 'takead[wandb]'``; ``WANDB_MODE=offline``
    records locally); empty = TensorBoard only."""

    def __post_init__(self) -> None:
        validate(self)


MODES = ("hybrid", "trajectory", "control")
ENSEMBLES = ("mean", "prefer-trajectory", "prefer-control")
BACKENDS = ("eager", "onnx")


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the model. Observation sizes must match the :class:`ObservationConfig` used."""

    d_model: AtLeastOne = 64
    """Token width C."""
    heads: AtLeastOne = 4
    """Attention heads (must divide ``d_model``)."""
    encoder_layers: AtLeastOne = 2
    """Self-attention layers of the scene encoder."""
    ffn: AtLeastOne = 128
    """Hidden width of the feed-forward blocks."""
    modes: AtLeastOne = 6
    """N_mod: future modes per agent of the prediction head."""
    vocab_size: AtLeastOne = 256
    """k: entries of the trajectory vocabulary."""
    plan_points: AtLeastOne = 6
    """Waypoints per trajectory (0.5 s apart)."""
    n_agents: AtLeastOne = 16
    agent_features: AtLeastOne = 10
    n_lanes: AtLeastOne = 12
    lane_points: AtLeastOne = 10
    lane_features: AtLeastOne = 10
    ego_features: AtLeastOne = 4
    """speed, acceleration, steer (+ siren, with ``observation.siren_range`` > 0)."""
    commands: AtLeastOne = 7
    ego_action_inputs: bool = False
    """Feed the ego's last acceleration and steer (observation ``ego[1:]``) to the model. Off by
    default: the previous action predicts the next one so well that imitation learns to copy it
    and never starts or stops on its own (the copycat problem, Wen et al. 2020); speed stays."""

    def __post_init__(self) -> None:
        validate(self)
        check_field(self.d_model % self.heads == 0, "ModelConfig", "heads", self.heads,
                    f"must divide d_model = {self.d_model}")

    def observation_shapes(self) -> dict[str, tuple[int, ...]]:
        """Each observation array's shape per sample, as this model reads it."""
        return {"agents": (self.n_agents, self.agent_features), "lanes": (self.n_lanes, self.lane_points, 2),
                "lane_attrs": (self.n_lanes, self.lane_features), "ego": (self.ego_features,),
                "command": (self.commands,)}

    def check_observation(self, shapes: dict[str, tuple]) -> None:
        """Refuse observation shapes that this model was not built for, naming the field."""
        for k, shape in self.observation_shapes().items():
            got = tuple(shapes.get(k, ()))
            if got != shape:
                raise ConfigError(f"observation {k!r} has shape {got}, the model expects {shape}")


@dataclass(frozen=True)
class FollowerConfig:
    """Gains of the trajectory follower (TCP/Transfuser-style, tuned on highway-env)."""

    speed_kp: NonNegative = 0.25
    speed_ki: NonNegative = 0.05
    speed_kd: NonNegative = 0.1
    angle_kp: NonNegative = 1.0
    angle_ki: NonNegative = 0.0
    angle_kd: NonNegative = 0.2
    lookahead: Positive = 1.0
    """Look-ahead time for the aim point [s] (at least ``min_lookahead`` metres)."""
    min_lookahead: NonNegative = 5.0
    brake_speed: NonNegative = 0.4
    """Brake when the trajectory asks for less than this speed [m/s] ..."""
    brake_ratio: Annotated[float, Range(ge=1)] = 1.15
    """... or when we are this much faster than it asks for."""
    max_throttle: Annotated[float, Range(gt=0, le=1)] = 1.0
    steer_model: Annotated[str, OneOf("bicycle", "lateral")] = "bicycle"
    """How a curvature becomes steer: ``bicycle`` (the wheel angle the env's bicycle model needs,
    through the same angle gain as the bins) or ``lateral`` (v1: ``v²·κ / 8 m/s²``, which
    under-steers below ~6 m/s where the angle gain is capped)."""
    hold_throttle: Share = COAST / THROTTLE_ACC
    """Feed-forward throttle that holds the speed (cancels the coasting deceleration), so the PID
    needs no steady-state error to cruise."""

    brake_model: Annotated[str, OneOf("graded", "binary")] = "binary"
    """``binary`` (v1: brake 1 whenever it brakes) or ``graded``: the brake that reaches the plan's
    speed in ``brake_time`` (coasting first), and for a standing plan the one that stops within
    the plan's distance; full brake only to hold a standstill."""
    brake_time: Positive = 1.0
    """[s] over which a ``graded`` brake closes the gap to the plan's speed."""

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class PolicyConfig:
    """How the model's outputs become a control (every piece switchable, paper Table IV)."""

    mode: Annotated[str, OneOf(*MODES)] = "hybrid"
    """``hybrid`` (ensemble of both branches), ``trajectory`` (PID on the trajectory only) or
    ``control`` (control branch only)."""
    creeping: bool = True
    """Safety creeping: no leader and still for ``creep_after`` s → throttle 0.7 for 1 s."""
    creep_after: Positive = 2.5
    creep_duration: Positive = 1.0
    creep_throttle: Share = 0.7
    creep_leader_resets: bool = True
    """A leader seen while standing restarts the creeping count (the paper's rule). ``false``: only
    moving restarts it, and creeping waits for a step with no leader — a parked or waiting car at
    the edge of the leader corridor (its noisy position flickering in and out) then no longer
    keeps the ego standing for ever."""
    temperature: NonNegative = 0.0
    """0 = top-1 (the default); > 0 samples from the distributions sharpened/flattened by it."""
    top_k: Count = 0
    """With ``temperature > 0``: sample among the ``top_k`` most likely only (0 = all)."""
    leader_distance: Positive = 30.0
    """A valid observed agent within this distance ahead [m] ..."""
    leader_half_width: Positive = 2.0
    """... and this lateral offset [m] is a leader (creeping stays off)."""
    threads: Annotated[int, Range(ge=0, why="must be >= 0 (0 = torch default)")] = 1
    """torch threads for inference (1 per actor: actors run side by side)."""
    ensemble: Annotated[str, OneOf(*ENSEMBLES)] = "mean"
    """How ``hybrid`` joins the branches: ``mean`` (paper Eq. (10): mean throttle and steer, max
    brake), or, when the branches disagree (steer ``ensemble_apart`` or more apart, or one
    braking and the other not), the whole control of one branch — ``prefer-trajectory`` /
    ``prefer-control`` — so the car never drives between two manoeuvres; they agree: Eq. (10)."""
    ensemble_apart: Positive = 0.2
    """Steer units (1 = 8 m/s² lateral) from which the branches disagree."""
    backend: Annotated[str, OneOf(*BACKENDS)] = "eager"
    """Inference engine for the branches: ``eager`` (PyTorch) or ``onnx`` (ONNX Runtime on the
    CPU, the graph re-exported for every weight version; same choices, faster at small batches:
    ``benchmarks/RESULTS.md``)."""
    block: Count = 8
    """Every forward pass runs in blocks of exactly this many observations (the last one padded):
    a matrix kernel's rounding depends on how many rows it gets, so only then does a route's result
    not depend on how many routes share the pass (evaluation is identical for any ``--batch`` and
    ``--workers``). 0 = the rows as they come (rollout actors: faster for one env, and a collection
    is not reproducible anyway)."""
    follower: FollowerConfig = field(default_factory=FollowerConfig)

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class NoiseConfig:
    """DART-style recovery data: on a share of the demonstration routes the *executed* action is
    perturbed in bursts, while every sample keeps the expert's label at the state it reached — so
    the demos show how to come back from off-centre, too-fast and too-slow states."""

    share: Share = 0.0
    """Share of demo routes driven with perturbations (chosen per route, from its seed; 0 = none)."""
    rate: NonNegative = 0.25
    """Bursts per second of driving (a burst starts with probability ``rate·dt`` per step)."""
    duration: NonNegative = 1.0
    """Length of a burst [s]."""
    steer: NonNegative = 0.15
    """Largest steer offset of a burst (steer units, 1 = 8 m/s² lateral), drawn uniformly ±."""
    accel: NonNegative = 1.5
    """Largest acceleration offset of a burst [m/s²], drawn uniformly ±."""

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class DemoConfig:
    """Expert demonstrations recorded before pre-training."""

    samples: AtLeastOne = 20000
    """Stop once the demo directory holds this many samples."""
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    scene: bool = True
    """Record a Foxglove scene with every demo sample (about 1.5× the file size), so the demos open
    and play in Foxglove."""

    def __post_init__(self) -> None:
        validate(self)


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


@dataclass(frozen=True)
class ExpertConfig:
    """Tuning of the expert."""

    risk_horizon: Positive = 2.0
    """Horizon of ``collision_risk`` (the takeover trigger) [s]."""
    plan_horizon: Positive = 3.0
    """Horizon of the expert's own forecast check [s]."""
    a_max: Positive = 2.0
    """IDM maximum acceleration [m/s²]."""
    b_comfort: Positive = 3.0
    """IDM comfortable deceleration [m/s²]."""
    time_gap: Positive = 1.3
    """IDM time headway [s]."""
    min_gap: Positive = 3.0
    """IDM jam distance, bumper to bumper [m]."""
    turn_lat_acc: Positive = 2.5
    """Lateral acceleration allowed in junction curves [m/s²]."""
    zone_decel: Positive = 1.5
    """Deceleration used to reach a lower speed limit at its start [m/s²]."""
    yield_window: Positive = 1.5
    """Give way when another vehicle would be where the ego will be within ± this [s]."""
    yield_distance: Positive = 45.0
    """Start checking a junction's conflicts this far before its entry [m]."""

    def __post_init__(self) -> None:
        validate(self)
