"""From the policy's outputs to one control: PID on the top-1 trajectory, the paper's ensemble,
safety creeping (paper §III-A and §III-C).

* :class:`TrajectoryFollower` turns a planned trajectory (ego frame, x forward, y right,
  waypoints ``dt`` apart) into ``(throttle, brake, steer)``: a PID on the speed the first waypoints
  ask for, and pure pursuit (with a PID on the angle error) to a look-ahead waypoint, the curvature
  turned into the steer whose wheel angle drives that curvature (:func:`takead.control.steer_for_curvature`).
* :func:`ensemble`: throttle and steer = mean of the two branches, brake = max (Eq. (10)), or one
  branch's whole control when they disagree (``policy.ensemble``).
* :class:`Creeper`: with no leading vehicle and the ego still for 2.5 s, throttle 0.7 for 1 s.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from takead.config import FollowerConfig
from takead.control import BRAKE_DECEL, COAST, LAT_ACC_UNIT, Control, steer_for_curvature


class PID:
    def __init__(self, kp: float, ki: float, kd: float, window: int = 10):
        self.kp, self.ki, self.kd = kp, ki, kd
        self.errors: deque[float] = deque([0.0] * window, maxlen=window)

    def step(self, error: float) -> float:
        self.errors.append(error)
        integral = float(np.mean(self.errors))
        derivative = self.errors[-1] - self.errors[-2]
        return self.kp * error + self.ki * integral + self.kd * derivative




class TrajectoryFollower:
    def __init__(self, dt: float = 0.5, cfg: FollowerConfig | None = None):
        self.dt, self.cfg = dt, cfg or FollowerConfig()
        self.speed_pid = PID(self.cfg.speed_kp, self.cfg.speed_ki, self.cfg.speed_kd)
        self.angle_pid = PID(self.cfg.angle_kp, self.cfg.angle_ki, self.cfg.angle_kd)

    def reset(self) -> None:
        self.__init__(self.dt, self.cfg)

    def control(self, trajectory: np.ndarray, speed: float) -> Control:
        cfg = self.cfg
        pts = np.vstack([[0.0, 0.0], np.asarray(trajectory, dtype=np.float64)])
        desired = float(np.linalg.norm(pts[2] - pts[0]) / (2 * self.dt))  # speed over the first second
        braking = desired < cfg.brake_speed or speed > cfg.brake_ratio * desired + 0.5
        throttle = 0.0 if braking else float(np.clip(cfg.hold_throttle + self.speed_pid.step(desired - speed), 0.0,
                                                            cfg.max_throttle))
        if braking:
            self.speed_pid.step(desired - speed)
        brake = float(braking) if cfg.brake_model == "binary" or not braking else self._graded_brake(pts, desired, speed)
        ahead = max(cfg.min_lookahead, cfg.lookahead * max(speed, desired))
        dist = np.linalg.norm(pts[1:], axis=1)
        k = int(np.argmax(dist >= ahead)) + 1 if np.any(dist >= ahead) else len(pts) - 1
        aim = pts[k]
        alpha = float(np.arctan2(aim[1], aim[0])) if np.linalg.norm(aim) > 0.5 else 0.0
        alpha = self.angle_pid.step(alpha)
        curvature = 2.0 * np.sin(alpha) / max(np.linalg.norm(aim), 1.0)
        if cfg.steer_model == "bicycle":
            steer = float(np.clip(steer_for_curvature(curvature, speed), -1.0, 1.0))
        else:
            steer = float(np.clip(max(speed, 1.0) ** 2 * curvature / LAT_ACC_UNIT, -1.0, 1.0))
        return Control(throttle, brake, steer)

    def _graded_brake(self, pts: np.ndarray, desired: float, speed: float) -> float:
        """The brake that reaches the plan's speed in ``brake_time`` — or, for a standing plan,
        stops within the plan's distance — given that coasting alone decelerates by ``COAST``."""
        cfg = self.cfg
        if desired < cfg.brake_speed:
            if speed < cfg.brake_speed:
                return 1.0  # hold the standstill
            room = max(float(np.linalg.norm(pts[-1])), 0.5)
            decel = speed * speed / (2 * room)
        else:
            decel = (speed - desired) / cfg.brake_time
        return float(np.clip((decel - COAST) / (BRAKE_DECEL - COAST), 0.0, 1.0))


def branches_disagree(ctrl: Control, traj: Control, apart: float = 0.2) -> bool:
    """The two branches ask for different manoeuvres: steer ``apart`` or more apart, or one brakes
    (≥ 0.5) and the other does not."""
    return abs(ctrl.steer - traj.steer) >= apart or (ctrl.brake >= 0.5) != (traj.brake >= 0.5)


def ensemble(ctrl: Control, traj: Control, rule: str = "mean", apart: float = 0.2) -> Control:
    """Join the control branch's and the trajectory branch's controls.

    ``mean`` is the paper's Eq. (10): mean throttle, mean steer, max brake. ``prefer-trajectory`` /
    ``prefer-control``: the same while the branches agree; when they disagree
    (:func:`branches_disagree`), that branch's whole control — never a control between two
    manoeuvres (e.g. half a lane change at the throttle of keeping the lane)."""
    if rule != "mean" and branches_disagree(ctrl, traj, apart):
        return traj if rule == "prefer-trajectory" else ctrl
    return Control((ctrl.throttle + traj.throttle) / 2, max(ctrl.brake, traj.brake), (ctrl.steer + traj.steer) / 2)


class Creeper:
    """Safety creeping: no leader and still for ``after`` s → throttle ``throttle`` for ``duration`` s.

    ``leader_resets=False``: a leader seen while standing does not restart the count (only moving
    does); creeping then starts at the first step past ``after`` with no leader in view.

    Counts whole policy steps of ``dt`` seconds (no floating-point drift)."""

    def __init__(self, dt: float, after: float = 2.5, duration: float = 1.0, throttle: float = 0.7,
                 still_speed: float = 0.1, leader_resets: bool = True):
        self.after_steps = int(np.ceil(after / dt - 1e-9))
        self.creep_steps = max(1, int(round(duration / dt)))
        self.throttle, self.still_speed, self.leader_resets = throttle, still_speed, leader_resets
        self.reset()

    def reset(self) -> None:
        self.still = 0
        self.left = 0

    def __call__(self, control: Control, speed: float, leader_ahead: bool) -> Control:
        if self.left == 0:
            counts = speed < self.still_speed and not (leader_ahead and self.leader_resets)
            self.still = self.still + 1 if counts else 0
            if self.still >= self.after_steps and not leader_ahead:  # still for ``after`` seconds (in whole steps)
                self.still, self.left = 0, self.creep_steps
        if self.left > 0:
            self.left -= 1
            return Control(self.throttle, 0.0, control.steer)
        return control
