"""Presets: YAML files of config sections (``smoke``, ``default``, ``paper``), every field
overridable with ``--set section.field=value``.

A preset is a name (``takead/presets/<name>.yaml``) or a path to a YAML file. Sections map to
frozen dataclasses; unknown sections, keys and bad values are refused by name.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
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


# The paper's post-optimisation (Algorithm 1, Sec. III-C) where a preset may deviate from it: the
# takeover triggers and what a round records (``takeover``), the learner (``learner``, its dataclass
# defaults are the paper's values), and collection only on the scenario types the previous round
# scored below 60 DS. Budgets (rounds, samples per round, actors, model size) stay the preset's.
PAPER_POST: dict[str, object] = {"takeover": TakeoverConfig(), "learner": LearnerConfig(),
                                 "run.collect_below": 60.0}
NOT_PAPER = ("seed", "device")  # per run, not settings of the method


def paper_post_overrides(preset: Preset) -> list[str]:
    """``--set`` overrides turning ``preset``'s post-optimisation into the paper's (``PAPER_POST``):
    one per field that differs, so ``takead-paper`` stays the paper's row whatever the project's
    defaults become, and its ``run.json`` lists exactly what was changed back."""
    out = []
    for key, paper in PAPER_POST.items():
        if isinstance(paper, (TakeoverConfig, LearnerConfig)):
            mine = getattr(preset, key)
            for f in fields(paper):
                if f.name not in NOT_PAPER and getattr(mine, f.name) != getattr(paper, f.name):
                    out.append(f"{key}.{f.name}={_yaml_value(getattr(paper, f.name))}")
        else:
            section, name = key.split(".")
            if getattr(getattr(preset, section), name) != paper:
                out.append(f"{key}={_yaml_value(paper)}")
    return out


def _yaml_value(v) -> str:
    return "true" if v is True else "false" if v is False else repr(v) if isinstance(v, str) else str(v)
