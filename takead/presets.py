"""Presets: YAML files of config sections, every field overridable with ``--set section.field=value``.

Named by what the run learns from: ``takead`` (takeover segments only: the method, the main job),
``dagger-all`` (every state labelled: the oracle reference), ``paper`` (the paper's settings),
``smoke`` (tiny budgets); ``default`` is an alias of ``takead``.

A preset is a name (``takead/presets/<name>.yaml``) or a path to a YAML file. Its first comment line
says what it is (``name: one line``); ``extends: OTHER`` starts from preset OTHER's sections. Sections
map to frozen dataclasses; unknown sections, keys and bad values are refused by name.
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
from takead.config.driving import INPUT_FIELDS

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


def preset_summary(name: str) -> str:
    """The one line a preset file's first comment gives (after ``name:``)."""
    first = (PRESET_DIR / f"{name}.yaml").read_text().split("\n", 1)[0]
    return first.lstrip("# ").removeprefix(f"{name}:").strip()


def _path(name: str) -> Path:
    path = Path(name) if name.endswith((".yaml", ".yml")) else PRESET_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ConfigError(f"preset {name!r}: no such file {path}; presets: {', '.join(preset_names())}")
    return path


def _read(name: str, seen: tuple[str, ...] = ()) -> dict:
    """A preset's sections, its ``extends`` chain merged underneath."""
    path = _path(name)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: must be a mapping of sections, got {type(data).__name__}")
    base = data.pop("extends", None)
    if base is None:
        return data
    if not isinstance(base, str) or base.endswith((".yaml", ".yml")):
        raise ConfigError(f"{path}: extends = {base!r}: must name a preset ({', '.join(preset_names())})")
    if base in seen:
        raise ConfigError(f"{path}: extends {base!r}, which extends it back ({' -> '.join((*seen, base))})")
    return _merge(_read(base, (*seen, base)), data)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_preset(name: str = "default", overrides: list[str] | None = None) -> Preset:
    from takead.scenarios import SCENARIOS  # lazy: the scenario suite loads highway-env

    data = _merge(_read(name, (Path(name).stem,)), parse_overrides(overrides or []))
    model = data.get("model")
    inputs = sorted(set(model) & set(INPUT_FIELDS)) if isinstance(model, dict) else []
    if inputs:  # one source: the observation the demonstrations were recorded with
        raise ConfigError(f"preset {_path(name).stem}.model.{inputs[0]}: the model's input sizes "
                          f"({', '.join(INPUT_FIELDS)}) come from the observation, not from a preset")
    preset = from_dict(Preset, data, f"preset {_path(name).stem}")
    unknown = [x for x in preset.rollout.scenarios if x not in SCENARIOS]
    if unknown:  # a rule across modules: checked here, before any process starts
        raise ConfigError(f"preset {_path(name).stem}.rollout.scenarios = {preset.rollout.scenarios}: unknown "
                          f"scenario type(s) {unknown}; known: {', '.join(SCENARIOS)}")
    return preset


def _yaml_value(v) -> str:
    return "true" if v is True else "false" if v is False else repr(v) if isinstance(v, str) else str(v)
