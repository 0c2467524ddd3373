"""The scene observation on hand-built states and on highway-env's own envs."""

import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle

from takead.config import ConfigError, ObservationConfig, from_dict
from takead.evaluate import ExternalSpec, make_external_env
from takead.perception import AGENT_FEATURES, SceneObserver


class FakeEnv:
    def __init__(self, road, ego):
        self.road, self.vehicle = road, ego


def scene(*others, heading=0.0):
    road = Road(RoadNetwork.straight_road_network(3, length=500))
    ego = Vehicle(road, [100.0, 4.0], heading=heading, speed=20.0)
    road.vehicles.append(ego)
    for x, y in others:
        road.vehicles.append(Vehicle(road, [x, y], speed=15.0))
    return FakeEnv(road, ego)


NOISELESS = ObservationConfig(pos_noise=0, pos_noise_per_m=0, vel_noise=0, heading_noise=0, dropout=0, occlusion=False)


def test_agents_in_the_ego_frame_and_inside_the_box_only():
    obs = SceneObserver(NOISELESS, np.random.default_rng(0)).observe(scene((110, 4), (100, 8), (55, 4), (185, 4)))
    a = obs["agents"]
    valid = a[:, AGENT_FEATURES.index("valid")] > 0
    assert valid.sum() == 2  # 45 m behind and 85 m ahead are outside the 120 m × 30 m box
    assert np.allclose(a[0, :2], [0.0, 4.0])  # nearest first: the car beside, to the right (+y)
    assert np.allclose(a[1, :2], [10.0, 0.0])
    assert np.allclose(a[1, 2:4], [15.0, 0.0])


def test_ego_frame_rotates_with_the_heading():
    obs = SceneObserver(NOISELESS, np.random.default_rng(0)).observe(scene((100, 14), heading=np.pi / 2))
    assert np.allclose(obs["agents"][0, :2], [10.0, 0.0], atol=1e-5)


def test_occlusion_hides_a_car_behind_another():
    cfg = ObservationConfig(pos_noise=0, pos_noise_per_m=0, vel_noise=0, heading_noise=0, dropout=0)
    observer = SceneObserver(cfg, np.random.default_rng(0))
    obs = observer.observe(scene((110, 4), (125, 4)))
    assert obs["agents"][:, -1].sum() == 1
    assert observer.truth["agents"][:, -1].sum() == 2  # the truth keeps it, for denoising


def test_noise_and_dropout_are_seeded():
    env = scene((110, 4), (120, 8), (90, 0))
    a = SceneObserver(ObservationConfig(dropout=0.3), np.random.default_rng(7)).observe(env)
    b = SceneObserver(ObservationConfig(dropout=0.3), np.random.default_rng(7)).observe(env)
    for k in a:
        assert np.array_equal(a[k], b[k])


def test_lanes_are_resampled_inside_the_box():
    obs = SceneObserver(NOISELESS, np.random.default_rng(0)).observe(scene())
    lanes, attrs = obs["lanes"], obs["lane_attrs"]
    assert attrs[:, 0].sum() == 3
    own = lanes[0]
    assert np.allclose(own[:, 1], 0.0) and own[0, 0] == pytest.approx(-40.0) and own[-1, 0] == pytest.approx(80.0)
    assert attrs[0, 1] == pytest.approx(30.0)


@pytest.mark.parametrize("env_id", ["highway-fast-v0", "roundabout-v0", "intersection-v0", "two-way-v0"])
def test_works_on_highway_envs_own_networks(env_id):
    env = make_external_env(ExternalSpec(env_id, 0), ObservationConfig())
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(np.array([0.0, 0.0]))
    assert obs["lane_attrs"][:, 0].sum() >= 1 and all(np.isfinite(v).all() for v in obs.values())


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="dropout"):
        ObservationConfig(dropout=1.5)
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(ObservationConfig, {"range": 3})


def test_the_siren_is_heard_behind_within_its_range_and_v1_has_no_siren():
    from takead.perception import ego_features, observation_space

    def siren(x, cfg=NOISELESS):
        env = scene((x, 4))
        env.road.vehicles[-1].is_emergency = True
        return SceneObserver(cfg, np.random.default_rng(0)).observe(env)["ego"]

    assert siren(0.0)[3] == 1.0  # 100 m behind: heard, though outside the 40 m the policy sees behind
    assert siren(-30.0)[3] == 0.0  # 130 m behind: beyond siren_range = 120 m
    assert siren(150.0)[3] == 0.0  # ahead: nothing to make way for
    v1 = ObservationConfig(front=40.0, back=20.0, siren_range=0.0)
    assert siren(0.0, v1).shape == (3,) and ego_features(v1) == ("speed", "acceleration", "steer")
    assert observation_space(ObservationConfig())["ego"].shape == (4,)


def test_a_v1_checkpoint_keeps_its_observation(tmp_path):
    """Checkpoints written before the siren existed load with siren_range 0 (their 3 ego values)."""
    import json

    import torch

    from takead.config import ModelConfig
    from takead.policy.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
    from takead.policy.model import DrivingModel

    model = DrivingModel(ModelConfig(d_model=16, heads=2, encoder_layers=1, ffn=32, modes=2, vocab_size=4,
                                     ego_features=3), torch.zeros(4, 6, 2))
    d = save_checkpoint(tmp_path / "v1", Checkpoint(model, ObservationConfig(front=40.0, back=20.0, siren_range=0.0)))
    doc = json.loads((d / "config.json").read_text())
    del doc["observation"]["siren_range"]  # as a v1 checkpoint has it
    (d / "config.json").write_text(json.dumps(doc))
    ck = load_checkpoint(d)
    assert ck.observation.siren_range == 0.0 and ck.observation.front == 40.0
