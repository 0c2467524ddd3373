"""The config validator: every field's rule is in its annotation, and one generic check applies it."""

import dataclasses
import math

import pytest

from takead.config import ConfigError, FollowerConfig, LearnerConfig, RolloutConfig, TakeoverConfig, from_dict, parse_overrides
from takead.presets import Preset, load_preset, preset_names
from takead.validation import Range, field_specs

CLASSES = [c for c in (*(field_specs(Preset)[f.name][0] for f in dataclasses.fields(Preset)), FollowerConfig)
           if dataclasses.is_dataclass(c)]
NUMERIC = [(c, name) for c in CLASSES for name, (kind, _) in field_specs(c).items() if kind in (int, float)]


def test_every_numeric_field_has_a_range():
    """A number with no bounds takes −1 (a negative throttle, port, epoch count): every int and float
    field says what it may be."""
    unbounded = [f"{c.__name__}.{n}" for c, n in NUMERIC if not field_specs(c)[n][1]]
    assert not unbounded, f"numeric fields without a rule: {unbounded}"


@pytest.mark.parametrize("cls,name", [(c, n) for c, n in NUMERIC if field_specs(c)[n][0] is float],
                         ids=lambda x: getattr(x, "__name__", x))
def test_every_float_field_refuses_nan_and_infinity(cls, name):
    for bad in (math.nan, math.inf):
        with pytest.raises(ConfigError, match=rf"{cls.__name__}\.{name} = (nan|inf): must be a finite number"):
            cls(**{name: bad})


@pytest.mark.parametrize("cls,name", NUMERIC, ids=lambda x: getattr(x, "__name__", x))
def test_every_numeric_field_refuses_minus_one_unless_its_range_allows_it(cls, name):
    rules = field_specs(cls)[name][1]
    allowed = all(r(-1) is None for r in rules)
    if allowed:
        cls(**{name: -1})
    else:
        with pytest.raises(ConfigError, match=rf"{cls.__name__}\.{name} = -1: "):
            cls(**{name: -1})


def test_messages_name_the_class_field_value_and_rule():
    cases = [
        (lambda: TakeoverConfig(duration=0), "TakeoverConfig.duration = 0: must be > 0"),
        (lambda: TakeoverConfig(pre_window=4), "TakeoverConfig.pre_window = 4: must be in [0, 3] s"),
        (lambda: FollowerConfig(max_throttle=1.5), "FollowerConfig.max_throttle = 1.5: must be in (0, 1]"),
        (lambda: FollowerConfig(brake_model="soft"), "FollowerConfig.brake_model = 'soft': must be graded or binary"),
        (lambda: RolloutConfig(scenarios=("merge", 3)), "RolloutConfig.scenarios = ('merge', 3): must be a list of strings"),
        (lambda: RolloutConfig(scene=1), "RolloutConfig.scene = 1: must be true or false, got int"),
        (lambda: RolloutConfig(envs=2.0), "RolloutConfig.envs = 2.0: must be an integer, got float"),
        (lambda: RolloutConfig(resource="GPU"), "RolloutConfig.resource = 'GPU': must be a custom resource name"),
    ]
    for make, msg in cases:
        with pytest.raises(ConfigError) as err:
            make()
        assert str(err.value).startswith(msg), (str(err.value), msg)


def test_from_dict_names_the_path_and_coerces_what_yaml_reads_as_strings():
    with pytest.raises(ConfigError, match=r"^run\.takeover\.duration = 'x': must be a number, got str$"):
        from_dict(Preset, {"takeover": {"duration": "x"}}, "run")
    with pytest.raises(ConfigError, match=r"^run\.policy\.follower\.lookahead = nan: must be a finite number$"):
        from_dict(Preset, {"policy": {"follower": {"lookahead": "nan"}}}, "run")
    p = from_dict(Preset, {"learner": {"dagger_lr": "1e-5"}, "rollout": {"scenarios": ["merge"]}})
    assert p.learner.dagger_lr == 1e-5 and p.rollout.scenarios == ("merge",)


def test_range_messages_read_as_intervals():
    assert Range(ge=0).describe() == "must be >= 0"
    assert Range(gt=0, le=1).describe() == "must be in (0, 1]"
    assert Range(ge=0, lt=1).describe() == "must be in [0, 1)"
    assert Range(lt=65536).describe() == "must be < 65,536"


@pytest.mark.parametrize("name", preset_names())
def test_every_shipped_preset_is_valid(name):
    assert isinstance(load_preset(name), Preset)


def test_config_show_prints_each_fields_rule_beside_its_help():
    from takead.config_doc import to_yaml

    text = to_yaml(load_preset("smoke"))
    assert "(must be in [0, 1])\n    share: 0.0" in text and "(must be graded or binary)" in text


def test_a_set_value_that_is_not_yaml_and_a_section_that_is_not_a_mapping_are_refused_by_name():
    with pytest.raises(ConfigError, match=r"""--set "learner.seed='x": the value is not valid YAML"""):
        parse_overrides(["learner.seed='x"])
    with pytest.raises(ConfigError, match=r"run\.json: learner: expected a mapping of fields, got list"):
        from_dict(LearnerConfig, [1, 2], "run.json: learner")


def test_a_preset_cannot_set_the_models_input_sizes_which_come_from_the_observation():
    from takead.presets import load_preset

    with pytest.raises(ConfigError, match=r"preset smoke.model.n_agents: the model's input sizes .* come from the observation"):
        load_preset("smoke", ["model.n_agents=8"])
    assert load_preset("smoke", ["model.d_model=32"]).model.d_model == 32  # its other sizes are the preset's
