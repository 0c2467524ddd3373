"""Configuration: frozen dataclasses with docstring help, validated on construction.

Every field can be overridden from a dict (YAML preset, CLI ``--set key=value``); unknown keys
and out-of-range values raise :class:`ConfigError` naming the field.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any, TypeVar

from takead.errors import InputError


class ConfigError(InputError):
    """A configuration value is missing, unknown or out of range."""


T = TypeVar("T")


def from_dict(cls: type[T], data: dict[str, Any] | None, where: str = "") -> T:
    """Build the frozen dataclass ``cls`` from ``data``, refusing unknown keys by name."""
    data = dict(data or {})
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(
            f"{where or cls.__name__}: unknown key(s) {unknown}; known keys: {sorted(known)}"
        )
    kwargs = {}
    for name, value in data.items():
        f = known[name]
        default = f.default
        if default is dataclasses.MISSING:
            default = f.default_factory() if f.default_factory is not dataclasses.MISSING else None
        if dataclasses.is_dataclass(default) and isinstance(value, dict):
            value = from_dict(type(default), value, f"{where or cls.__name__}.{name}")
        elif isinstance(default, tuple) and isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where or cls.__name__}: {exc}") from None


def parse_overrides(items: list[str], what: str = "--set") -> dict:
    """``["a.b=1", "c=x"]`` → ``{"a": {"b": 1}, "c": "x"}``; values parsed as YAML (``1e-5`` a number)."""
    import yaml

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
        parsed = yaml.safe_load(value)
        if isinstance(parsed, str):  # YAML 1.1 reads 1e-5 as a string; a number is meant
            try:
                parsed = float(parsed) if any(c in parsed for c in ".eE") else int(parsed)
            except ValueError:
                pass
        node[leaf] = parsed
    return out


def check_field(cond: bool, cls: str, name: str, value: Any, why: str) -> None:
    if not cond:
        raise ConfigError(f"{cls}.{name} = {value!r}: {why}")


@dataclass(frozen=True)
class ObservationConfig:
    """What the policy sees: an imperfect, range-limited, vectorised view in the ego frame.

    The ego frame has x forward and y to the right (highway-env's convention: positive
    steering turns right). This is fixed by the benchmark: every reported number uses the
    defaults below.
    """

    max_agents: int = 16
    """N_a: agent slots, nearest first."""
    max_lanes: int = 12
    """N_m: lane centreline polylines, nearest first."""
    lane_points: int = 10
    """P: points per polyline, resampled uniformly over the part inside the box."""
    front: float = 40.0
    """Box extent ahead of the ego [m] (60 m × 30 m box: 40 ahead, 20 behind, 15 each side)."""
    back: float = 20.0
    """Box extent behind the ego [m]."""
    side: float = 15.0
    """Box half-width [m]."""
    pos_noise: float = 0.2
    """Std of agent position noise [m] at the ego, growing by ``pos_noise_per_m`` per metre."""
    pos_noise_per_m: float = 0.01
    """Extra position noise std per metre of distance."""
    vel_noise: float = 0.3
    """Std of agent velocity noise [m/s]."""
    heading_noise: float = 0.03
    """Std of agent heading noise [rad]."""
    dropout: float = 0.05
    """Probability that a visible agent is missed in a step."""
    occlusion: bool = True
    """Drop agents hidden behind a nearer agent (angular shadow)."""
    lane_spacing: float = 2.0
    """Spacing of the cached lane samples [m]."""

    def __post_init__(self) -> None:
        n = type(self).__name__
        for name in ("max_agents", "max_lanes", "lane_points"):
            v = getattr(self, name)
            check_field(isinstance(v, int) and v >= 1, n, name, v, "must be an integer >= 1")
        check_field(self.lane_points >= 2, n, "lane_points", self.lane_points, "must be >= 2")
        for name in ("front", "back", "side", "lane_spacing"):
            v = getattr(self, name)
            check_field(isinstance(v, (int, float)) and math.isfinite(v) and v > 0, n, name, v, "must be > 0")
        for name in ("pos_noise", "pos_noise_per_m", "vel_noise", "heading_noise"):
            v = getattr(self, name)
            check_field(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0, n, name, v, "must be >= 0")
        check_field(0 <= self.dropout < 1, n, "dropout", self.dropout, "must be in [0, 1)")


@dataclass(frozen=True)
class TakeoverConfig:
    """When the expert takes over and for how long."""

    duration: float = 2.0
    """Takeover length [s], fixed."""
    steer_threshold: float = 0.2
    """Trigger when ``abs(steer_policy − steer_expert)`` exceeds this (normalised steer)."""
    risk_trigger: bool = True
    """Trigger when the expert forecasts that the policy's plan collides."""
    steer_trigger: bool = True
    """Trigger on the steering difference."""
    stuck_speed: float = 0.1
    """A segment where the ego stays below this speed [m/s] throughout ..."""
    stuck_allowed: bool = True
    """... is kept when the expert meant to stand (a red light, a queue); False discards it."""
    stall_trigger: bool = False
    """Not one of the paper's triggers (off by default): trigger when the ego has stood still (below
    ``stall_speed``) for ``stall_after`` seconds while the expert would drive off (throttle, no brake) —
    the imitation policy's inertia, which neither the collision nor the steering trigger sees."""
    stall_speed: float = 0.5
    """Speed [m/s] below which the ego counts as standing still, for the stall trigger."""
    stall_after: float = 1.0
    """Seconds standing still before the stall trigger may fire."""

    def __post_init__(self) -> None:
        n = type(self).__name__
        check_field(math.isfinite(self.duration) and self.duration > 0, n, "duration", self.duration, "must be > 0")
        check_field(math.isfinite(self.steer_threshold) and self.steer_threshold >= 0, n, "steer_threshold",
               self.steer_threshold, "must be >= 0")
        for k in ("stall_speed", "stall_after"):
            v = getattr(self, k)
            check_field(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0, n, k, v, "must be >= 0")
        for k in ("risk_trigger", "steer_trigger", "stuck_allowed", "stall_trigger"):
            check_field(isinstance(getattr(self, k), bool), n, k, getattr(self, k), "must be true or false")


@dataclass(frozen=True)
class RolloutConfig:
    """What each rollout actor runs."""

    envs: int = 1
    """Envs per actor (one batched policy forward per step across them)."""
    seed_base: int = 500_000
    """Takeover routes are training seeds from here (demos use seeds from 0), ``round_stride`` apart per round."""
    round_stride: int = 50_000
    chunk_steps: int = 100
    """Env steps per ``run`` call: one Ray call per chunk, never per step."""
    max_inflight: int = 4
    """Segments sent to the store and not yet acknowledged before the actor waits (back-pressure)."""
    slots: int = 256
    """The most rollout actors one round may start (scale-ups and replacements included); routes are
    disjoint between slots."""
    num_cpus: float = 1.0
    """CPUs each rollout actor reserves."""
    resource: str = ""
    """A custom resource each actor also asks one unit of (e.g. ``rollout``, declared by the cluster's
    rollout node type), so that rollout actors land on rollout nodes only; empty: CPUs only."""

    def __post_init__(self) -> None:
        n = type(self).__name__
        check_field(isinstance(self.num_cpus, (int, float)) and self.num_cpus > 0, n, "num_cpus", self.num_cpus, "must be > 0")
        check_field(isinstance(self.resource, str) and self.resource not in ("CPU", "GPU", "memory"), n, "resource",
               self.resource, "must be a custom resource name (CPUs are num_cpus)")
        for k in ("envs", "chunk_steps", "max_inflight", "round_stride", "slots"):
            check_field(isinstance(getattr(self, k), int) and getattr(self, k) >= 1, n, k, getattr(self, k), "must be >= 1")
        check_field(isinstance(self.seed_base, int) and 0 <= self.seed_base < 1_000_000, n, "seed_base", self.seed_base,
               "must be a training seed (0 <= seed < 1,000,000)")


@dataclass(frozen=True)
class LearnerConfig:
    """Post-optimisation per round (paper defaults; the presets tune them)."""

    dagger: bool = True
    simpo: bool = True
    trajectory: bool = True
    """Post-optimise the trajectory branch."""
    control: bool = True
    """Post-optimise the control branch."""
    dagger_epochs: int = 1
    dagger_lr: float = 5e-5
    takeover_weight: float = 1.0
    """DAgger loss weight of a takeover sample relative to a demo sample (1 = the paper's plain
    union of the data)."""
    simpo_epochs: int = 10
    simpo_lr: float = 1e-6
    beta: float = 0.1
    gamma: float = 0.1
    lr_schedule: str = "cosine"
    """Within each stage: ``cosine`` anneals from ``dagger_lr`` / ``simpo_lr`` to 0 (the paper's
    "initial learning rates", read as its pre-training's cosine annealing); ``constant`` keeps them."""
    batch_size: int = 64
    target_temperature: float = 1.0
    weight_decay: float = 0.0
    grad_clip: float = 1.0
    device: str = "auto"
    seed: int = 0

    def __post_init__(self) -> None:
        n = type(self).__name__
        for k in ("dagger", "simpo", "trajectory", "control"):
            check_field(isinstance(getattr(self, k), bool), n, k, getattr(self, k), "must be true or false")
        check_field(self.trajectory or self.control, n, "control", self.control, "at least one branch must be trained")
        check_field(self.lr_schedule in ("cosine", "constant"), n, "lr_schedule", self.lr_schedule, "must be cosine or constant")
        for k in ("dagger_epochs", "simpo_epochs", "batch_size"):
            check_field(isinstance(getattr(self, k), int) and getattr(self, k) >= 0, n, k, getattr(self, k), "must be >= 0")
        for k in ("dagger_lr", "simpo_lr", "beta", "target_temperature", "takeover_weight"):
            v = getattr(self, k)
            check_field(isinstance(v, (int, float)) and math.isfinite(v) and v > 0, n, k, v, "must be > 0")
        for k in ("gamma", "weight_decay", "grad_clip"):
            v = getattr(self, k)
            check_field(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0, n, k, v, "must be >= 0")


@dataclass(frozen=True)
class RunConfig:
    """The round loop of ``takead run``."""

    rounds: int = 4
    """Post-optimisation rounds (the paper's gains saturate after 4)."""
    samples: int = 2000
    """Takeover samples to store per round."""
    actors: int = 2
    """Rollout actors."""
    eval_routes: int = 0
    """Test routes evaluated after every round (0 = the whole test split)."""
    eval_workers: int = 2

    def __post_init__(self) -> None:
        n = type(self).__name__
        for k in ("rounds", "samples", "actors", "eval_workers"):
            check_field(isinstance(getattr(self, k), int) and getattr(self, k) >= 1, n, k, getattr(self, k), "must be >= 1")
        check_field(isinstance(self.eval_routes, int) and self.eval_routes >= 0, n, "eval_routes", self.eval_routes,
                    "must be >= 0")
