"""The rule and uncertainty triggers (actors.rules, actors.takeover.firing) and the trigger study
(takead.coverage, ``takead triggers``)."""

import json

import numpy as np
import pytest

from takead.actors.expert import Expert
from takead.actors.rules import RuleCheck
from takead.actors.takeover import TRIGGERS, TakeoverMonitor, enabled, firing
from takead.app.cli import main
from takead.config import ConfigError, TakeoverConfig
from takead.control import PLAN_DT, Control
from takead.coverage import caught, coverage, first_failure, missed, report, starts
from takead.frame import to_ego
from takead.scenarios import RouteSpec, make_env


def straight(speed: float, side: float = 0.0) -> np.ndarray:
    """An ego-frame plan: ``speed`` m/s ahead, drifting ``side`` m/s sideways."""
    t = np.arange(1, 7) * PLAN_DT
    return np.stack([speed * t, side * t], axis=1)


def _drive(scenario: str, seed: int, until=None, steps: int = 500, act=None):
    """The expert drives a val route (or ``act(e)`` from its output); yields (env, rules, the expert's
    output) every step until ``until(env)``."""
    env = make_env(RouteSpec(scenario, seed, "val")).unwrapped
    env.reset(seed=seed)
    expert = Expert()
    expert.reset(env, env.tracker)
    rules = RuleCheck(env, env.tracker)
    for _ in range(steps):
        e = expert.act(env)
        rules.update()
        yield env, rules, e
        if until is not None and until(env):
            return
        _, _, term, trunc, _ = env.step(e.action if act is None else act(e))
        if term or trunc:
            return


def _line_ahead(env) -> float:
    """Metres from the ego's front to the first stop line of its route lane (inf: none ahead)."""
    ego, road = env.vehicle, env.road
    best = np.inf
    for line in road.stop_lines:
        lane = road.network.get_lane(line.lane_index)
        s, r = lane.local_coordinates(ego.position)
        if abs(r) < 2.5 and line.s - 60 <= s <= line.s:
            best = min(best, line.s - s - ego.LENGTH / 2)
    return best


@pytest.mark.parametrize("scenario", ["stop_sign", "traffic_light", "speed_limit", "exit", "roundabout",
                                      "emergency_vehicle"])
def test_the_experts_own_plans_break_no_rule(scenario):
    # (its executed control held for a second may leave the lane at a turn's entry, where the
    # steering still grows: the rule triggers fire only where the policy breaks a rule the expert keeps)
    broken = [(round(env.time, 1), sorted(rules.broken(e.plan))) for env, rules, e in _drive(scenario, 400_001)]
    assert len(broken) > 50 and all(not b for _, b in broken), [x for x in broken if x[1]][:5]


def test_a_plan_through_a_stop_sign_breaks_it_until_the_ego_has_stopped():
    for env, rules, e in _drive("stop_sign", 400_001, until=lambda env: _line_ahead(env) < 12.0):
        pass
    assert _line_ahead(env) < 12.0 and env.vehicle.speed > 1.0
    assert "stop_sign" in rules.broken(straight(10.0)) and "stop_sign" not in rules.broken(e.plan)
    assert "stop_sign" not in rules.broken(straight(0.2))  # creeping to the line: no crossing within 2 s
    cfg = TakeoverConfig(stop_sign_trigger=True, steer_trigger=False, risk_trigger=False)
    plans = (straight(10.0), e.plan)
    fired = list(firing(cfg, enabled(cfg), 0.0, e.control, lambda: False, False, plans, lambda i: rules.broken(plans[i])))
    assert fired == ["stop_sign"]
    same = lambda i: rules.broken(e.plan)  # noqa: E731  (the policy drives as the expert plans)
    assert not list(firing(cfg, enabled(cfg), 0.0, e.control, lambda: False, False, (e.plan, e.plan), same))
    # once the ego has come to a full stop in the zone, going on is allowed
    for env, rules, e in _drive("stop_sign", 400_001, until=lambda env: bool(rules.stopped)):
        pass
    assert rules.stopped and "stop_sign" not in rules.broken(straight(5.0))


def test_a_plan_into_a_red_light_breaks_it():
    def red_ahead(env):
        return env.vehicle.speed < 0.5 and _line_ahead(env) < 4.0 and any(
            line.state(env.road.time + 1.0) == "red" for line in env.road.stop_lines)

    for env, rules, e in _drive("traffic_light", 400_000, until=red_ahead, steps=900):
        pass
    assert red_ahead(env), "the expert never waited at a red light on this route"
    assert "red_light" in rules.broken(straight(6.0)) and "red_light" not in rules.broken(e.plan)


def test_a_plan_over_the_limit_breaks_it_and_one_that_leaves_the_road_breaks_the_route():
    for env, rules, e in _drive("speed_limit", 400_000, until=lambda env: env.time >= 2.0):
        pass
    limit = env.tracker.route._lane(env.tracker.leg, env.tracker.lane_id).speed_limit
    assert "speeding" in rules.broken(straight(1.5 * limit + 2.0))
    assert "speeding" not in rules.broken(straight(0.9 * limit))
    assert "off_route" in rules.broken(straight(5.0, side=12.0)) and "off_route" not in rules.broken(e.plan)
    # a waypoint on no lane at all: 30 m to the side within 2 s
    far = to_ego(np.asarray(env.vehicle.position) + [[0, 30]] * 6, env.vehicle.position, env.vehicle.heading)
    assert "off_route" in rules.broken(far)
    # the plan keeps the lane, but the control the driver executes, held, steers off the road
    assert "off_route" in rules.broken(e.plan, (0.0, 0.6)) and "off_route" not in rules.broken(e.plan, (0.0, 0.0))


def test_a_plan_that_keeps_an_emergency_vehicle_behind_breaks_the_yield_rule():
    def behind(env):
        ego = env.vehicle
        return any(getattr(v, "is_emergency", False) and -40 < ego.lane.local_coordinates(v.position)[0]
                   - ego.lane.local_coordinates(ego.position)[0] < 0
                   and abs(ego.lane.local_coordinates(v.position)[1]) < 2.0 for v in env.road.vehicles)

    keep_lane = lambda e: np.array([e.action[0], 0.0])  # noqa: E731  (the expert's speed, never steering aside)
    for env, rules, e in _drive("emergency_vehicle", 400_000, until=behind, act=keep_lane):
        pass
    assert behind(env), "no emergency vehicle came up behind the ego"
    assert "emergency" in rules.broken(straight(env.vehicle.speed))  # straight on in its lane
    assert "emergency" not in rules.broken(e.plan)  # the expert makes way


def test_uncertainty_triggers_fire_on_doubt_and_not_on_a_confident_agreeing_policy():
    cfg = TakeoverConfig(risk_trigger=False, steer_trigger=False, branches_trigger=True, entropy_trigger=True,
                         entropy_threshold=3.0)
    agree = (Control(0.5, 0.0, 0.1), Control(0.5, 0.0, 0.15))
    apart = (Control(0.5, 0.0, 0.3), Control(0.5, 0.0, -0.1))
    brake = (Control(0.0, 1.0, 0.0), Control(0.5, 0.0, 0.0))
    e = Control(0.5, 0.0, 0.1)

    def fired(branches, entropy):
        return list(firing(cfg, enabled(cfg), 0.1, e, lambda: False, False, branches=branches, entropy=entropy))

    assert fired(agree, 1.0) == []
    assert fired(apart, 1.0) == ["branches"] and fired(brake, 1.0) == ["branches"]
    assert fired(agree, 3.5) == ["entropy"] and fired(apart, 4.0) == ["branches", "entropy"]
    assert fired(None, None) == []  # no inputs: silent
    with pytest.raises(ConfigError, match="TakeoverConfig.entropy_threshold"):
        TakeoverConfig(entropy_threshold=-1.0)


def test_the_monitor_takes_the_first_enabled_trigger_and_names_it():
    cfg = TakeoverConfig(speeding_trigger=True, entropy_trigger=True)
    assert enabled(cfg) == ("collision_risk", "steer", "speeding", "entropy")  # the rules before the doubt
    m = TakeoverMonitor(cfg, dt=0.2)
    rules = lambda i: frozenset({"speeding"}) if i == 0 else frozenset()  # noqa: E731  (the policy's plan speeds)
    assert m.decide(0.0, Control(0, 0, 0), lambda: False, 10.0, (straight(20.0), straight(8.0)), rules,
                    entropy=4.0) == ("expert", "speeding", True)
    assert set(TRIGGERS) >= set(enabled(TakeoverConfig(**{f: True for f in (
        "plan_trigger", "speed_trigger", "red_light_trigger", "stop_sign_trigger", "speeding_trigger",
        "off_route_trigger", "emergency_trigger", "branches_trigger", "entropy_trigger", "stall_trigger")})))


def test_a_held_stop_sign_takeover_lasts_until_the_expert_has_stopped_and_moved_off():
    """``takeover.stop_hold``: the stop-sign segment holds the whole stop (braking, standing, moving
    off), capped by ``stop_hold_max``; without it, and for any other trigger, it lasts ``duration``."""
    def run(cfg, speeds, rule="stop_sign"):
        m = TakeoverMonitor(cfg, dt=0.5)
        out = []
        for k, v in enumerate(speeds):  # the policy's plan breaks the rule at the first step only
            rules = lambda i, k=k: frozenset({rule}) if i == 0 and k == 0 else frozenset()  # noqa: E731
            out.append(m.decide(0.0, Control(0, 0, 0), lambda: False, v, None, rules)[0])
        return out

    base = dict(risk_trigger=False, steer_trigger=False, stop_sign_trigger=True, red_light_trigger=True, duration=1.0)
    stop = [6.0, 4.0, 2.0, 0.2, 0.0, 0.0, 1.0, 3.0, 5.0]  # brakes, stands 1.5 s, moves off at the 7th step
    held = run(TakeoverConfig(**base, stop_hold=True), stop)
    assert held[:7] == ["expert"] * 7 and held[7] == "policy"  # through the stop, up to moving off
    assert run(TakeoverConfig(**base), stop)[:3] == ["expert", "expert", "policy"]  # duration 1 s: braking only
    assert run(TakeoverConfig(**base, stop_hold=True), stop, rule="red_light")[:3] == ["expert", "expert", "policy"]
    never = run(TakeoverConfig(**base, stop_hold=True, stop_hold_max=2.0), [6.0] * 8)  # it never stops: the cap
    assert never[:4] == ["expert"] * 4 and never[4] == "policy"


# -- the study ---------------------------------------------------------------------------------

def _route(scenario, seed, success, km, steps, fired, infractions=(), off_road_step=None):
    return {"scenario": scenario, "seed": seed, "success": success, "distance": km * 1000.0, "steps": steps,
            "infractions": [{"kind": k, "step": s, "time": s * 0.2, "detail": ""} for k, s in infractions],
            "off_road_step": off_road_step, "trigger_steps": fired, "entropy": [1.0] * steps}


def test_coverage_counts_recall_false_alarms_and_cost():
    doc = {"routes": [
        _route("exit", 1, False, 0.3, 100, {"plan": [40], "steer": [5]}, off_road_step=50),  # plan 2 s before: caught
        _route("merge", 1, False, 0.3, 100, {"plan": [10]}, [("collision_vehicle", 80)]),  # 14 s before: not caught
        _route("merge", 2, True, 0.5, 100, {"plan": [1, 2, 3, 20], "steer": [60]}),  # 2 starts (1, 20), 1 of steer
        _route("stop_sign", 1, True, 0.2, 100, {})]}
    plan = coverage(doc, ("plan",))
    assert (plan.failed, plan.recalled, plan.fired_on_failed) == (2, 1, 2) and plan.recall == 50.0
    assert plan.good_starts == 2 and plan.false_alarms_per_km == pytest.approx(2 / 0.7)
    assert plan.samples == 10 * (1 + 1 + 2) and plan.samples_per_km == pytest.approx(40 / 1.3)
    assert plan.good_step_share == pytest.approx(100 * 4 / 200)
    both = coverage(doc, ("plan", "steer"))
    assert both.recalled == 1 and both.good_starts == 3 and both.by_type["merge"] == [1, 0, 3, 0.5]
    assert missed(doc, ("plan", "steer")) == {("merge", "collision_vehicle"): 1}
    assert first_failure(doc["routes"][0]) == (50, "off_road") and first_failure(doc["routes"][2]) is None
    assert starts([0, 1, 9, 10, 25], 10) == [0, 10, 25]
    assert caught([34], 50, 15) and caught([49], 50, 15) and not caught([33], 50, 15) and not caught([50], 50, 15)
    text, summary = report([doc, doc], ("plan", "steer"), {"both": ("plan", "steer")})
    assert "8 routes, 4 failed" in text and "| both | 50 % (2/4) |" in text
    assert summary["rows"][2]["name"] == "both" and summary["missed"] == [
        {"scenario": "merge", "event": "collision_vehicle", "routes": 2}]
    plain = {k: v for k, v in doc["routes"][0].items() if k != "trigger_steps"}  # an ordinary evaluation's route
    with pytest.raises(ValueError, match="not a coverage run"):
        coverage({"routes": [plain]}, ("plan",))


def test_takead_triggers_drives_every_trigger_and_reads_its_runs_back(tiny_ckpt, tmp_path, capsys):
    out, summary = tmp_path / "coverage.json", tmp_path / "summary.json"
    assert main(["triggers", "--policy", tiny_ckpt, "--routes", "2", "--workers", "1", "--json", str(out),
                 "--summary", str(summary), "--union", "rules=red_light,stop_sign,speeding,off_route,emergency",
                 "--md", str(tmp_path / "t.md")]) == 0
    text = capsys.readouterr().out
    assert "every trigger evaluated on its own at every step" in text and "| rules |" in text
    doc = json.loads(out.read_text())
    fired = {t for r in doc["routes"] for t in r["trigger_steps"]}
    assert fired and fired <= set(TRIGGERS)  # an untrained policy sets triggers off
    assert all(len(r["entropy"]) == r["steps"] for r in doc["routes"])
    s = json.loads(summary.read_text())
    assert [r["name"] for r in s["rows"]] == [*TRIGGERS, "rules"] and s["routes"] == 2
    assert main(["triggers", str(out), str(out)]) == 0  # read back, pooled
    assert "4 routes" in capsys.readouterr().out
    assert main(["triggers", str(out), "--union", "nope,steer"]) == 2
    assert "unknown trigger" in capsys.readouterr().err
    assert main(["triggers", "--policy", "idm", "--routes", "1"]) == 2  # a checkpoint only
    assert main(["triggers"]) == 2


# -- the noise floor and the probe routes --------------------------------------------------------

@pytest.mark.e2e
def test_noise_floor_evaluates_perturbed_copies_on_the_same_routes_and_resumes(tiny_ckpt, tmp_path, capsys):
    from safetensors.torch import load_file

    from takead.app.noise_floor import perturbed

    out = tmp_path / "floor"
    assert main(["noise-floor", "--policy", tiny_ckpt, "--routes", "2", "--workers", "1", "--copies", "2",
                 "--scale", "1e-3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Noise floor of" in text and "| copy-2 |" in text
    floor = json.loads((out / "floor.json").read_text())
    assert set(floor["ds"]) == {"original", "copy-1", "copy-2"} and floor["routes"] == 2
    assert set(floor["delta"]) == {"copy-1", "copy-2"} and floor["ds_range"] >= 0
    a, b = load_file(f"{tiny_ckpt}/model.safetensors"), load_file(out / "copy-1" / "model.safetensors")
    ratio = [((b[k] - a[k]).abs() / a[k].abs().clamp_min(1e-12)).max().item() for k in a if a[k].is_floating_point()]
    assert 0 < max(ratio) < 1e-2  # every weight moved, by about 1e-3 of itself
    again = perturbed(tiny_ckpt, tmp_path / "again", 1e-3, seed=1)
    assert all((load_file(again / "model.safetensors")[k] == b[k]).all() for k in b)  # the same copy from its seed
    before = (out / "eval-copy-1.json").stat().st_mtime_ns
    assert main(["noise-floor", "--policy", tiny_ckpt, "--routes", "2", "--workers", "1", "--copies", "2",
                 "--scale", "1e-3", "--out", str(out)]) == 0
    assert (out / "eval-copy-1.json").stat().st_mtime_ns == before  # resumed: nothing evaluated again
    assert main(["noise-floor", "--policy", tiny_ckpt, "--out", str(out), "--scale", "0"]) == 2


def test_probe_routes_are_fixed_train_routes_beyond_every_rounds_collection():
    from takead.config import RolloutConfig
    from takead.scenarios import SCENARIOS, probe_routes, split_routes

    routes = probe_routes()
    assert len(routes) == 2 * len(SCENARIOS) and {r.split for r in routes} == {"train"} and routes == probe_routes()
    cfg = RolloutConfig()
    assert min(r.seed for r in routes) >= cfg.seed_base + 9 * cfg.round_stride  # rounds 1-8 collect below
    ext = split_routes("ext")
    assert len(ext) == 448 and ext[0].seed == 2_000_000 and max(r.seed for r in ext) == 2_000_031
