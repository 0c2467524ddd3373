"""Driving controls (throttle, brake, steer), their bins, and the map to highway-env's action.

The policy and the expert both speak CARLA-style controls; the env takes a normalised
``[acceleration, steering]`` in ``[-1, 1]²`` (±5 m/s², ±π/4 rad). The map between them:

* longitudinal: ``acc = THROTTLE_ACC·throttle − COAST`` without brake (throttle 0 coasts at
  −1 m/s²), ``acc = −COAST − (BRAKE_DECEL − COAST)·brake`` with brake (brake 1 = −5 m/s²);
* lateral: ``steer`` is a lateral-acceleration command in units of ``LAT_ACC_UNIT`` (8 m/s²),
  turned into a wheel angle through the kinematic bicycle model
  (``a_lat ≈ v²·δ/L``) and capped at ±π/4. So Think2Drive's steer bins mean the same manoeuvre
  at every speed: 0.1 is a gentle lane-keeping correction (0.8 m/s²) on a highway and a wide
  curve in town, 0.5 a junction turn at low speed.

Bins: throttle {0, .3, .5, .7, 1}, brake {0, 1}, steer Think2Drive's
{±.5, ±.3, ±.2, ±.1, 0}.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

THROTTLE_BINS = np.array([0.0, 0.3, 0.5, 0.7, 1.0])
BRAKE_BINS = np.array([0.0, 1.0])
STEER_BINS = np.array([-0.5, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.5])
N_THROTTLE, N_BRAKE, N_STEER = len(THROTTLE_BINS), len(BRAKE_BINS), len(STEER_BINS)

PLAN_DT = 0.5  # a plan is PLAN_POINTS ego-frame points PLAN_DT apart (the expert's plans, the vocabulary's)
PLAN_POINTS = 6

ACC_RANGE = 5.0  # env acceleration for action 1 [m/s²]
STEER_RANGE = np.pi / 4  # env steering for action 1 [rad]
THROTTLE_ACC = 4.0  # [m/s²] per unit throttle
COAST = 1.0  # deceleration with neither throttle nor brake [m/s²]
BRAKE_DECEL = 5.0  # full brake [m/s²]
LAT_ACC_UNIT = 8.0  # lateral acceleration of steer = 1 [m/s²]
WHEELBASE = 5.0  # highway-env's bicycle model: yaw rate = v·sin(β)/(L/2), tan β = tan(δ)/2
MIN_SPEED = 2.0  # below this the steer → angle gain stops growing [m/s]


@dataclass(frozen=True)
class Control:
    throttle: float
    brake: float
    steer: float


def angle_gain(speed: float) -> float:
    """Wheel angle [rad] per unit steer at this speed."""
    v = max(abs(speed), MIN_SPEED)
    return min(STEER_RANGE, WHEELBASE * LAT_ACC_UNIT / (v * v))


def steer_for_curvature(curvature: float, speed: float) -> float:
    """The steer (unclipped) whose wheel angle drives a path of this curvature [1/m] at this speed.

    highway-env's bicycle model: yaw rate = v·sin β / (L/2), tan β = tan δ / 2, so a path of
    curvature κ needs sin β = κ·L/2 and δ = atan(2·tan β); the steer is δ over :func:`angle_gain`,
    which is capped at π/4 per unit steer below ~6.3 m/s (where ``v²·κ / LAT_ACC_UNIT`` under-steers)."""
    beta = float(np.arcsin(np.clip(curvature * WHEELBASE / 2, -1.0, 1.0)))
    return float(np.arctan(2 * np.tan(beta))) / angle_gain(speed)


def acceleration_of(throttle: float, brake: float) -> float:
    if brake > 0:
        return -COAST - (BRAKE_DECEL - COAST) * float(np.clip(brake, 0, 1))
    return THROTTLE_ACC * float(np.clip(throttle, 0, 1)) - COAST


def normalised_action(acceleration: float, angle: float) -> np.ndarray:
    """highway-env's ContinuousAction for an acceleration [m/s²] and a wheel angle [rad]."""
    return np.clip(np.array([acceleration / ACC_RANGE, angle / STEER_RANGE]), -1.0, 1.0)


def to_action(control: Control, speed: float) -> np.ndarray:
    """The env action for a control at the ego's speed."""
    acc = acceleration_of(control.throttle, control.brake)
    return normalised_action(acc, float(np.clip(control.steer, -1, 1)) * angle_gain(speed))


def from_physical(acceleration: float, angle: float, speed: float) -> Control:
    """The continuous control that produces this acceleration [m/s²] and wheel angle [rad]."""
    if acceleration >= -COAST:
        throttle, brake = (acceleration + COAST) / THROTTLE_ACC, 0.0
    else:
        throttle, brake = 0.0, (-acceleration - COAST) / (BRAKE_DECEL - COAST)
    steer = angle / angle_gain(speed)
    return Control(float(np.clip(throttle, 0, 1)), float(np.clip(brake, 0, 1)), float(np.clip(steer, -1, 1)))


def to_bins(control: Control) -> tuple[int, int, int]:
    """Nearest bins: (throttle index, brake index, steer index). Braking harder than the midpoint
    between coasting and full braking is a brake; throttle is then 0."""
    brake = int(control.brake >= 0.5)
    throttle = 0 if brake else int(np.argmin(np.abs(THROTTLE_BINS - control.throttle)))
    steer = int(np.argmin(np.abs(STEER_BINS - control.steer)))
    return throttle, brake, steer


def from_bins(bins: tuple[int, int, int]) -> Control:
    t, b, s = bins
    return Control(float(THROTTLE_BINS[t]), float(BRAKE_BINS[b]), float(STEER_BINS[s]))
