"""Is the expert's passing decision on two_way_overtake visible to the policy?

The expert (privileged) passes an obstacle through the oncoming lane only when no oncoming vehicle
is closer than the pass needs (``Expert._can_pass``: often 150+ m); the policy's observation box
reaches 80 m ahead. This drives the expert on the val routes and 16 train routes of the type and, at
every go/wait decision (within 30 m of the obstacle, not yet passing), notes the nearest oncoming
vehicle: how often the expert waits while the policy's box shows an empty oncoming lane. Run from
the repository root: ``python results/analysis/two_way_gap.py`` (about a minute on one core).
"""

import numpy as np

from actors.expert import Expert
from takead.config import ObservationConfig
from takead.scenarios import make_env, split_routes


class RecordingExpert(Expert):
    """The expert, noting each passing decision and the nearest oncoming vehicle ahead then."""

    def __init__(self):
        super().__init__()
        self.decisions: list[tuple[bool, float]] = []

    def _can_pass(self, leader, dist: float, offset: float) -> bool:
        ok = super()._can_pass(leader, dist, offset)
        if dist <= 30:  # beyond it the expert never passes: not a decision
            ego = self.env.vehicle
            lane = self._path(self.tracker.lane_id)[0]
            s_ego = lane.local_coordinates(ego.position)[0]
            ahead = [s - s_ego for s, r in (lane.local_coordinates(o.position) for o in self.env.road.vehicles
                                            if o is not ego and o is not leader)
                     if abs(r - offset) < 2.5 and s > s_ego - 5]
            self.decisions.append((ok, min(ahead, default=np.inf)))
        return ok


def main() -> None:
    front = ObservationConfig().front
    rows = []
    for spec in split_routes("val", "two_way_overtake") + split_routes("train", "two_way_overtake", n=16):
        env = make_env(spec, perception={}).unwrapped
        env.reset(seed=spec.seed)
        expert = RecordingExpert()
        expert.reset(env, env.tracker)
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(expert.act(env).action)
            done = terminated or truncated
        rows += expert.decisions
        print(f"{spec.split} {spec.seed}: {env.route_log.ended}, {len(expert.decisions)} decision steps", flush=True)
    go = np.array([ok for ok, _ in rows])
    near = np.array([d for _, d in rows])
    clear = near > front  # the policy's box shows an empty oncoming lane
    print(f"decision steps: {len(rows)}; the expert waits at {(~go).sum()}, goes at {go.sum()}")
    print(f"waits with no oncoming vehicle inside {front:.0f} m: {(~go & clear).sum()} "
          f"({(~go & clear).sum() / max((~go).sum(), 1):.0%} of the waits); goes with none: {(go & clear).sum()} of {go.sum()}")
    print(f"where the box shows a clear lane ({clear.sum()} steps), the expert goes at {go[clear].mean():.0%} of them")
    waits = near[~go & np.isfinite(near)]
    print("nearest oncoming vehicle at the waits, 10/50/90 % [m]:", np.percentile(waits, [10, 50, 90]).round(0))


if __name__ == "__main__":
    main()
