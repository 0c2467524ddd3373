"""Declarative validation of the config dataclasses.

Each field's rule is written once, in its annotation, beside its docstring::

    duration: Annotated[float, Range(gt=0)] = 2.0
    mode: Annotated[str, OneOf("hybrid", "trajectory", "control")] = "hybrid"

:func:`validate` (called by every config's ``__post_init__``) checks each field's type from its
annotation (``bool``, ``int``, ``float`` — always finite —, ``str``, ``tuple[str, ...]``, a nested
config) and then its rules, and raises :class:`ConfigError` naming the class, the field and the
value. :func:`type_error` is the same type check for a value not yet in a dataclass (``from_dict``
names the path the user typed).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

from takead.errors import InputError


class ConfigError(InputError):
    """A configuration value is missing, unknown or out of range."""


def _num(x: float) -> str:
    return f"{x:,g}" if abs(x) >= 10_000 else f"{x:g}"


@dataclass(frozen=True)
class Range:
    """A number within bounds: ``ge``/``gt`` below, ``le``/``lt`` above (any may be left out);
    ``why`` replaces the generated message ("must be >= 0", "must be in (0, 1]")."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    why: str = ""

    def __call__(self, v: Any) -> str | None:
        ok = ((self.ge is None or v >= self.ge) and (self.gt is None or v > self.gt)
              and (self.le is None or v <= self.le) and (self.lt is None or v < self.lt))
        return None if ok else self.why or self.describe()

    def describe(self) -> str:
        lo, lo_open = (self.gt, True) if self.gt is not None else (self.ge, False)
        hi, hi_open = (self.lt, True) if self.lt is not None else (self.le, False)
        if lo is not None and hi is not None:
            return f"must be in {'(' if lo_open else '['}{_num(lo)}, {_num(hi)}{')' if hi_open else ']'}"
        if lo is not None:
            return f"must be {'>' if lo_open else '>='} {_num(lo)}"
        return f"must be {'<' if hi_open else '<='} {_num(hi)}"


@dataclass(frozen=True)
class OneOf:
    """One of the listed values."""

    choices: tuple

    def __init__(self, *choices: Any) -> None:
        object.__setattr__(self, "choices", tuple(choices))

    def __call__(self, v: Any) -> str | None:
        return None if v in self.choices else self.describe()

    def describe(self) -> str:
        if len(self.choices) == 2:
            return f"must be {self.choices[0]} or {self.choices[1]}"
        return f"must be one of {self.choices}"


@dataclass(frozen=True)
class Check:
    """Any other rule: ``test(value)`` must hold, else ``why``."""

    test: Callable[[Any], bool]
    why: str

    def __call__(self, v: Any) -> str | None:
        return None if self.test(v) else self.why

    def describe(self) -> str:
        return self.why


Rule = Range | OneOf | Check

_KINDS = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
_PLURALS = {bool: "booleans", int: "integers", float: "numbers", str: "strings"}


def type_error(value: Any, kind: Any) -> str | None:
    """Why ``value`` is not of the annotated type ``kind`` (None if it is). Booleans are not numbers,
    integers are numbers, numbers are finite, a tuple field holds a tuple of its element type."""
    if kind is bool:
        ok = isinstance(value, bool)
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return None if math.isfinite(value) else "must be a finite number"
        ok = False
    elif kind is str:
        ok = isinstance(value, str)
    elif typing.get_origin(kind) is tuple:
        elem = typing.get_args(kind)[0]
        if not isinstance(value, tuple) or any(type_error(x, elem) for x in value):
            return f"must be a list of {_PLURALS.get(elem, elem.__name__)}"
        return None
    elif dataclasses.is_dataclass(kind):
        ok = isinstance(value, kind)
        if not ok:
            return f"must be a {kind.__name__} (a mapping of its fields)"
    else:
        raise TypeError(f"no type check for annotation {kind!r}")
    return None if ok else f"must be {_KINDS[kind]}, got {type(value).__name__}"


@cache
def field_specs(cls: type) -> dict[str, tuple[Any, tuple[Rule, ...]]]:
    """``{field: (type, rules)}`` of a config dataclass, from its annotations."""
    out = {}
    for name, hint in typing.get_type_hints(cls, include_extras=True).items():
        if typing.get_origin(hint) is typing.Annotated:
            kind, *rules = typing.get_args(hint)
        else:
            kind, rules = hint, []
        out[name] = (kind, tuple(rules))
    return out


def describe(cls: type, name: str) -> str:
    """The rules of field ``name`` of ``cls`` in words ("must be in (0, 1]"; empty if none)."""
    return "; ".join(r.describe() for r in field_specs(cls)[name][1])


def validate(obj: Any) -> None:
    """Check every field of the config dataclass ``obj`` against its annotation; the first
    violation raises :class:`ConfigError` ("TakeoverConfig.duration = -1: must be > 0")."""
    cls = type(obj).__name__
    for name, (kind, rules) in field_specs(type(obj)).items():
        v = getattr(obj, name)
        why = type_error(v, kind)
        for rule in rules if why is None else ():
            why = rule(v)
            if why:
                break
        if why:
            raise ConfigError(f"{cls}.{name} = {v!r}: {why}")
