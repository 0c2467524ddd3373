"""The rules most config fields share, and building a config from a dict (YAML preset, ``--set``): unknown
keys and wrong types are refused by the path the user typed."""

from __future__ import annotations

import dataclasses
import typing
from typing import Annotated, Any, TypeVar

import yaml

from takead.validation import Check, ConfigError, Range, field_specs, type_error

__all__ = ["ConfigError", "check_field", "from_dict", "parse_overrides"]
T = TypeVar("T")
# the rules most fields share, by name
Positive = Annotated[float, Range(gt=0)]
NonNegative = Annotated[float, Range(ge=0)]
Share = Annotated[float, Range(ge=0, le=1)]
AtLeastOne = Annotated[int, Range(ge=1)]
Count = Annotated[int, Range(ge=0)]
DEVICE = Check(lambda d: d == "auto" or d.startswith(("cpu", "cuda", "mps")), "must be auto, cpu, cuda[:i] or mps")
"""Where torch runs: ``auto`` (a GPU when present, else the CPU), ``cpu``, ``cuda``, ``cuda:1``, ``mps``."""
SEED_BASE = Range(ge=401_000, lt=1_000_000, why="must be a rollout training seed (401,000 <= seed < 1,000,000: below "
                  "are the demonstrations' seeds and the validation split's, takead.scenarios.VAL_SEED_END)")


def from_dict(cls: type[T], data: dict[str, Any] | None, where: str = "") -> T:
    """Build the frozen dataclass ``cls`` from ``data``, refusing unknown keys and wrong types by the
    path the user typed (``pretrain.batch_size = 64.5: must be an integer, got float``); the ranges
    are checked by the class itself."""
    where = where or cls.__name__
    if data is not None and not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping of fields, got {type(data).__name__} {data!r:.60}")
    data = dict(data or {})
    specs = field_specs(cls)
    unknown = sorted(set(data) - set(specs))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known keys: {sorted(specs)}")
    kwargs = {}
    for name, value in data.items():
        kind = specs[name][0]
        if dataclasses.is_dataclass(kind) and isinstance(value, dict):
            value = from_dict(kind, value, f"{where}.{name}")
        elif typing.get_origin(kind) is tuple and isinstance(value, list):
            value = tuple(value)
        elif kind is float and isinstance(value, str):  # YAML 1.1 reads 1e-5 as a string
            try:
                value = float(value)
            except ValueError:
                pass
        why = type_error(value, kind)
        if why:
            raise ConfigError(f"{where}.{name} = {value!r}: {why}")
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except ConfigError as exc:  # a rule of the class's own, named by the path the user typed
        text = str(exc)
        if where != cls.__name__ and text.startswith(f"{cls.__name__}."):
            raise ConfigError(f"{where}.{text.removeprefix(cls.__name__ + '.')}") from None
        raise


def parse_overrides(items: list[str], what: str = "--set") -> dict:
    """``["a.b=1", "c=x"]`` → ``{"a": {"b": 1}, "c": "x"}``; values parsed as YAML (``1e-5`` a number)."""

    out: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"{what} {item!r}: expected section.field=value")
        *parents, leaf = key.split(".")
        node = out
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"{what} {item!r}: {p!r} is a value, not a section")
        try:
            parsed = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{what} {item!r}: the value is not valid YAML ({str(exc).splitlines()[0]})") from None
        if isinstance(parsed, str):  # YAML 1.1 reads 1e-5 as a string; a number is meant
            try:
                parsed = float(parsed) if any(c in parsed for c in ".eE") else int(parsed)
            except ValueError:
                pass
        node[leaf] = parsed
    return out


def check_field(cond: bool, cls: str, name: str, value: Any, why: str) -> None:
    """A rule between fields (one field's rules are in its annotation)."""
    if not cond:
        raise ConfigError(f"{cls}.{name} = {value!r}: {why}")
