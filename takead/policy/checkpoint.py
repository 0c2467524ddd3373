"""Checkpoints: a directory of safetensors weights, the vocabulary and a JSON config.

    CKPT_DIR/model.safetensors   every parameter and buffer except the vocabulary
    CKPT_DIR/vocab.safetensors   ``centers`` (K, P, 2), the trajectory vocabulary
    CKPT_DIR/config.json         format, model/policy/observation configs, version, SHA-256 of both files

Nothing is unpickled. Loading checks the format, the file hashes (a corrupted or truncated file
is refused by name), and every tensor's name and shape against the model the config describes.
Files are written to temporary names and renamed; ``config.json`` goes last, so a crash while
saving leaves a directory that is refused, never one that loads wrong weights.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_bytes
from safetensors.torch import load_file, save, save_file

from takead.config import ConfigError, ModelConfig, ObservationConfig, from_dict
from takead.data.schema import SampleSchema
from takead.errors import InputError
from takead.io import atomic_path
from takead.policy.model import DrivingModel

FORMAT = "takead-checkpoint"
FORMAT_VERSION = 1
WEIGHTS, VOCAB, CONFIG = "model.safetensors", "vocab.safetensors", "config.json"


class CheckpointError(InputError):
    """A checkpoint that is missing, corrupt, or does not match its config."""


@dataclass
class Checkpoint:
    model: DrivingModel
    observation: ObservationConfig
    policy: dict = field(default_factory=dict)  # PolicyConfig fields (validated by the policy)
    version: int = 0
    meta: dict = field(default_factory=dict)  # free-form: training metrics, data, time

    def replay_schema(self) -> SampleSchema:
        """The schema of every sample this checkpoint's rollouts record (the store checks against it)."""
        from takead.data.replay_schema import replay_schema  # lazy: the perception layer, only where samples are

        return replay_schema(self.observation, self.model.cfg.vocab_size, self.model.cfg.plan_points)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def state_without_vocab(model: DrivingModel) -> dict[str, torch.Tensor]:
    return {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items() if k != "vocab"}


def save_checkpoint(directory: str | Path, ckpt: Checkpoint) -> Path:
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    weights = state_without_vocab(ckpt.model)
    with atomic_path(d / WEIGHTS) as tmp:
        save_file(weights, str(tmp), metadata={"format": FORMAT})
    with atomic_path(d / VOCAB) as tmp:
        save_file({"centers": ckpt.model.vocab.detach().cpu().contiguous()}, str(tmp))
    doc = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "version": int(ckpt.version),
        "model": asdict(ckpt.model.cfg), "observation": asdict(ckpt.observation), "policy": dict(ckpt.policy),
        "files": {WEIGHTS: _sha256(d / WEIGHTS), VOCAB: _sha256(d / VOCAB)}, "meta": ckpt.meta,
    }
    with atomic_path(d / CONFIG) as tmp:
        tmp.write_text(json.dumps(doc, indent=1, sort_keys=True))
    return d


def read_config(directory: str | Path) -> dict:
    path = Path(directory) / CONFIG
    if not path.is_file():
        raise CheckpointError(f"{directory}: not a checkpoint directory (no {CONFIG})")
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise CheckpointError(f"{path}: format is {doc.get('format') if isinstance(doc, dict) else doc!r}, expected {FORMAT!r}")
    if doc.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: format_version {doc.get('format_version')!r}, this takead reads {FORMAT_VERSION}")
    check_kinds(doc, str(path))
    return doc


def check_kinds(doc: dict, where: str) -> None:
    """The optional entries of a checkpoint config have the kind their readers expect."""
    version = doc.get("version", 0)
    if not isinstance(version, int) or isinstance(version, bool):
        raise CheckpointError(f"{where}: version must be an integer, got {version!r}")
    for key in ("files", "policy", "meta"):
        if not isinstance(doc.get(key, {}), dict):
            raise CheckpointError(f"{where}: {key} must be a JSON object, got {doc.get(key)!r:.60}")
    if not all(isinstance(h, str) for h in doc.get("files", {}).values()):
        raise CheckpointError(f"{where}: files must map each file name to its SHA-256 (a string)")


def _load_tensors(path: Path, want_hash: str | None) -> dict[str, torch.Tensor]:
    if not path.is_file():
        raise CheckpointError(f"{path}: missing")
    if want_hash is not None and _sha256(path) != want_hash:
        raise CheckpointError(f"{path}: SHA-256 does not match {CONFIG} (corrupt, truncated or replaced)")
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: unreadable safetensors file ({exc})") from None


def check_state(model: torch.nn.Module, state: dict[str, torch.Tensor], where: str) -> None:
    """Refuse missing, unexpected or mis-shaped tensors, naming the first few."""
    want = {k: tuple(v.shape) for k, v in model.state_dict().items() if k != "vocab"}
    got = {k: tuple(v.shape) for k, v in state.items()}
    missing, unexpected = sorted(set(want) - set(got)), sorted(set(got) - set(want))
    shape = sorted(k for k in set(want) & set(got) if want[k] != got[k])
    problems = []
    if missing:
        problems.append(f"missing {missing[:5]}")
    if unexpected:
        problems.append(f"unexpected {unexpected[:5]}")
    if shape:
        problems.append("shape mismatch " + ", ".join(f"{k}: file {got[k]} vs config {want[k]}" for k in shape[:5]))
    if problems:
        raise CheckpointError(f"{where}: weights do not match the model of its config: " + "; ".join(problems))


V1_OBSERVATION = {"siren_range": 0.0}
"""Observation fields added after v1, with the value a checkpoint that lacks them was trained with."""


def stored_observation(doc, where: str) -> ObservationConfig:
    """A checkpoint's observation config; fields it predates get their v1 value, not today's default."""
    if isinstance(doc, dict):
        doc = {**V1_OBSERVATION, **doc}
    return from_dict(ObservationConfig, doc, where)


def load_checkpoint(directory: str | Path, device: str | torch.device = "cpu") -> Checkpoint:
    d = Path(directory)
    doc = read_config(d)
    files = doc.get("files", {})
    try:
        model_cfg = from_dict(ModelConfig, doc.get("model"), f"{d / CONFIG}: model")
        obs_cfg = stored_observation(doc.get("observation"), f"{d / CONFIG}: observation")
    except ConfigError as exc:
        raise CheckpointError(str(exc)) from None
    vocab = _load_tensors(d / VOCAB, files.get(VOCAB))
    if set(vocab) != {"centers"}:
        raise CheckpointError(f"{d / VOCAB}: expected one tensor 'centers', found {sorted(vocab)}")
    try:
        model = DrivingModel(model_cfg, vocab["centers"])
    except ConfigError as exc:
        raise CheckpointError(f"{d / VOCAB}: {exc}") from None
    state = _load_tensors(d / WEIGHTS, files.get(WEIGHTS))
    check_state(model, state, str(d / WEIGHTS))
    model.load_state_dict({**state, "vocab": model.vocab}, strict=True)
    model.to(device).eval()
    return Checkpoint(model, obs_cfg, doc.get("policy", {}), int(doc.get("version", 0)), doc.get("meta", {}))


# -- in memory, for the object store (bytes only: nothing pickled crosses to the actors) ------------
def pack_checkpoint(ckpt: Checkpoint) -> dict[str, bytes]:
    """``{"config": JSON, "vocab": safetensors, "weights": safetensors}``."""
    doc = {"format": FORMAT, "format_version": FORMAT_VERSION, "version": int(ckpt.version),
           "model": asdict(ckpt.model.cfg), "observation": asdict(ckpt.observation), "policy": dict(ckpt.policy),
           "meta": ckpt.meta}
    return {"config": json.dumps(doc).encode(),
            "vocab": save({"centers": ckpt.model.vocab.detach().cpu().contiguous()}),
            "weights": weights_blob(ckpt.model)}


def weights_blob(model: DrivingModel) -> bytes:
    return save(state_without_vocab(model))


def unpack_checkpoint(blob: dict[str, bytes], device: str | torch.device = "cpu") -> Checkpoint:
    """Inverse of :func:`pack_checkpoint`, with the same checks as :func:`load_checkpoint`."""
    try:
        doc = json.loads(blob["config"])
        vocab, state = load_bytes(blob["vocab"]), load_bytes(blob["weights"])
    except (KeyError, ValueError, SafetensorError) as exc:  # ValueError: bad JSON or not UTF-8 at all
        raise CheckpointError(f"packed checkpoint: unreadable ({type(exc).__name__}: {exc})") from None
    if not isinstance(doc, dict):
        raise CheckpointError(f"packed checkpoint: config must be a JSON object, got {type(doc).__name__}")
    check_kinds(doc, "packed checkpoint")
    if doc.get("format") != FORMAT or doc.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"packed checkpoint: format {doc.get('format')!r} v{doc.get('format_version')!r}")
    try:
        model = DrivingModel(from_dict(ModelConfig, doc["model"], "packed checkpoint: model"), vocab["centers"])
        obs = stored_observation(doc["observation"], "packed checkpoint: observation")
    except (ConfigError, KeyError) as exc:
        raise CheckpointError(str(exc)) from None
    check_state(model, state, "packed checkpoint")
    model.load_state_dict({**state, "vocab": model.vocab}, strict=True)
    return Checkpoint(model.to(device).eval(), obs, doc.get("policy", {}), int(doc.get("version", 0)), doc.get("meta", {}))
