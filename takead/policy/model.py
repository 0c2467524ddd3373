"""The end-to-end driving model (paper §III-A): scene encoder, perception heads, trajectory and
control branches.

* **Scene encoder**: one ego token (ego state + command), agent tokens (one per observation slot,
  plus a slot embedding so that missed slots are told apart) and map tokens (one per lane
  polyline), mixed by self-attention with padding masks. The ego token is one of the *agent*
  tokens seen by the branches.
* **Perception heads** (stage 1, VAD-style): detection denoising per agent slot (noise-free state
  + existence logit) and multi-modal future prediction (``modes`` trajectories + mode logits).
* **Trajectory branch**: queries ``E_traj + MLP(cmd) + MLP(posenc(V_k))``, cross-attention to the
  agent tokens and to the map tokens, ``Sigmoid(MLP(Cat(E_agt, E_map)))`` one score per entry.
* **Control branch**: ``N_c = 5 + 2 + 9`` learnable tokens (+ MLP(cmd)), the same two
  cross-attentions, one logit per token, softmax per control group.

Inputs are the observation dicts of :mod:`takead.perception` as float tensors with a batch
dimension; every scale the model applies is a fixed constant below (no data statistics to save).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from takead.config import ConfigError, ModelConfig
from takead.control import N_BRAKE, N_STEER, N_THROTTLE

CONTROL_GROUPS = (N_THROTTLE, N_BRAKE, N_STEER)
DET_FEATURES = 8  # x, y, vx, vy, cos, sin, length, width (AGENT_FEATURES without emergency/valid)
POS_SCALE = 20.0  # metres per unit inside the model
SPEED_SCALE = 20.0  # m/s per unit




@dataclass
class ModelOutput:
    """Raw outputs for a batch of B observations (logits; distributions via the functions below)."""

    traj_logits: Tensor  # (B, K) pre-sigmoid trajectory scores
    ctrl_logits: tuple[Tensor, Tensor, Tensor]  # (B, 5), (B, 2), (B, 9)
    det: Tensor | None  # (B, N_a, 8 + 1) denoised agent state + existence logit (None: heads off)
    pred: Tensor | None  # (B, N_a, modes, P, 2) future positions [m], ego frame
    pred_logits: Tensor | None  # (B, N_a, modes)


def trajectory_log_probs(traj_logits: Tensor) -> Tensor:
    """The trajectory distribution: the sigmoid scores normalised to sum to 1 (log space)."""
    s = F.logsigmoid(traj_logits)
    return s - torch.logsumexp(s, dim=-1, keepdim=True)


def control_log_probs(ctrl_logits: tuple[Tensor, ...]) -> tuple[Tensor, ...]:
    return tuple(F.log_softmax(x, dim=-1) for x in ctrl_logits)


def mlp(i: int, h: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(i, h), nn.ReLU(), nn.Linear(h, o))


def posenc(x: Tensor, bands: int = 6) -> Tensor:
    """Sinusoidal encoding of every coordinate, ``(..., n) → (..., n·2·bands)``."""
    freqs = 2.0 ** torch.arange(bands, dtype=x.dtype, device=x.device) * math.pi / 4
    a = x[..., None] * freqs
    return torch.cat([a.sin(), a.cos()], dim=-1).flatten(-2)


def _split_attention(mha: nn.MultiheadAttention, base: Tensor, add: Tensor, kv: Tensor, pad: Tensor) -> Tensor:
    """``mha(q, kv, kv)`` for the queries ``q = base[None] + add[:, None]`` ((Q, d) shared, (B, d) per
    sample), without building ``q`` first: the query projection is linear, so it runs on Q + B rows
    instead of Q·B. Equal to ``mha``'s output up to float rounding (a test checks)."""
    d, h = mha.embed_dim, mha.num_heads
    w, b = mha.in_proj_weight, mha.in_proj_bias
    q = F.linear(base, w[:d])[None] + F.linear(add, w[:d], b[:d])[:, None]  # (B, Q, d)
    k, v = F.linear(kv, w[d:2 * d], b[d:2 * d]), F.linear(kv, w[2 * d:], b[2 * d:])
    (bsz, nq, _), nk = q.shape, kv.shape[1]
    heads = [x.view(bsz, n, h, d // h).transpose(1, 2) for x, n in ((q, nq), (k, nk), (v, nk))]
    out = F.scaled_dot_product_attention(*heads, attn_mask=~pad[:, None, None, :])
    return F.linear(out.transpose(1, 2).reshape(bsz, nq, d), mha.out_proj.weight, mha.out_proj.bias)


class Fuse(nn.Module):
    """Cross-attention of queries to the agent tokens and to the map tokens, then
    ``MLP(Cat(E_agt, E_map))`` → one logit per query."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d = cfg.d_model
        self.agt = nn.MultiheadAttention(d, cfg.heads, batch_first=True)
        self.map = nn.MultiheadAttention(d, cfg.heads, batch_first=True)
        self.norm_agt, self.norm_map = nn.LayerNorm(d), nn.LayerNorm(d)
        self.head = mlp(2 * d, cfg.ffn, 1)

    def forward(self, base: Tensor, add: Tensor, agents: Tensor, agent_pad: Tensor, lanes: Tensor, lane_pad: Tensor,
                split: bool = False) -> Tensor:
        """Queries ``base[None] + add[:, None]`` (shared (Q, d) + per sample (B, d)); ``split``: the
        same result by a cheaper route (:func:`_split_attention`; training takes it)."""
        q = base[None] + add[:, None]
        if split:
            a = _split_attention(self.agt, base, add, agents, agent_pad)
            m = _split_attention(self.map, base, add, lanes, lane_pad)
        else:
            a = self.agt(q, agents, agents, key_padding_mask=agent_pad, need_weights=False)[0]
            m = self.map(q, lanes, lanes, key_padding_mask=lane_pad, need_weights=False)[0]
        e_agt, e_map = self.norm_agt(q + a), self.norm_map(q + m)
        return self.head(torch.cat([e_agt, e_map], dim=-1)).squeeze(-1)


class DrivingModel(nn.Module):
    def __init__(self, cfg: ModelConfig, vocab: Tensor):
        super().__init__()
        if tuple(vocab.shape) != (cfg.vocab_size, cfg.plan_points, 2):
            raise ConfigError(f"vocabulary has shape {tuple(vocab.shape)}, the model expects "
                              f"({cfg.vocab_size}, {cfg.plan_points}, 2)")
        self.cfg = cfg
        d = cfg.d_model
        self.register_buffer("vocab", vocab.float().clone())
        # -- scene encoder
        self.ego_in = mlp(cfg.ego_features + cfg.commands, cfg.ffn, d)
        self.agent_in = mlp(cfg.agent_features + 2, cfg.ffn, d)
        self.slot = nn.Parameter(torch.randn(cfg.n_agents, d) * 0.02)
        self.lane_in = mlp(cfg.lane_points * 2 + cfg.lane_features, cfg.ffn, d)
        layer = nn.TransformerEncoderLayer(d, cfg.heads, cfg.ffn, dropout=0.0, batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.encoder_layers, enable_nested_tensor=False)
        self.enc_norm = nn.LayerNorm(d)
        # -- perception heads
        self.det_head = mlp(d, cfg.ffn, DET_FEATURES + 1)
        self.pred_head = mlp(d, cfg.ffn, cfg.modes * (cfg.plan_points * 2 + 1))
        # -- trajectory branch
        self.traj_embed = nn.Parameter(torch.randn(cfg.vocab_size, d) * 0.02)
        self.traj_cmd = mlp(cfg.commands, cfg.ffn, d)
        self.traj_pos = mlp(cfg.plan_points * 2 * 12, cfg.ffn, d)
        self.traj_fuse = Fuse(cfg)
        # -- control branch
        self.ctrl_embed = nn.Parameter(torch.randn(sum(CONTROL_GROUPS), d) * 0.02)
        self.ctrl_cmd = mlp(cfg.commands, cfg.ffn, d)
        self.ctrl_fuse = Fuse(cfg)

    @staticmethod
    def _scale_agents(a: Tensor) -> Tensor:
        scale = a.new_tensor([POS_SCALE, POS_SCALE, SPEED_SCALE, SPEED_SCALE, 1, 1, 5, 2, 1, 1])
        return a / scale

    def encode(self, obs: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Agent tokens (ego first) with padding mask, map tokens with padding mask."""
        cfg = self.cfg
        agents, lanes, attrs = obs["agents"], obs["lanes"], obs["lane_attrs"]
        extra = [1.0] * (cfg.ego_features - 3)  # the siren flag, when the observation has it
        ego = obs["ego"] / obs["ego"].new_tensor([SPEED_SCALE, 5.0, 1.0, *extra])
        if not cfg.ego_action_inputs:
            ego = ego * ego.new_tensor([1.0, 0.0, 0.0, *extra])
        b = agents.shape[0]
        ego_tok = self.ego_in(torch.cat([ego, obs["command"]], dim=-1))[:, None]
        # relative velocity to the ego (which drives along +x at its speed): closing speed is
        # what braking depends on, so hand it over rather than have attention subtract tokens
        rel = (agents[..., 2:4] - torch.stack([obs["ego"][:, :1], torch.zeros_like(obs["ego"][:, :1])], -1)) / SPEED_SCALE
        agent_tok = self.agent_in(torch.cat([self._scale_agents(agents), rel * agents[..., -1:]], -1)) + self.slot
        attr_scale = attrs.new_ones(cfg.lane_features)
        attr_scale[1] = SPEED_SCALE
        attr_scale[-2:] = POS_SCALE
        lane_tok = self.lane_in(torch.cat([(lanes / POS_SCALE).flatten(2), attrs / attr_scale], dim=-1))
        agent_pad = torch.cat([agents.new_zeros(b, 1, dtype=torch.bool), agents[..., -1] < 0.5], dim=1)
        lane_pad = attrs[..., 0] < 0.5
        # an empty map still needs one key for attention: the first lane slot is never masked
        lane_pad = lane_pad & ~(lane_pad.all(dim=1, keepdim=True) & (torch.arange(cfg.n_lanes, device=lanes.device) == 0))
        x = torch.cat([ego_tok, agent_tok, lane_tok], dim=1)
        pad = torch.cat([agent_pad, lane_pad], dim=1)
        x = self.enc_norm(self.encoder(x, src_key_padding_mask=pad))
        n = 1 + cfg.n_agents
        return x[:, :n], agent_pad, x[:, n:], lane_pad

    def traj_positions(self) -> Tensor:
        """``MLP(posenc(V_k))``, the vocabulary's part of the trajectory queries ``(K, d)``: it depends
        on the weights only, so inference computes it once per weight version."""
        return self.traj_pos(posenc(self.vocab.flatten(1) / POS_SCALE))

    def forward(self, obs: dict[str, Tensor], heads: bool = True, traj_pos: Tensor | None = None,
                split_queries: bool = False) -> ModelOutput:
        """``heads=False`` skips the perception heads (post-optimisation and driving need none);
        ``traj_pos``: :meth:`traj_positions` computed before for these weights. Neither changes the
        branches' outputs by a bit. ``split_queries``: project each branch's shared queries and its
        per-sample command part apart (:func:`_split_attention`) — the same outputs up to float
        rounding, ~1.1x the training samples/s (`python -m benchmarks.learner`); inference keeps the reference route, so that its
        decisions stay bit-identical to those recorded before."""
        cfg = self.cfg
        a_tok, a_pad, m_tok, m_pad = self.encode(obs)
        b = a_tok.shape[0]
        det = pred = pred_logits = None
        if heads:  # perception heads on the agent slots (not the ego token)
            slots = a_tok[:, 1:]
            det = self.det_head(slots)
            pred = self.pred_head(slots).view(b, cfg.n_agents, cfg.modes, cfg.plan_points * 2 + 1)
            pred_logits = pred[..., -1]
            pred = pred[..., :-1].view(b, cfg.n_agents, cfg.modes, cfg.plan_points, 2) * POS_SCALE
        cmd = obs["command"]
        # trajectory branch
        pos = self.traj_positions() if traj_pos is None else traj_pos  # (K, d)
        traj_logits = self.traj_fuse(self.traj_embed + pos, self.traj_cmd(cmd), a_tok, a_pad, m_tok, m_pad, split_queries)
        # control branch
        logits = self.ctrl_fuse(self.ctrl_embed, self.ctrl_cmd(cmd), a_tok, a_pad, m_tok, m_pad, split_queries)
        ctrl = tuple(torch.split(logits, CONTROL_GROUPS, dim=-1))
        return ModelOutput(traj_logits, ctrl, det, pred, pred_logits)
