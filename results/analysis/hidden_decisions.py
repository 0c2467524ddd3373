"""How often does the expert decide on traffic the policy cannot see?

The expert's ``trace`` hook (``takead.actors.expert_output.Decision``, ``takead.actors.decisions``) reports every pass
(two_way_overtake: through the oncoming lane, within 30 m of the obstacle) and every give-way check
(intersection, stop_sign, roundabout), and whether the vehicles inside the policy's view box alone
lead to the same decision. The expert drives the val routes and some train routes of each type.
Run from the repository root: ``python results/analysis/hidden_decisions.py`` (a few minutes on
one core).
"""

import numpy as np

from takead.actors.decisions import trace_routes
from takead.config import ObservationConfig
from takead.scenarios import split_routes

BOX = ObservationConfig()


def routes(scenario: str, train_routes: int) -> list:
    return split_routes("val", scenario) + split_routes("train", scenario, n=train_routes)


def main() -> None:
    rows = trace_routes(routes("two_way_overtake", 16))
    go = np.array([d.go for d in rows])
    near = np.array([d.nearest for d in rows])
    clear = near > BOX.front  # the box shows an empty oncoming lane
    print(f"two_way_overtake passing: {len(rows)} decision steps; the expert waits at {(~go).sum()}, goes at {go.sum()}; "
          f"waits with no oncoming vehicle inside {BOX.front:.0f} m: {(~go & clear).sum()} "
          f"({(~go & clear).sum() / max((~go).sum(), 1):.0%}); where the box shows a clear lane ({clear.sum()} steps) "
          f"the expert goes at {go[clear].mean():.0%} of them")
    for scenario in ("intersection", "stop_sign", "roundabout"):
        r = [d for d in trace_routes(routes(scenario, 8)) if d.kind == "give-way"]
        busy = np.array([not d.go for d in r], dtype=bool)
        hidden = busy & ~np.array([d.in_view for d in r], dtype=bool)
        print(f"{scenario} giving way: {len(r)} checks, the crossing busy at {busy.sum()}; busy only through vehicles "
              f"outside the box: {hidden.sum()} ({hidden.sum() / max(busy.sum(), 1):.0%} of the busy ones)")


if __name__ == "__main__":
    main()
