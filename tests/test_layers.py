"""The layering of ARCHITECTURE.md stays true: imports go only downward, there is no import cycle,
Ray is imported and called (``ray.remote/get/put/wait/kill``) in ``takead/run/roles/`` only, and the
round loop runs without Ray.

Every ``import`` of every module counts, also those inside functions (a lazy import is still a
dependency), and importing ``a.b.c`` depends on the package ``a.b`` too (Python runs its
``__init__``).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("core", "actors", "learner", "run", "app")  # bottom to top
# the layer is the package (actors/ and learner/ are installed as takead.actors and takead.learner)
PACKAGES = {"takead.app": "app", "takead.run": "run", "takead.learner": "learner", "takead.actors": "actors",
            "takead": "core"}
FOLDERS = {"takead": "takead", "actors": "takead.actors", "learner": "takead.learner"}  # folder -> package
RAY_ROLES = "takead.run.roles"
RAY_CALLS = ("remote", "get", "put", "wait", "kill")


def layer(module: str) -> str:
    """The layer of ``module``: the first of :data:`PACKAGES` it lies in (``python -m takead``'s
    ``takead/__main__.py`` is the command too)."""
    if module == "takead.__main__":
        return "app"
    return next(layer for p, layer in PACKAGES.items() if module == p or module.startswith(p + "."))


def sources() -> dict[str, str]:
    out = {}
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = path.relative_to(ROOT / folder).with_suffix("").parts
            out[".".join((package, *(parts[:-1] if parts[-1] == "__init__" else parts)))] = path.read_text()
    return out


def dependencies(srcs: dict[str, str]) -> dict[str, set[str]]:
    """Module → the project modules it imports (and their parent packages)."""
    def resolve(name: str) -> str | None:
        while name and name not in srcs:
            name = name.rpartition(".")[0]
        return name or None

    deps: dict[str, set[str]] = {m: set() for m in srcs}
    for module, text in srcs.items():
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            for name in names:
                target = resolve(name)
                while target:
                    if target != module and not module.startswith(target + "."):  # a package's own modules
                        deps[module].add(target)
                    target = resolve(target.rpartition(".")[0])
    return deps


def cycles(deps: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(deps[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(deps):
        if v not in index:
            visit(v)
    return out


def violations(srcs: dict[str, str]) -> list[str]:
    deps = dependencies(srcs)
    bad = [f"{m} ({layer(m)}) imports {d} ({layer(d)})" for m, ds in sorted(deps.items()) for d in sorted(ds)
           if LAYERS.index(layer(d)) > LAYERS.index(layer(m))]
    bad += [f"import cycle: {' -> '.join(c)}" for c in cycles(deps)]
    for m, text in sorted(srcs.items()):
        calls = sorted({n.attr for n in ast.walk(ast.parse(text)) if isinstance(n, ast.Attribute)
                        and n.attr in RAY_CALLS and isinstance(n.value, ast.Name) and n.value.id == "ray"})
        roles = m == RAY_ROLES or m.startswith(RAY_ROLES + ".")
        if calls and not roles:
            bad.append(f"{m} calls ray.{'/'.join(calls)} (only {RAY_ROLES} does)")
        imports = {a.name for n in ast.walk(ast.parse(text)) if isinstance(n, ast.Import) for a in n.names} | \
            {n.module for n in ast.walk(ast.parse(text)) if isinstance(n, ast.ImportFrom) and n.module and n.level == 0}
        if not roles and any(i == "ray" or i.startswith("ray.") for i in imports):
            bad.append(f"{m} imports ray (only {RAY_ROLES} does)")
    return bad


def test_imports_go_only_downward_without_cycles():
    srcs = sources()
    assert {layer(m) for m in srcs} == set(LAYERS)
    assert not violations(srcs), "\n".join(violations(srcs))


def test_the_check_catches_an_upward_import_a_cycle_and_a_stray_ray_remote():
    srcs = sources()
    srcs["takead.evaluate"] += "\n\ndef _bad():\n    from takead.run.roles.ray_pool import pools\n"
    srcs["takead.metrics"] += "\nimport takead.evaluate\n"
    srcs["takead.actors.demo"] += "\nimport ray\nWorker = ray.remote(object)\n"
    srcs["takead.learner.store"] += "\nfrom takead.run.directory import RunDir\n"
    found = violations(srcs)
    assert "takead.evaluate (core) imports takead.run.roles.ray_pool (run)" in found
    assert "takead.learner.store (learner) imports takead.run.directory (run)" in found
    assert any(v.startswith("import cycle:") and "takead.metrics" in v for v in found)
    assert "takead.actors.demo calls ray.remote (only takead.run.roles does)" in found
    srcs["takead.run.loop"] += "\nimport ray\nray.get(None)\n"
    assert "takead.run.loop calls ray.get (only takead.run.roles does)" in violations(srcs)
    srcs["takead.evaluate"] += "\n\ndef _lazy():\n    from ray.util import ActorPool\n"
    assert "takead.evaluate imports ray (only takead.run.roles does)" in violations(srcs)


def test_the_round_loop_and_its_local_services_import_no_ray():
    import subprocess
    import sys

    code = ("import sys, takead.run.loop, takead.run.services, takead.run.directory, takead.learner.round_learner; "
            "print('ray' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_no_committed_file_carries_a_path_of_the_machine_it_was_made_on():
    """Results, checkpoint metadata and docs name paths relative to the run or the repository;
    the container image's own home (/home/ray/…) is the one absolute home a file may name."""
    import re
    import subprocess

    root = Path(__file__).resolve().parents[1]
    listed = subprocess.run(["git", "ls-files"], cwd=root, capture_output=True, text=True)
    files = listed.stdout.split() if listed.returncode == 0 else [str(p.relative_to(root)) for p in root.rglob("*")
                                                                  if p.is_file() and ".git" not in p.parts]
    machine = re.compile(r"(?<![\w./-])/(?:work|root|Users|home/(?!ray/))[\w./-]*")  # docs may show /tmp/ examples
    made = re.compile(r"(?<![\w./-])/(?:tmp|work|root|Users|home)/[\w./-]*")  # what a results or metadata file may not
    found = []
    for name in files:
        path = root / name
        if path.suffix in (".png", ".gif", ".safetensors", ".mcap") or not path.is_file():
            continue
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        found += [f"{name}: {m.group(0)}" for m in (made if path.suffix == ".json" else machine).finditer(text)]
    assert not found, found[:10]
