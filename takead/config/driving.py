"""Configs of the driving policy: the model's sizes, the trajectory follower, how the policy drives."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Annotated

from takead.config.fields import AtLeastOne, Count, NonNegative, Positive, Share, check_field
from takead.control import COAST, THROTTLE_ACC
from takead.validation import ConfigError, OneOf, Range, validate

MODES = ("hybrid", "trajectory", "control")
ENSEMBLES = ("mean", "prefer-trajectory", "prefer-control")
BACKENDS = ("eager", "onnx")
INPUT_FIELDS = ("n_agents", "agent_features", "n_lanes", "lane_points", "lane_features", "ego_features", "commands")
"""The model's input sizes: read from the observation (:meth:`ModelConfig.with_inputs`), not set by a preset."""


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the model. The input sizes (:data:`INPUT_FIELDS`) are not a preset's: pre-training
    reads them from the demonstrations' observation (:meth:`with_inputs`), so the observation config
    is their one source; the checkpoint records them with the rest."""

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
    """Agent slots (the observation's ``max_agents``)."""
    agent_features: AtLeastOne = 10
    n_lanes: AtLeastOne = 12
    """Lane polylines (the observation's ``max_lanes``)."""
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

    def with_inputs(self, shapes: dict[str, tuple]) -> ModelConfig:
        """This config sized for observations of ``shapes`` (each array's shape per sample: the
        demonstrations'), naming an array that is missing or has the wrong rank."""
        ranks = {"agents": 2, "lanes": 3, "lane_attrs": 2, "ego": 1, "command": 1}
        for k, rank in ranks.items():
            if len(tuple(shapes.get(k, ()))) != rank:
                raise ConfigError(f"observation {k!r} has shape {tuple(shapes.get(k, ()))}, the model reads "
                                  f"one of rank {rank}")
        (n_agents, agent_features), (n_lanes, lane_points, _) = shapes["agents"], shapes["lanes"]
        return replace(self, n_agents=n_agents, agent_features=agent_features, n_lanes=n_lanes,
                       lane_points=lane_points, lane_features=shapes["lane_attrs"][1], ego_features=shapes["ego"][0],
                       commands=shapes["command"][0])


ModelConfig.DERIVED = INPUT_FIELDS  # not a preset's fields: ``takead config show`` leaves them out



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
