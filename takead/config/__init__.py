"""Configuration: frozen dataclasses with docstring help, validated on construction, one module per
part of the system (``fields``: the shared rules and building a config from a dict; ``acting``,
``driving``, ``optimisation``, ``rounds``: the sections of a preset).

Every field can be overridden from a dict (YAML preset, CLI ``--set key=value``); unknown keys
and out-of-range values raise :class:`ConfigError` naming the field.
"""

from takead.config.acting import DemoConfig, ExpertConfig, NoiseConfig, ObservationConfig, RolloutConfig, TakeoverConfig
from takead.config.driving import BACKENDS, ENSEMBLES, MODES, FollowerConfig, ModelConfig, PolicyConfig
from takead.config.fields import (
    DEVICE,
    SEED_BASE,
    AtLeastOne,
    ConfigError,
    Count,
    NonNegative,
    Positive,
    Share,
    check_field,
    from_dict,
    parse_overrides,
)
from takead.config.optimisation import LearnerConfig, PretrainConfig, TrainingConfig
from takead.config.rounds import RunConfig

__all__ = [
    "AtLeastOne", "BACKENDS", "ConfigError", "Count", "DEVICE", "DemoConfig", "ENSEMBLES",
    "ExpertConfig", "FollowerConfig", "LearnerConfig", "MODES", "ModelConfig", "NoiseConfig",
    "NonNegative", "ObservationConfig", "PolicyConfig", "Positive", "PretrainConfig",
    "RolloutConfig", "RunConfig", "SEED_BASE", "Share", "TakeoverConfig", "TrainingConfig",
    "check_field", "from_dict", "parse_overrides",
]
