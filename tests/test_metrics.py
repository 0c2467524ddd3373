"""Metrics on hand-built route logs."""

import numpy as np
import pytest

from takead.metrics import COMFORT_WINDOW, Infraction, RouteLog, comfort, efficiency, route_score, route_success, summarize


def make_log(completion=100.0, infractions=(), ended="completed", distance=100.0, off_road=0.0, abilities=("merging",),
             speeds=None, headings=None, eff=()):
    speeds = [20.0] * 40 if speeds is None else speeds
    headings = [0.0] * len(speeds) if headings is None else headings
    return RouteLog(scenario="t", seed=0, split="test", abilities=abilities, route_length=100.0, commands=[],
                    dt=0.2, completion=completion, ended=ended,
                    infractions=[Infraction(k, 0, 0.0) for k in infractions], distance=distance,
                    off_road_distance=off_road, ego_speed=list(speeds), ego_heading=list(headings),
                    ego_x=[0.0] * len(speeds), ego_y=[0.0] * len(speeds), efficiency_samples=list(eff))


def test_clean_route_scores_its_completion():
    assert route_score(make_log()) == pytest.approx(100.0)
    assert route_score(make_log(completion=40.0, ended="timeout", infractions=["timeout"])) == pytest.approx(28.0)


def test_collision_costs_the_penalty_and_success():
    log = make_log(infractions=["collision_vehicle"], completion=50.0, ended="collision")
    assert route_score(log) == pytest.approx(50.0 * 0.6)
    assert not route_success(log)
    two = make_log(infractions=["collision_vehicle", "red_light"])
    assert route_score(two) == pytest.approx(100 * 0.6 * 0.7)


def test_off_road_percentage_multiplies():
    log = make_log(distance=200.0, off_road=50.0)
    assert log.off_road_pct == pytest.approx(25.0)
    assert route_score(log) == pytest.approx(75.0)
    assert not route_success(log)


def test_error_route_scores_zero():
    assert route_score(make_log(ended="error")) == 0.0


def test_unknown_infraction_is_refused():
    with pytest.raises(ValueError, match="unknown infraction kind"):
        Infraction("jaywalking", 0, 0.0)


def test_comfort_smooth_drive_is_fully_comfortable():
    assert comfort(make_log(speeds=np.linspace(10, 14, 60))) == pytest.approx(100.0)


def test_comfort_flags_only_the_window_with_a_violent_brake():
    speeds = [20.0] * COMFORT_WINDOW + [20.0] * 8 + [20 - 2.0 * k for k in range(1, 6)] + [10.0] * 7
    assert len(speeds) == 2 * COMFORT_WINDOW
    assert comfort(make_log(speeds=speeds)) == pytest.approx(50.0)


def test_comfort_flags_yaw_rate():
    heading = np.cumsum(np.full(40, 1.2 * 0.2))  # 1.2 rad/s > 0.95
    assert comfort(make_log(speeds=[5.0] * 40, headings=heading)) == pytest.approx(0.0)
    assert comfort(make_log(speeds=[5.0] * 10)) is None


def test_efficiency_is_the_mean_ratio_and_skipped_without_traffic():
    assert efficiency(make_log(eff=[100.0, 50.0])) == pytest.approx(75.0)
    assert efficiency(make_log()) is None
    s = summarize([make_log(eff=[120.0]), make_log()])
    assert s["efficiency"] == pytest.approx(120.0)


def test_summary_ds_sr_and_abilities():
    logs = [make_log(abilities=("merging",)),
            make_log(abilities=("merging", "give_way"), infractions=["collision_vehicle"], completion=50, ended="collision"),
            make_log(abilities=("traffic_sign",), ended="error", completion=0)]
    s = summarize(logs)
    assert s["ds"] == pytest.approx((100 + 30 + 0) / 3)
    assert s["sr"] == pytest.approx(100 / 3)
    assert s["abilities"]["merging"] == pytest.approx(50.0)
    assert s["abilities"]["give_way"] == pytest.approx(0.0)
    assert s["abilities"]["overtaking"] is None
    assert s["abilities"]["mean"] == pytest.approx((50 + 0 + 0) / 3)
    assert s["infractions"] == {"collision_vehicle": 1}
