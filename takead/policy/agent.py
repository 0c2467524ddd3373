"""The learned policy at run time: batched inference, then per-env control.

:class:`PolicyNet` runs the model on a batch of observations and returns the full distributions
and top-1 choices (:class:`Distributions`); it holds no per-episode state. :class:`ControlState` holds
the per-env state (PID, creeping counter) and turns one observation's distributions into one
control (paper §III-C): PID on the chosen trajectory, the control branch's chosen bins, the
ensemble (mean throttle, mean steer, max brake), then safety creeping. :class:`LearnedPolicy` is
both for one env, behind :class:`takead.policy.Policy`.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass

import numpy as np
import torch

from takead.config import ConfigError, PolicyConfig, from_dict, parse_overrides
from takead.control import BRAKE_BINS, PLAN_DT, STEER_BINS, THROTTLE_BINS, Control, to_action
from takead.data.schema import OBS_KEYS
from takead.policy.checkpoint import Checkpoint, load_checkpoint
from takead.policy.compiled import onnx_branches
from takead.policy.follower import Creeper, TrajectoryFollower, branches_disagree, ensemble
from takead.policy.model import control_log_probs, trajectory_log_probs


@dataclass
class Distributions:
    """Model outputs for a batch of B observations (numpy)."""

    traj_probs: np.ndarray  # (B, K)
    throttle_probs: np.ndarray  # (B, 5)
    brake_probs: np.ndarray  # (B, 2)
    steer_probs: np.ndarray  # (B, 9)
    traj_index: np.ndarray  # (B,) chosen vocabulary entry (top-1 unless sampling)
    bins: np.ndarray  # (B, 3) chosen throttle, brake, steer bins
    plans: np.ndarray  # (B, P, 2) the chosen trajectories (ego frame)


@dataclass
class PolicyOutput:
    """What one env's policy step produced: chosen plan and bins, each branch's control, the final one."""

    traj_index: int
    bins: tuple[int, int, int]
    plan: np.ndarray
    control_branch: Control
    trajectory_control: Control
    control: Control
    action: np.ndarray
    creeping: bool
    entropy: float = 0.0
    """Entropy [nats] of the trajectory scores (the policy's doubt over its plans)."""

    def summary(self, apart: float = 0.2) -> dict:
        """Plain numbers (JSON): the branches' and the executed control, whether the branches
        disagreed (:func:`branches_disagree`), the plan's end point."""
        def c(x: Control) -> list[float]:
            return [round(x.throttle, 3), round(x.brake, 3), round(x.steer, 3)]

        return {"control_branch": c(self.control_branch), "trajectory_branch": c(self.trajectory_control),
                "executed": c(self.control), "disagree": branches_disagree(self.control_branch, self.trajectory_control, apart),
                "plan_end": [round(float(v), 2) for v in self.plan[-1]], "creeping": self.creeping}


def _choose(log_probs: torch.Tensor, temperature: float, top_k: int, gen: torch.Generator | None) -> torch.Tensor:
    if temperature <= 0:
        return log_probs.argmax(-1)
    logits = log_probs / temperature
    if 0 < top_k < logits.shape[-1]:
        kth = logits.topk(top_k, dim=-1).values[..., -1:]
        logits = logits.masked_fill(logits < kth, -math.inf)
    return torch.multinomial(torch.softmax(logits, -1), 1, generator=gen).squeeze(-1)


class PolicyNet:
    """Batched, stateless inference of a :class:`DrivingModel`."""

    def __init__(self, ckpt: Checkpoint, cfg: PolicyConfig, device: str = "cpu", seed: int = 0):
        if cfg.backend == "onnx" and torch.device(device).type != "cpu":  # before moving any weights
            raise ConfigError(f"policy.backend='onnx' runs on the CPU only, not on {device!r} (use backend=eager)")
        self.model = ckpt.model.to(device).eval()
        self.cfg, self.device = cfg, torch.device(device)
        self.version = ckpt.version
        self.gen = torch.Generator(device=self.device).manual_seed(seed) if cfg.temperature > 0 else None
        self._traj_pos: torch.Tensor | None = None  # the vocabulary's query part, per weight version
        self._onnx = None  # the compiled branches, per weight version (backend=onnx)

    def load_state(self, version: int, state: dict[str, torch.Tensor]) -> None:
        """New weights (``version`` must not go back: stale weights are refused)."""
        if version < self.version:
            raise ValueError(f"stale weights: version {version} is older than the loaded version {self.version}")
        self.model.load_state_dict({**state, "vocab": self.model.vocab}, strict=True)
        self.version = version
        self._traj_pos = self._onnx = None

    @torch.inference_mode()
    def __call__(self, observations: list[dict[str, np.ndarray]]) -> Distributions:
        for i, o in enumerate(observations):
            for k in OBS_KEYS:
                if not np.isfinite(o[k]).all():
                    raise ValueError(f"observation {i}: field {k!r} has NaN/inf (refused)")
        cfg = self.cfg
        n, step = len(observations), cfg.block or len(observations)
        rows = [*observations, *[observations[-1]] * (-n % step)]  # whole blocks; the padding's outputs are dropped
        parts = [self._forward(rows[i:i + step]) for i in range(0, len(rows), step)]
        tlp, *clp = (torch.cat(heads)[:n] for heads in zip(*parts))
        idx = _choose(tlp, cfg.temperature, cfg.top_k, self.gen)
        bins = torch.stack([_choose(lp, cfg.temperature, cfg.top_k, self.gen) for lp in clp], dim=-1)
        return Distributions(tlp.exp().cpu().numpy(), *(lp.exp().cpu().numpy() for lp in clp),
                             idx.cpu().numpy(), bins.cpu().numpy(), self.model.vocab[idx].cpu().numpy())

    def _forward(self, observations: list[dict[str, np.ndarray]]) -> tuple[torch.Tensor, ...]:
        """The branches' log-probabilities for one pass: trajectory (B, K), then the control groups."""
        cfg = self.cfg
        if cfg.backend == "onnx":
            if self._onnx is None:
                self._onnx = onnx_branches(self.model)
            tlp, *clp = (torch.from_numpy(x) for x in self._onnx(
                {k: np.stack([o[k] for o in observations]).astype(np.float32, copy=False) for k in OBS_KEYS}))
        else:
            obs = {k: torch.as_tensor(np.stack([o[k] for o in observations]), dtype=torch.float32, device=self.device)
                   for k in OBS_KEYS}
            if self._traj_pos is None:
                self._traj_pos = self.model.traj_positions()
            out = self.model(obs, heads=False, traj_pos=self._traj_pos)  # driving needs the branches only
            tlp = trajectory_log_probs(out.traj_logits)
            clp = control_log_probs(out.ctrl_logits)
        return tlp, *clp


def has_leader(agents: np.ndarray, distance: float, half_width: float) -> bool:
    """A valid observed agent in the ego's path ahead (ego frame: x forward, y right)."""
    x, y, valid = agents[:, 0], agents[:, 1], agents[:, -1] > 0.5
    return bool(np.any(valid & (x > 0) & (x < distance) & (np.abs(y) < half_width)))


class ControlState:
    """Per-env control state: turns one observation's distributions into one control."""

    def __init__(self, cfg: PolicyConfig, dt: float):
        self.cfg = cfg
        self.follower = TrajectoryFollower(PLAN_DT, cfg.follower)
        self.creeper = Creeper(dt, cfg.creep_after, cfg.creep_duration, cfg.creep_throttle,
                               leader_resets=cfg.creep_leader_resets)

    def reset(self) -> None:
        self.follower.reset()
        self.creeper.reset()

    def control(self, obs: dict[str, np.ndarray], dist: Distributions, i: int = 0) -> PolicyOutput:
        cfg = self.cfg
        speed = float(obs["ego"][0])
        t, b, s = (int(v) for v in dist.bins[i])
        branch = Control(float(THROTTLE_BINS[t]), float(BRAKE_BINS[b]), float(STEER_BINS[s]))
        plan = dist.plans[i]
        traj = self.follower.control(plan, speed)
        control = ensemble(branch, traj, cfg.ensemble, cfg.ensemble_apart) if cfg.mode == "hybrid" \
            else traj if cfg.mode == "trajectory" else branch
        creeping = False
        if cfg.creeping:
            crept = self.creeper(control, speed, has_leader(obs["agents"], cfg.leader_distance, cfg.leader_half_width))
            creeping, control = crept is not control, crept
        p = dist.traj_probs[i]
        entropy = float(-np.sum(p * np.log(np.clip(p, 1e-12, None))))
        return PolicyOutput(int(dist.traj_index[i]), (t, b, s), plan, branch, traj, control,
                            to_action(control, speed), creeping, entropy)


def policy_config(ckpt: Checkpoint, overrides: dict | None = None) -> PolicyConfig:
    """The checkpoint's policy config with ``overrides`` on top (validated)."""
    base, over = dict(ckpt.policy), dict(overrides or {})
    follower = {**base.pop("follower", {}), **over.pop("follower", {})}
    return from_dict(PolicyConfig, {**base, **over, "follower": follower}, "policy")


class LearnedPolicy:
    """A checkpoint driving one env (``takead eval --policy CKPT_DIR``)."""

    def __init__(self, ckpt: Checkpoint, cfg: PolicyConfig, name: str = "learned", device: str = "cpu"):
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        self.name, self.cfg = name, cfg
        self.net = PolicyNet(ckpt, cfg, device)
        self.observation = ckpt.observation
        self.state: ControlState | None = None
        self.last: PolicyOutput | None = None

    @classmethod
    def load(cls, spec: str, device: str = "cpu") -> LearnedPolicy:
        """``DIR`` or ``DIR?key=value&...`` (policy config overrides, e.g. ``?mode=trajectory&creeping=false``)."""
        path, _, query = spec.partition("?")
        overrides = parse_overrides([i for i in query.split("&") if i], f"policy {spec!r}: override")
        ckpt = load_checkpoint(path, device)
        return cls(ckpt, policy_config(ckpt, overrides), name=spec, device=device)

    def reset(self, env, tracker=None) -> None:
        seen = getattr(getattr(env, "observer", None), "cfg", None)
        if seen is not None and seen != self.observation:
            diff = sorted(k for k, v in asdict(self.observation).items() if getattr(seen, k) != v)
            raise ConfigError(f"{self.name}: the env's observation config differs from the checkpoint's in {diff}")
        self.state = ControlState(self.cfg, 1.0 / env.config["policy_frequency"])

    def act(self, env, obs) -> np.ndarray:
        return self.act_from(obs, self.net([obs]))

    def act_from(self, obs, dist: Distributions, i: int = 0) -> np.ndarray:
        """This env's action from row ``i`` of a (batched) forward pass of :attr:`net`."""
        self.last = self.state.control(obs, dist, i)
        return self.last.action

    def fork(self) -> LearnedPolicy | None:
        """Another policy for another env, sharing this one's network (one batched forward for
        both: :meth:`act_batch`); None when sampling (each route then keeps its own generator)."""
        if self.net.gen is not None:
            return None
        twin = copy.copy(self)  # shallow: the same network, its own control state
        twin.state = twin.last = None
        return twin

    @staticmethod
    def act_batch(policies: list[LearnedPolicy], observations: list[dict[str, np.ndarray]]) -> list[np.ndarray]:
        """One step of several envs whose policies share one network (:meth:`fork`): one batched
        forward pass, then each env's own control."""
        net = policies[0].net
        if any(p.net is not net for p in policies):
            raise ValueError("act_batch: the policies do not share one network (build them with LearnedPolicy.fork)")
        dist = net(observations)
        return [p.act_from(o, dist, i) for i, (p, o) in enumerate(zip(policies, observations))]

    def explain(self) -> dict | None:
        """The last step's decision: each branch's control, the executed one, the chosen plan's end."""
        return None if self.last is None else self.last.summary(self.cfg.ensemble_apart)


