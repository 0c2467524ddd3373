"""How often does the expert decide on traffic the policy cannot see?

The policy's observation is a box around the ego (``ObservationConfig``: 80 m ahead, 40 m behind,
15 m to each side; before dropout and occlusion); the expert is privileged. Two of its decisions
look further:

* **passing** on two_way_overtake: the expert passes the obstacle through the oncoming lane only
  when no oncoming vehicle is closer than the pass needs (``Expert._can_pass``: often 150+ m). At
  every go/wait decision (within 30 m of the obstacle, not yet passing), the nearest oncoming
  vehicle ahead: how often the expert waits while the box shows an empty oncoming lane;
* **giving way** at junctions (intersection, stop_sign, roundabout): ``Expert._crossing_busy``
  looks at vehicles within 70 m. At every give-way check, whether the crossing is also busy
  counting only the vehicles inside the box.

The expert drives the val routes and some train routes of each type. Run from the repository
root: ``python results/analysis/hidden_decisions.py`` (a few minutes on one core).
"""

import dataclasses

import numpy as np

from actors.expert import Expert
from takead.config import ObservationConfig
from takead.frame import to_ego
from takead.scenarios import make_env, split_routes

BOX = ObservationConfig()


class RecordingExpert(Expert):
    """The expert, noting its passing and give-way decisions and what the policy's box holds then."""

    def __init__(self):
        super().__init__()
        self.passing_decisions: list[tuple[bool, float]] = []  # (goes, nearest oncoming vehicle ahead [m])
        self.give_way_decisions: list[tuple[bool, bool]] = []  # (busy, busy by what the box holds)

    def _in_box(self, o) -> bool:
        ego = self.env.vehicle
        x, y = to_ego(o.position, ego.position, ego.heading)
        return -BOX.back <= x <= BOX.front and abs(y) <= BOX.side

    def _can_pass(self, leader, dist: float, offset: float) -> bool:
        ok = super()._can_pass(leader, dist, offset)
        if dist <= 30:  # beyond it the expert never passes: not a decision
            ego = self.env.vehicle
            lane = self._path(self.tracker.lane_id)[0]
            s_ego = lane.local_coordinates(ego.position)[0]
            ahead = [s - s_ego for s, r in (lane.local_coordinates(o.position) for o in self.env.road.vehicles
                                            if o is not ego and o is not leader)
                     if abs(r - offset) < 2.5 and s > s_ego - 5]
            self.passing_decisions.append((ok, min(ahead, default=np.inf)))
        return ok

    def _crossing_busy(self, lanes) -> bool:
        busy = super()._crossing_busy(lanes)
        full = self.forecast
        self.forecast = dataclasses.replace(full, objects=[o for o in full.objects if self._in_box(o)])
        try:
            visible = super()._crossing_busy(lanes)
        finally:
            self.forecast = full
        self.give_way_decisions.append((busy, visible))
        return busy


def drive(scenario: str, train_routes: int) -> RecordingExpert:
    """One recording expert over the val routes and ``train_routes`` train routes of ``scenario``."""
    recorder = RecordingExpert()
    for spec in split_routes("val", scenario) + split_routes("train", scenario, n=train_routes):
        env = make_env(spec, perception={}).unwrapped
        env.reset(seed=spec.seed)
        expert = RecordingExpert()
        expert.reset(env, env.tracker)
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(expert.act(env).action)
            done = terminated or truncated
        recorder.passing_decisions += expert.passing_decisions
        recorder.give_way_decisions += expert.give_way_decisions
    return recorder


def main() -> None:
    rows = drive("two_way_overtake", 16).passing_decisions
    go = np.array([ok for ok, _ in rows])
    near = np.array([d for _, d in rows])
    clear = near > BOX.front  # the box shows an empty oncoming lane
    print(f"two_way_overtake passing: {len(rows)} decision steps; the expert waits at {(~go).sum()}, goes at {go.sum()}; "
          f"waits with no oncoming vehicle inside {BOX.front:.0f} m: {(~go & clear).sum()} "
          f"({(~go & clear).sum() / max((~go).sum(), 1):.0%}); where the box shows a clear lane ({clear.sum()} steps) "
          f"the expert goes at {go[clear].mean():.0%} of them")
    for scenario in ("intersection", "stop_sign", "roundabout"):
        r = np.array(drive(scenario, 8).give_way_decisions, dtype=bool).reshape(-1, 2)
        busy, hidden = r[:, 0], r[:, 0] & ~r[:, 1]
        print(f"{scenario} giving way: {len(r)} checks, the crossing busy at {busy.sum()}; busy only through vehicles "
              f"outside the box: {hidden.sum()} ({hidden.sum() / max(busy.sum(), 1):.0%} of the busy ones)")


if __name__ == "__main__":
    main()
