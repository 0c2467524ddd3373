"""Every driving policy by name: the baselines, the privileged expert, and checkpoints.

``--policy`` takes a name of :data:`POLICIES` or a checkpoint directory (``DIR`` or
``DIR?mode=trajectory&creeping=false``). :func:`register_policy` adds a policy; its factory must be
importable by name (a class or module-level function) so that Ray workers can build it too.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from actors.expert import BinnedExpertPolicy, ExpertPolicy
from takead.baselines import ConstantPolicy, IDMPolicy
from takead.errors import InputError
from takead.policy import Policy, PolicySpec, checkpoint_policy, is_checkpoint

POLICIES: dict[str, Callable[[], Policy]] = {
    "idm": IDMPolicy, "constant": ConstantPolicy, "expert": ExpertPolicy, "expert-binned": BinnedExpertPolicy}


def register_policy(name: str, factory: Callable[[], Policy]) -> None:
    POLICIES[name] = factory


def policy_spec(spec: str) -> PolicySpec:
    """The :class:`PolicySpec` of a name in :data:`POLICIES` or of a checkpoint directory."""
    if is_checkpoint(spec):
        return checkpoint_policy(spec)
    if spec in POLICIES:
        return PolicySpec(spec, POLICIES[spec])
    path = spec.partition("?")[0]
    if "/" in path or Path(path).exists():  # meant as a checkpoint, not as a name
        why = "it has no config.json" if Path(path).is_dir() else "no such directory"
        raise InputError(f"--policy {spec!r}: not a checkpoint directory ({why})")
    raise InputError(f"unknown policy {spec!r}; known: {', '.join(POLICIES)}, or a checkpoint directory")


def make_policy(spec: str) -> Policy:
    return policy_spec(spec).make()
