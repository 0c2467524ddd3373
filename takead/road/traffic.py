"""Traffic participants and regulations that highway-env does not have.

highway-env has lanes with speed limits and priority yielding (``RegulatedRoad``) but no traffic
lights, stop lines or scripted events. This module adds them on top of highway-env's own classes:

* :class:`StopLine` — a line across one lane, either a traffic light with a fixed cycle or a stop
  sign. Regulations live on the road (:class:`ScenarioRoad`) so that every vehicle can see them.
* :class:`NPCVehicle` — highway-env's IDM/MOBIL vehicle that also stops at red lights and stop
  lines, and can be scripted (forced acceleration for a hard brake, a target lane for a cut-in).
* :class:`EmergencyVehicle` — a fast NPC that must be let through.
* :class:`CrossingAgent` — a small agent walking across the road (an "obstacle appearing").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.road.regulation import RegulatedRoad
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

LaneIndex = tuple[str, str, int]

GREEN, YELLOW, RED, STOP = "green", "yellow", "red", "stop"
REGULATION_STATES = ("none", GREEN, YELLOW, RED, STOP)


@dataclass(frozen=True)
class StopLine:
    """A stop line at longitudinal position ``s`` of lane ``lane_index``.

    ``kind`` is ``"light"`` (a traffic light cycling green → yellow → red with the given durations,
    shifted by ``offset`` seconds) or ``"stop"`` (a stop sign: every vehicle must come to a full
    stop before crossing).
    """

    lane_index: LaneIndex
    s: float
    kind: str = "light"
    green: float = 8.0
    yellow: float = 2.0
    red: float = 8.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("light", "stop"):
            raise ValueError(f"StopLine.kind must be 'light' or 'stop', got {self.kind!r}")

    @property
    def cycle(self) -> float:
        return self.green + self.yellow + self.red

    def state(self, t: float) -> str:
        """The regulation state at time ``t``: green, yellow, red, or stop (for a stop sign)."""
        if self.kind == "stop":
            return STOP
        phase = (t + self.offset) % self.cycle
        if phase < self.green:
            return GREEN
        if phase < self.green + self.yellow:
            return YELLOW
        return RED


class ScenarioRoad(RegulatedRoad):
    """A highway-env road that also knows the time, its stop lines and its speed zones.

    ``yielding=True`` keeps highway-env's priority yielding at junctions (``RegulatedRoad``);
    on plain roads it is off, since it costs an O(N²) trajectory check twice a second.
    """

    def __init__(self, network, np_random=None, yielding: bool = False, record_history=False):
        super().__init__(network=network, np_random=np_random, record_history=record_history)
        self.yielding = yielding
        self.time = 0.0
        self.stop_lines: list[StopLine] = []

    def step(self, dt: float) -> None:
        self.time += dt
        if self.yielding:
            super().step(dt)
        else:
            self.steps += 1
            super(RegulatedRoad, self).step(dt)

    def stop_lines_on(self, lane_index: LaneIndex) -> list[StopLine]:
        return [line for line in self.stop_lines if line.lane_index == lane_index]


def idm_stop_acceleration(vehicle: IDMVehicle, distance: float) -> float:
    """IDM acceleration of ``vehicle`` towards a standstill point ``distance`` metres ahead."""
    speed = max(vehicle.speed, 0.0)
    target = max(getattr(vehicle, "target_speed", speed), 1.0)
    ab = -vehicle.COMFORT_ACC_MAX * vehicle.COMFORT_ACC_MIN
    gap = 1.0 + speed * 1.0 + speed * speed / (2 * np.sqrt(ab))
    free = 1 - (speed / target) ** vehicle.DELTA
    return vehicle.COMFORT_ACC_MAX * (free - (gap / max(distance, 0.1)) ** 2)


class NPCVehicle(IDMVehicle):
    """highway-env's IDM/MOBIL vehicle that obeys stop lines and can be scripted.

    ``forced_acceleration``, when set, overrides the longitudinal command (a hard brake);
    a cut-in is scripted by setting ``target_lane_index`` (highway-env's lateral controller does
    the rest). Behaviour constants are per instance: nothing here changes class attributes.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.forced_acceleration: float | None = None
        self.stopped_at: set[StopLine] = set()

    def act(self, action=None) -> None:
        if self.crashed:
            return
        super().act(action)
        acc = float(self.action["acceleration"])
        road = self.road
        if isinstance(road, ScenarioRoad) and road.stop_lines:
            for line in road.stop_lines_on(self.lane_index):
                distance = line.s - self.lane.local_coordinates(self.position)[0] - self.LENGTH / 2
                if distance < -0.5 or distance > 80:
                    continue
                if self._must_stop(line, road.time, distance):
                    acc = min(acc, idm_stop_acceleration(self, distance))
        if self.forced_acceleration is not None:  # scripted, but never driving backwards
            acc = max(self.forced_acceleration, -max(self.speed, 0.0) / 0.1)
        self.action["acceleration"] = float(np.clip(acc, -self.ACC_MAX, self.ACC_MAX))

    def _must_stop(self, line: StopLine, t: float, distance: float) -> bool:
        state = line.state(t)
        if state == GREEN:
            return False
        if state == YELLOW:  # stop only where a comfortable stop is still possible
            return distance > self.speed**2 / (2 * 3.0)
        if state == RED:
            return True
        if line in self.stopped_at:
            return False
        if self.speed < 0.3 and distance < 4.0:
            self.stopped_at.add(line)
            return False
        return True


class EmergencyVehicle(NPCVehicle):
    """A fast vehicle with a siren: it keeps its lane, may exceed the speed limit, and expects to
    be let through."""

    is_emergency = True

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.enable_lane_change = False
        self.color = (220, 40, 40)

    def acceleration(self, ego_vehicle, front_vehicle=None, rear_vehicle=None) -> float:
        lane = getattr(ego_vehicle, "lane", None)
        if ego_vehicle is not self or lane is None or lane.speed_limit is None:
            return super().acceleration(ego_vehicle, front_vehicle, rear_vehicle)
        limit = lane.speed_limit  # IDM caps the target speed at the lane's limit: lift it for the siren
        lane.speed_limit = max(limit, self.target_speed)
        try:
            return super().acceleration(ego_vehicle, front_vehicle, rear_vehicle)
        finally:
            lane.speed_limit = limit


class CrossingAgent(Vehicle):
    """A small agent (pedestrian, cyclist) that waits, then walks straight across the road.

    ``start()`` makes it walk at ``walk_speed`` along its heading; it stops again after
    ``walk_distance`` metres.
    """

    LENGTH = 1.0
    WIDTH = 1.0

    def __init__(self, road, position, heading, walk_speed: float, walk_distance: float):
        super().__init__(road, position, heading, speed=0.0)
        self.walk_speed = walk_speed
        self.walk_distance = walk_distance
        self.origin = np.array(position, dtype=float)
        self.walking = False
        self.color = (240, 150, 30)

    def start(self) -> None:
        self.walking = True

    def act(self, action=None) -> None:
        done = np.linalg.norm(self.position - self.origin) >= self.walk_distance
        target = self.walk_speed if self.walking and not done else 0.0
        self.action = {"steering": 0.0, "acceleration": float(np.clip((target - self.speed) / 0.2, -5, 5))}
