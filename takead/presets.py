"""Presets: YAML files of config sections (``smoke``, ``default``, ``paper``), every field
overridable with ``--set section.field=value``.

A preset is a name (``takead/presets/<name>.yaml``) or a path to a YAML file. Sections map to
frozen dataclasses; unknown sections, keys and bad values are refused by name.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from takead.config import (
    ConfigError,
    DemoConfig,
    ExpertConfig,
    LearnerConfig,
    ModelConfig,
    PolicyConfig,
    PretrainConfig,
    RolloutConfig,
    RunConfig,
    TakeoverConfig,
    from_dict,
    parse_overrides,
)

PRESET_DIR = Path(__file__).parent / "presets"


@dataclass(frozen=True)
class Preset:
    """Everything a run needs, section by section."""

    demos: DemoConfig = field(default_factory=DemoConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    takeover: TakeoverConfig = field(default_factory=TakeoverConfig)
    rollout: RolloutConfig = field(default_factory=RolloutConfig)
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    run: RunConfig = field(default_factory=RunConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    """The privileged expert of the demonstrations and of the rollouts' shadow mode."""


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_preset(name: str = "default", overrides: list[str] | None = None) -> Preset:
    path = Path(name) if name.endswith((".yaml", ".yml")) else PRESET_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ConfigError(f"preset {name!r}: no such file {path}; presets: {', '.join(preset_names())}")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: must be a mapping of sections, got {type(data).__name__}")
    data = _merge(data, parse_overrides(overrides or []))
    return from_dict(Preset, data, f"preset {path.stem}")


def _yaml_value(v) -> str:
    return "true" if v is True else "false" if v is False else repr(v) if isinstance(v, str) else str(v)
