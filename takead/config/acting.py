"""Configs of what acts in the simulator: perception, the takeover triggers, rollouts, the demonstrations and
their noise, the privileged expert."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

from takead.config.fields import SEED_BASE, AtLeastOne, NonNegative, Positive, Share
from takead.validation import Check, Range, validate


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
    stop_hold: bool = False
    """Not the paper's (off by default): a stop-sign takeover lasts until the expert has come to a full
    stop (below ``stall_speed``) and moved off again, at most ``stop_hold_max`` seconds: the segment
    holds the whole stop the policy rolled through, not only its first ``duration`` seconds of braking."""
    stop_hold_max: Positive = 8.0
    """The longest a held stop-sign takeover lasts [s]."""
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
