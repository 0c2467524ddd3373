"""The scenario env: one route of one scenario type, on highway-env, under continuous control."""

from __future__ import annotations

import numpy as np
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.envs.common.action import action_factory

from takead.config import ObservationConfig, from_dict
from takead.errors import InputError
from takead.metrics import RouteLog
from takead.perception import SceneObservation, SceneObserver
from takead.road.route import RouteTracker
from takead.scenarios.catalog import SCENARIOS
from takead.scenarios.monitor import InfractionMonitor
from takead.scenarios.types import SPLITS, Params

ACTION_CONFIG = {
    "type": "ContinuousAction",
    "acceleration_range": [-5.0, 5.0],
    "steering_range": [-np.pi / 4, np.pi / 4],
    "speed_range": [0.0, 40.0],
}


class ScenarioEnv(AbstractEnv):
    """A route of the TakeAD suite. Config keys: ``scenario``, ``split``, ``perception``."""


    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({
            "scenario": "hard_brake",
            "split": "train",
            "action": dict(ACTION_CONFIG),
            "observation": {"type": "TakeADScene"},
            "perception": {},
            "simulation_frequency": 10,
            "policy_frequency": 5,
            "screen_width": 900,
            "screen_height": 420,
            "scaling": 4.0,
            "centering_position": [0.35, 0.5],
        })
        return config

    def define_spaces(self) -> None:
        self.action_type = action_factory(self, self.config["action"])
        self.action_space = self.action_type.space()
        if not hasattr(self, "observer"):
            cfg = from_dict(ObservationConfig, self.config["perception"], "perception")
            self.observer = SceneObserver(cfg, np.random.default_rng(0))
        self.observation_type = SceneObservation(self, self.observer)
        self.observation_space = self.observation_type.space()

    # -- episode ------------------------------------------------------------------------------------
    def _reset(self) -> None:
        name, split = self.config["scenario"], self.config["split"]
        if name not in SCENARIOS:
            raise InputError(f"unknown scenario {name!r}; known: {sorted(SCENARIOS)}")
        if split not in SPLITS:
            raise InputError(f"unknown split {split!r}; known: {SPLITS}")
        spec = SCENARIOS[name]
        params = Params(self.np_random, split)
        setup = spec.build(self, params)
        self.road, self.vehicle = setup.road, setup.ego
        for uid, obj in enumerate([*self.road.vehicles, *self.road.objects]):
            obj.uid = uid
        self.route, self.events, self.params = setup.route, setup.events, params.values
        self.tracker = RouteTracker(setup.route)
        self.tracker.update(np.asarray(self.vehicle.position))
        self.observer.tracker = self.tracker
        self.observer.rng = np.random.default_rng(self.np_random.integers(2**63))
        self.observer._network = None
        seed = int(getattr(self, "_route_seed", -1))
        log = RouteLog(
            scenario=name, seed=seed, split=split, abilities=spec.abilities,
            route_length=setup.route.length, commands=setup.route.commands(self.tracker.lane_id),
            dt=1.0 / self.config["policy_frequency"],
        )
        self.monitor = InfractionMonitor(self, log, self.tracker, setup.duration)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._route_seed = -1 if seed is None else int(seed)
        return super().reset(seed=seed, options=options)

    @property
    def route_log(self) -> RouteLog:
        return self.monitor.log

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (2,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 2 finite numbers (acceleration, steering), got {action!r}")
        for event in self.events:
            if not event.fired and event.when(self):
                event.fired = True
                event.do(self)
        before = self.monitor.log.completion
        n_infractions = len(self.monitor.log.infractions)
        self.time += 1 / self.config["policy_frequency"]
        self._simulate(action)
        self.monitor.update()
        obs = self.observation_type.observe()
        log = self.monitor.log
        reward = (log.completion - before) / 100.0 - (len(log.infractions) - n_infractions)
        terminated = self.monitor.done and log.ended != "timeout"
        truncated = log.ended == "timeout"
        info = {"speed": self.vehicle.speed, "crashed": self.vehicle.crashed, "ended": log.ended,
                "completion": log.completion}
        return obs, reward, terminated, truncated, info

    def _reward(self, action) -> float:  # required by AbstractEnv; step() computes the reward
        return 0.0

    def _is_terminated(self) -> bool:
        return self.monitor.done

    def _is_truncated(self) -> bool:
        return False

    def _info(self, obs, action=None) -> dict:
        return {"speed": self.vehicle.speed, "crashed": self.vehicle.crashed}

    # -- rendering: highway-env draws the road and vehicles; we add the stop lines -------------------
    def render(self):
        frame = super().render()
        if frame is None or self.viewer is None:
            return frame
        frame = np.array(frame)
        surface = self.viewer.sim_surface
        colours = {"green": (40, 200, 60), "yellow": (240, 200, 30), "red": (230, 30, 30), "stop": (230, 30, 30)}
        for line in getattr(self.road, "stop_lines", ()):
            lane = self.road.network.get_lane(line.lane_index)
            colour = colours[line.state(self.road.time)]
            for r in np.linspace(-lane.width_at(line.s) / 2, lane.width_at(line.s) / 2, 9):
                px, py = surface.pos2pix(*lane.position(line.s, r))
                # pos2pix is relative to the simulation surface, which the viewer blits at (0, 0)
                x0, y0 = int(px), int(py)
                frame[max(0, y0 - 2):max(0, y0 + 2), max(0, x0 - 2):max(0, x0 + 2)] = colour
        return frame
