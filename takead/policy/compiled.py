"""The driving branches compiled for ONNX Runtime (``policy.backend=onnx``).

Driving needs the two branches only (no perception heads). :class:`Branches` is that inference
path as a module — observation tensors in, the four log-probability tables out — and
:class:`OnnxBranches` exports it (the weights of one version baked in, the vocabulary's query
part folded to a constant, the batch dimension dynamic) and runs it in an ONNX Runtime session
with as many threads as torch uses. New weights mean a new export: :class:`PolicyNet` asks for
one when it loads a new version.

The export is the TorchScript-based ``torch.onnx.export(dynamo=False)``: on this model it takes
seconds where the ``torch.export`` path takes half a minute, and its graph is as fast. Outputs
match eager PyTorch to float rounding (``tests/test_compiled.py`` pins ≤ 1e-4 in log-probability
and the same top-1 choices on recorded observations).
"""

from __future__ import annotations

import hashlib
import io
import warnings
from collections import OrderedDict

import numpy as np
import torch
from torch import Tensor, nn

from takead.data.schema import OBS_KEYS
from takead.policy.model import DrivingModel, control_log_probs

OUTPUTS = ("traj", "throttle", "brake", "steer")


class Branches(nn.Module):
    """``DrivingModel`` without its perception heads: observations → (trajectory, throttle,
    brake, steer) log-probabilities, each ``(B, n)``."""

    def __init__(self, model: DrivingModel):
        super().__init__()
        self.model = model

    def forward(self, agents: Tensor, lanes: Tensor, lane_attrs: Tensor, ego: Tensor, command: Tensor) -> tuple[Tensor, ...]:
        obs = {"agents": agents, "lanes": lanes, "lane_attrs": lane_attrs, "ego": ego, "command": command}
        out = self.model(obs, heads=False)
        return (stable_trajectory_log_probs(out.traj_logits), *control_log_probs(out.ctrl_logits))


def stable_trajectory_log_probs(traj_logits: Tensor) -> Tensor:
    """:func:`~takead.policy.model.trajectory_log_probs` in operators that stay exact in ONNX: its
    ``logsigmoid`` exports as ``log(sigmoid(x))``, which is -inf below x ≈ -88 and coarse well
    before; ``min(x, 0) - log(1 + exp(-|x|))`` is the same function without the underflow."""
    s = torch.clamp(traj_logits, max=0.0) - torch.log(1.0 + torch.exp(-traj_logits.abs()))
    m = s.max(dim=-1, keepdim=True).values
    return s - m - torch.log(torch.exp(s - m).sum(dim=-1, keepdim=True))


def export_onnx(model: DrivingModel) -> bytes:
    """The branches of ``model`` as an ONNX graph (its current weights baked in)."""
    cfg = model.cfg
    buf = io.BytesIO()
    was_training = model.training
    model.eval()
    # traced with grad on: under no_grad/inference_mode the encoder takes a fused kernel ONNX lacks
    with torch.inference_mode(False), torch.enable_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
        example = (torch.zeros(1, cfg.n_agents, cfg.agent_features), torch.zeros(1, cfg.n_lanes, cfg.lane_points, 2),
                   torch.zeros(1, cfg.n_lanes, cfg.lane_features), torch.zeros(1, cfg.ego_features),
                   torch.zeros(1, cfg.commands))
        try:
            torch.onnx.export(Branches(model), example, buf, dynamo=False, input_names=list(OBS_KEYS),
                              output_names=list(OUTPUTS), dynamic_axes={k: {0: "batch"} for k in (*OBS_KEYS, *OUTPUTS)},
                              opset_version=18)
        finally:
            model.train(was_training)
    return buf.getvalue()


def fingerprint(model: DrivingModel) -> str:
    """A digest of every weight and buffer (the export depends on nothing else)."""
    h = hashlib.blake2b(digest_size=16)
    for name, t in model.state_dict().items():
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


_SESSIONS: OrderedDict[tuple[str, int], OnnxBranches] = OrderedDict()


def onnx_branches(model: DrivingModel) -> OnnxBranches:
    """The compiled branches of ``model``'s current weights, exported once per process: evaluation
    builds its policy afresh for every route, and the same weights must not be exported again."""
    key = (fingerprint(model), torch.get_num_threads())
    if key not in _SESSIONS:
        _SESSIONS[key] = OnnxBranches(model)
        while len(_SESSIONS) > 2:
            _SESSIONS.popitem(last=False)
    _SESSIONS.move_to_end(key)
    return _SESSIONS[key]


class OnnxBranches:
    """An ONNX Runtime session running :class:`Branches` for one weight version."""

    def __init__(self, model: DrivingModel, threads: int | None = None):
        import onnxruntime as ort  # lazy: loaded only with policy.backend=onnx

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads or torch.get_num_threads()
        opts.inter_op_num_threads = 1
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3
        self.session = ort.InferenceSession(export_onnx(model), opts, providers=["CPUExecutionProvider"])

    def __call__(self, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
        """Stacked float32 observations → the four log-probability tables."""
        return tuple(self.session.run(list(OUTPUTS), {k: obs[k] for k in OBS_KEYS}))
