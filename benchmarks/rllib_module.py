"""Our driving model as RLlib modules, so that RLlib's EnvRunners can sample with it (the peers
of :mod:`benchmarks.rllib`). Imports RLlib: load it only where RLlib is installed."""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import torch
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.apis import ValueFunctionAPI
from ray.rllib.core.rl_module.torch import TorchRLModule

from benchmarks.rllib_decisions import pack_decisions
from takead.control import BRAKE_BINS, STEER_BINS, THROTTLE_BINS
from takead.policy.agent import PolicyNet, policy_config
from takead.policy.checkpoint import load_checkpoint
from takead.policy.model import control_log_probs, trajectory_log_probs


class DrivingRLModule(TorchRLModule, ValueFunctionAPI):
    """The checkpoint's inference path as our rollout actors run it: the branches without the
    perception heads (the vocabulary's query part cached), the trajectory and control
    distributions and their top-1 choices, one torch thread. ``model_config``: ``policy`` (a
    checkpoint directory) and ``space`` (the observation's Dict space, before flattening). The
    action is the control branch's top-1 bins as ``[throttle - brake, steer]``: a fixed map, with
    none of our per-env control layer (trajectory follower, ensemble, creeping)."""

    def setup(self):
        torch.set_num_threads(1)  # as each of our rollout actors runs its forward
        self.ckpt = ckpt = load_checkpoint(self.model_config["policy"])
        self.net = ckpt.model.eval()
        self.parts, start = [], 0  # the flat observation's slices, in gymnasium's flatten order
        for key, sub in self.model_config["space"].spaces.items():
            n = gym.spaces.flatdim(sub)
            self.parts.append((key, start, start + n, sub.shape))
            start += n
        self.bins = [torch.as_tensor(b, dtype=torch.float32) for b in (THROTTLE_BINS, BRAKE_BINS, STEER_BINS)]
        self.traj_pos = None

    def observation(self, flat: torch.Tensor) -> dict[str, torch.Tensor]:
        """The model's observation dict of a batch of flattened observations."""
        return {k: flat[:, a:b].reshape(-1, *shape) for k, a, b, shape in self.parts}

    def _forward(self, batch, **kwargs):
        with torch.inference_mode():
            obs = self.observation(batch[Columns.OBS].float())
            if self.traj_pos is None:
                self.traj_pos = self.net.traj_positions()
            out = self.net(obs, heads=False, traj_pos=self.traj_pos)
            trajectory_log_probs(out.traj_logits).argmax(-1)  # the trajectory branch's choice, as ours computes it
            t, b, s = (lp.argmax(-1) for lp in control_log_probs(out.ctrl_logits))
            action = torch.stack([self.bins[0][t] - self.bins[1][b], self.bins[2][s]], dim=-1)
        return {Columns.ACTIONS: action}

    def compute_values(self, batch, embeddings=None):  # PPO's module API asks for it; sampling never calls it
        return torch.zeros(batch[Columns.OBS].shape[0])


class DecisionRLModule(DrivingRLModule):
    """The like-for-like peer's module: our rollout worker's own inference (:class:`PolicyNet` with
    the checkpoint's policy config, no padding blocks, as :class:`takead.actors.rollout.RolloutWorker`
    builds it) over the EnvRunner's envs at once; each env's row of outputs is its action
    (:func:`benchmarks.rllib_decisions.pack_decisions`), which :class:`benchmarks.rllib.TakeoverEnv` drives on."""

    def setup(self):
        super().setup()
        self.policy = PolicyNet(self.ckpt, replace(policy_config(self.ckpt), block=0))

    def _forward(self, batch, **kwargs):
        obs = {k: v.numpy() for k, v in self.observation(batch[Columns.OBS].float()).items()}
        rows = [{k: v[i] for k, v in obs.items()} for i in range(len(batch[Columns.OBS]))]
        return {Columns.ACTIONS: torch.from_numpy(pack_decisions(self.policy(rows)))}
