"""Every driving policy by name: the baselines, the privileged expert, and checkpoints.

``--policy`` takes a name of :data:`POLICIES`, a checkpoint directory (``DIR`` or
``DIR?mode=trajectory&creeping=false``), ``module.path:factory`` (any importable class or function
returning a :class:`takead.policy.Policy`), or the name of an installed package's policy (entry-point
group :data:`ENTRY_POINTS`). Every factory is pickled by reference, so it must be importable by
name (a class or module-level function) for Ray workers to build it too.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from importlib.metadata import entry_points
from pathlib import Path

from takead.actors.expert import BinnedExpertPolicy, ExpertPolicy
from takead.baselines import ConstantPolicy, IDMPolicy
from takead.errors import InputError
from takead.policy import Policy, PolicySpec, checkpoint_policy, is_checkpoint

POLICIES: dict[str, Callable[[], Policy]] = {
    "idm": IDMPolicy, "constant": ConstantPolicy, "expert": ExpertPolicy, "expert-binned": BinnedExpertPolicy}


ENTRY_POINTS = "takead.policies"
"""Entry-point group of installed packages' policies: ``[project.entry-points."takead.policies"]
mypolicy = "mypkg.policies:MyPolicy"`` makes ``--policy mypolicy`` work everywhere."""


def _entry_points() -> dict:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINTS)}


def _import_factory(spec: str) -> Callable[[], Policy]:
    """``module.path:factory`` (gymnasium's ``module:id`` form): the factory, imported here."""

    module, _, attr = spec.partition(":")
    try:
        factory = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise InputError(f"--policy {spec!r}: cannot import {attr!r} from {module!r} ({exc})") from None
    if not callable(factory):
        raise InputError(f"--policy {spec!r}: {attr!r} is not a class or function that builds a policy")
    return factory


def policy_spec(spec: str) -> PolicySpec:
    """The :class:`PolicySpec` of a name in :data:`POLICIES` or of a checkpoint directory."""
    if is_checkpoint(spec):
        return checkpoint_policy(spec)
    if spec in POLICIES:
        return PolicySpec(spec, POLICIES[spec])
    if spec in (plugins := _entry_points()):
        return PolicySpec(spec, plugins[spec].load())
    if ":" in spec and "/" not in spec:
        return PolicySpec(spec, _import_factory(spec))
    path = spec.partition("?")[0]
    if "/" in path or Path(path).exists():  # meant as a checkpoint, not as a name
        why = "it has no config.json" if Path(path).is_dir() else "no such directory"
        raise InputError(f"--policy {spec!r}: not a checkpoint directory ({why})")
    known = ", ".join([*POLICIES, *_entry_points()])
    raise InputError(f"unknown policy {spec!r}; known: {known}, a checkpoint directory, or module.path:factory")


def make_policy(spec: str) -> Policy:
    return policy_spec(spec).make()
