"""A live Foxglove view of one env as it drives: foxglove-sdk's WebSocket server (loopback unless
configured otherwise) with the same ``/takead/scene`` and ``/takead/scalars`` channels a recording
has. Open Foxglove → "Open connection" → ``ws://127.0.0.1:PORT`` and watch takeovers happen."""

from __future__ import annotations

import time

import foxglove
import numpy as np
from foxglove.channels import SceneUpdateChannel

from takead.actors.recording import lanes_of, scene_of
from takead.data.scene import (
    EXPERT_PLAN_RGBA,
    POLICY_PLAN_RGBA,
    SCALARS_JSON_SCHEMA,
    scene_update,
    step_scalars,
)
from takead.frame import to_world


class LiveView:
    """One server and its two channels; :meth:`show` logs a step (a no-op while nobody watches)."""

    def __init__(self, port: int, host: str = "127.0.0.1", name: str = "takead"):
        self.context = foxglove.Context()
        self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context)
        self.scene = SceneUpdateChannel("/takead/scene", context=self.context)
        self.scalars = foxglove.Channel("/takead/scalars", schema=SCALARS_JSON_SCHEMA, message_encoding="json",
                                        context=self.context)
        self.port = self.server.port
        self._ids: set[str] = set()

    def show(self, env, expert, policy, driver: str, trigger: str, scenario: str, new_episode: bool,
             probs: dict[str, np.ndarray] | None = None) -> None:
        """Log a rollout step of ``env``: vehicles, both plans, who drives and why (and the lanes
        and a cleared view when ``new_episode``)."""
        c, e = policy.control, expert.control
        arrays = {"obs/ego": np.array([env.vehicle.speed]), "expert/control": np.array([e.throttle, e.brake, e.steer]),
                  "policy/control": np.array([c.throttle, c.brake, c.steer]),
                  **{f"policy/{k}_probs": v for k, v in (probs or {}).items()}}
        meta = {"kind": "takeover" if driver == "expert" else "policy", "trigger": trigger, "driver": driver,
                "scenario": scenario}
        self._log(env, [("plan/expert", expert.plan, EXPERT_PLAN_RGBA), ("plan/policy", policy.plan, POLICY_PLAN_RGBA)],
                  f"{driver}{': ' + trigger if trigger else ''} ({scenario})", new_episode, arrays, meta)

    def show_policy(self, env, out, action: np.ndarray, name: str, new_episode: bool) -> None:
        """Log an evaluation step: the policy drives alone (its plan and control where it has them)."""
        arrays = {"obs/ego": np.array([env.vehicle.speed])}
        paths = []
        if out is not None and getattr(out, "plan", None) is not None:
            paths.append(("plan/policy", out.plan, POLICY_PLAN_RGBA))
            arrays["policy/control"] = np.array([out.control.throttle, out.control.brake, out.control.steer])
        self._log(env, paths, name, new_episode, arrays, {"driver": "policy", "kind": "eval"})

    def _log(self, env, plans: list, label: str, new_episode: bool, arrays: dict, meta: dict) -> None:
        if not (self.scene.has_sinks() or self.scalars.has_sinks()):
            return
        now = time.time_ns()
        scene = scene_of(env, with_lanes=False)
        x, y, heading = scene["ego"]
        full = {**scene, "lanes": lanes_of(env) if new_episode else None, "labels": [("state", label, x, y)],
                "paths": [(pid, to_world(plan, (x, y), heading), rgba) for pid, plan, rgba in plans]}
        update, self._ids = scene_update(full, now, self._ids, clear=new_episode)
        self.scene.log(update, log_time=now)
        self.scalars.log(step_scalars(arrays, meta), log_time=now)

    def close(self) -> None:
        self.server.stop()


class LivePolicy:
    """A policy shown live while it drives (``takead eval --live-view PORT``, in this process)."""

    def __init__(self, inner, view: LiveView, name: str):
        self.inner, self.view, self.name = inner, view, name
        self._new = True

    def __getattr__(self, key):  # observation, last, ... of the policy it wraps
        return getattr(self.inner, key)

    def reset(self, env, *args, **kwargs) -> None:
        self.inner.reset(env, *args, **kwargs)
        self._new = True

    def act(self, env, obs) -> np.ndarray:
        action = self.inner.act(env, obs)
        self.view.show_policy(env, getattr(self.inner, "last", None), action, self.name, self._new)
        self._new = False
        return action
