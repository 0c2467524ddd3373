"""TakeAD on highway-env: preference-based post-optimisation of an end-to-end driving policy
from expert takeover data, as a distributed actor-learner system on Ray."""

import importlib.util
import sys
from pathlib import Path

__version__ = "0.1.0"

SUBPACKAGES = ("actors", "learner")
"""Packages kept in the repository's top-level folders: pyproject's ``package-dir`` installs them as
``takead.actors`` and ``takead.learner``."""


def _checkout_subpackages() -> None:
    """Run from a checkout (its root on ``sys.path``: a Ray job's ``working_dir``, ``python -m``
    there), ``takead.actors`` and ``takead.learner`` are the checkout's top-level folders, as an
    install maps them; an installed ``takead`` holds them as its own folders and skips this."""
    here = Path(__file__).resolve().parent
    for name in SUBPACKAGES:
        folder = here.parent / name
        if (here / name).is_dir() or f"{__name__}.{name}" in sys.modules or not (folder / "__init__.py").is_file():
            continue
        spec = importlib.util.spec_from_file_location(f"{__name__}.{name}", folder / "__init__.py",
                                                      submodule_search_locations=[str(folder)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        globals()[name] = module


_checkout_subpackages()

from takead.envs import register_envs  # noqa: E402  (gymnasium ids on import, as highway-env does)

register_envs()
