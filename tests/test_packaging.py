"""What an install puts in site-packages: ``takead`` only, with ``actors/`` and ``learner/`` inside it
as ``takead.actors`` and ``takead.learner`` (pyproject's ``package-dir``); a checkout on ``sys.path``
(a Ray job's ``working_dir``) imports the same names from its top-level folders."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"takead": "takead", "actors": "takead/actors", "learner": "takead/learner"}  # checkout -> install


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel of a copy of the checkout (built by setuptools in this interpreter: no network)."""
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, src / name)
    for folder in FOLDERS:
        shutil.copytree(ROOT / folder, src / folder, ignore=shutil.ignore_patterns("__pycache__"))
    out = tmp_path_factory.mktemp("dist")
    code = f"from setuptools import build_meta; print(build_meta.build_wheel({str(out)!r}))"
    built = subprocess.run([sys.executable, "-c", code], cwd=src, capture_output=True, text=True)
    assert built.returncode == 0, built.stderr[-3000:]
    return out / built.stdout.strip().splitlines()[-1]


def test_the_wheel_holds_takead_only_with_actors_and_learner_inside(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names} == {"takead", "takead-0.1.0.dist-info"}
    expected = {f"{FOLDERS[folder]}/{p.relative_to(ROOT / folder).as_posix()}"
                for folder in FOLDERS for p in (ROOT / folder).rglob("*.py") if "__pycache__" not in p.parts}
    assert expected - set(names) == set(), "modules missing from the wheel (a package not listed in pyproject?)"
    assert "takead/presets/smoke.yaml" in names


def _imports(python_path: Path, cwd: Path, drop_editable: bool) -> str:
    """Where ``takead.actors.rollout`` and ``takead.learner.store`` come from, with ``python_path``
    first on ``sys.path`` (the editable install's finder dropped if asked)."""
    code = ("import sys\n"
            + ("sys.meta_path[:] = [f for f in sys.meta_path if '__editable__' not in getattr(f, '__module__', '')]\n"
               if drop_editable else "")
            + f"sys.path.insert(0, {str(python_path)!r})\n"
            "import takead.actors.rollout as r, takead.learner.store as s\n"
            "print(r.__file__); print(s.__file__)\n"
            "try:\n    import actors\nexcept ImportError:\n    print('no actors')\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # only what the install puts on the path
    out = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


@pytest.mark.e2e
def test_the_wheel_imports_its_own_subpackages(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    out = _imports(site, tmp_path, drop_editable=True).splitlines()
    assert out[0] == str(site / "takead/actors/rollout.py") and out[1] == str(site / "takead/learner/store.py")
    assert out[2] == "no actors"  # nothing generic on the path


@pytest.mark.e2e
def test_a_checkout_on_the_path_imports_its_top_level_folders(tmp_path):
    out = _imports(ROOT, tmp_path, drop_editable=True).splitlines()
    assert out[:2] == [str(ROOT / "actors/rollout.py"), str(ROOT / "learner/store.py")]
