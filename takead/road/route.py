"""Routes: the road a driver must follow, its navigation commands and its completion.

A route is a list of :class:`Leg` (one road edge of highway-env's network each, optionally with
the lanes the driver must be in at the end of that edge, and a junction command). A
:class:`RouteTracker` follows the ego along it step by step: progress in metres (route
completion), route deviation, and the navigation command a driver would be given now.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Navigation commands, in the order of the policy's one-hot.
COMMANDS = ("LaneFollow", "ChangeLaneLeft", "ChangeLaneRight", "Left", "Right", "Straight", "Void")
LANE_FOLLOW, CHANGE_LEFT, CHANGE_RIGHT, LEFT, RIGHT, STRAIGHT, VOID = range(7)

JUNCTION_LOOKAHEAD = 40.0  # [m] a junction command is announced this far ahead
DEVIATION_DISTANCE = 8.0  # [m] lateral distance from every lane of the route that ends the route


@dataclass(frozen=True)
class Leg:
    """One edge ``(from, to)`` of the route.

    ``lanes``: lane ids the driver must be in at the end of this edge (``None``: any lane).
    ``command``: ``LEFT``/``RIGHT``/``STRAIGHT`` when this edge is a junction manoeuvre.
    """

    edge: tuple[str, str]
    lanes: tuple[int, ...] | None = None
    command: int = LANE_FOLLOW


class Route:
    """A fixed route over a highway-env road network, from ``start_s`` on the first leg to
    ``end_s`` on the last one."""

    def __init__(self, network, legs: list[Leg], start_s: float, end_s: float | None = None):
        if not legs:
            raise ValueError("a route needs at least one leg")
        self.network = network
        self.legs = list(legs)
        for leg in self.legs:
            if leg.edge[0] not in network.graph or leg.edge[1] not in network.graph[leg.edge[0]]:
                raise ValueError(f"route leg {leg.edge} is not an edge of the road network")
        self.lengths = np.array([self._lane(i, 0).length for i in range(len(self.legs))])
        self.start_s = float(start_s)
        self.end_s = float(self.lengths[-1] if end_s is None else end_s)
        self.cumulative = np.concatenate([[0.0], np.cumsum(self.lengths)[:-1]])
        self.length = float(self.cumulative[-1] + self.end_s - self.start_s)
        if self.length <= 0:
            raise ValueError(f"route length must be positive, got {self.length:.1f} m")
        self.edges = {leg.edge for leg in self.legs}

    def _lane(self, leg: int, lane_id: int):
        lanes = self.network.graph[self.legs[leg].edge[0]][self.legs[leg].edge[1]]
        return lanes[min(lane_id, len(lanes) - 1)]

    def n_lanes(self, leg: int) -> int:
        edge = self.legs[leg].edge
        return len(self.network.graph[edge[0]][edge[1]])

    def locate(self, leg: int, position: np.ndarray) -> tuple[int, float, float]:
        """The lane of leg ``leg`` nearest to ``position``: (lane id, s, lateral offset)."""
        best = (0, 0.0, np.inf)
        for lane_id in range(self.n_lanes(leg)):
            s, r = self._lane(leg, lane_id).local_coordinates(position)
            if abs(r) < abs(best[2]):
                best = (lane_id, float(s), float(r))
        return best

    def lane_indices(self) -> list[tuple[str, str, int | None]]:
        """The route as highway-env lane indices (for ``ControlledVehicle.route``)."""
        out = []
        for leg in self.legs:
            out.append((*leg.edge, leg.lanes[0] if leg.lanes else None))
        return out

    def commands(self, start_lane: int) -> list[str]:
        """The command sequence a driver starting in lane ``start_lane`` needs to complete it."""
        seq, lane = [COMMANDS[LANE_FOLLOW]], start_lane
        for leg in self.legs:
            if leg.lanes and lane not in leg.lanes:
                target = min(leg.lanes, key=lambda lane_id: abs(lane_id - lane))
                step = CHANGE_RIGHT if target > lane else CHANGE_LEFT
                seq += [COMMANDS[step]] * abs(target - lane)
                lane = target
            if leg.command != LANE_FOLLOW:
                seq.append(COMMANDS[leg.command])
                seq.append(COMMANDS[LANE_FOLLOW])
        out = [seq[0]]
        for c in seq[1:]:
            if c != out[-1] or c != COMMANDS[LANE_FOLLOW]:
                out.append(c)
        return out


class RouteTracker:
    """Follows the ego along a :class:`Route`: progress, deviation and the current command."""

    def __init__(self, route: Route):
        self.route = route
        self.leg = 0
        self.lane_id, self.s, self.lateral = 0, route.start_s, 0.0
        self.progress = 0.0

    def update(self, position: np.ndarray) -> None:
        route = self.route
        lane_id, s, r = route.locate(self.leg, position)
        # Move on to the next leg once past the end of this one and on the next edge.
        while self.leg + 1 < len(route.legs) and s > route.lengths[self.leg] - 1.0:
            n_id, n_s, n_r = route.locate(self.leg + 1, position)
            if n_s < -2.0 or abs(n_r) > abs(r) + 1.0:
                break
            self.leg += 1
            lane_id, s, r = n_id, n_s, n_r
        self.lane_id, self.s, self.lateral = lane_id, s, r
        end = route.end_s if self.leg == len(route.legs) - 1 else route.lengths[self.leg]
        here = route.cumulative[self.leg] + float(np.clip(s, 0.0, end)) - route.start_s
        self.progress = max(self.progress, float(np.clip(here, 0.0, route.length)))

    @property
    def completion(self) -> float:
        """Route completion in percent."""
        return 100.0 * self.progress / self.route.length

    @property
    def done(self) -> bool:
        return self.progress >= self.route.length - 0.5

    @property
    def deviated(self) -> bool:
        return abs(self.lateral) > DEVIATION_DISTANCE

    def command(self) -> int:
        """The navigation command for the ego now (index into :data:`COMMANDS`)."""
        route = self.route
        leg = route.legs[self.leg]
        if leg.lanes and self.lane_id not in leg.lanes:
            return CHANGE_RIGHT if min(leg.lanes) > self.lane_id else CHANGE_LEFT
        if leg.command != LANE_FOLLOW:
            return leg.command
        ahead = route.lengths[self.leg] - self.s
        for k in range(self.leg + 1, len(route.legs)):
            if ahead > JUNCTION_LOOKAHEAD:
                break
            nxt = route.legs[k]
            if nxt.command != LANE_FOLLOW:
                return nxt.command
            ahead += route.lengths[k]
        return LANE_FOLLOW
