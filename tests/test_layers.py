"""The package's layers, checked on its source (module-level and in-function imports alike).

`lint-imports` (import-linter, the contract in pyproject.toml; run by `.ci/run`) checks that
imports point down the layers of DESIGN.md only. These tests check what it does not:

- no module imports another module's private name (``from x import _y``; importing a private
  *module*, ``from cowlift_drake.systems import _noise``, is the Drake convention and allowed);
- the contract names every module of the package (a new module must be given its layer);
- import-linter itself sees imports inside functions (a probe package), so the contract is not
  blind to the in-function imports that used to hide two import circles;
- no import circle anywhere in the package, in-function imports counted (a layers contract
  allows circles between siblings of one layer, e.g. two ``cli`` modules).
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "cowlift_drake"


def _modules() -> dict[str, Path]:
    out = {}
    for f in PACKAGE.rglob("*.py"):
        parts = f.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = f
    return out


def _imported_names(module: str, path: Path):
    """(line, imported module, name) of every ``from ... import name`` in the file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                yield node.lineno, target, alias.name


def test_no_module_imports_another_modules_private_name():
    modules = _modules()
    offenders = []
    for module, path in modules.items():
        for line, target, name in _imported_names(module, path):
            if not target.startswith("cowlift_drake") or not name.startswith("_"):
                continue
            if f"{target}.{name}" in modules:      # a private module: allowed
                continue
            offenders.append(f"{path.relative_to(ROOT)}:{line}: from {target} import {name}")
    assert not offenders, "private names imported across modules:\n" + "\n".join(offenders)


def _contract_layers() -> list[list[str]]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    (contract,) = [c for c in config["tool"]["importlinter"]["contracts"]
                   if c["type"] == "layers"]
    return [[m.strip() for m in layer.replace(":", "|").split("|")]
            for layer in contract["layers"]]


def test_the_layer_contract_names_every_module():
    layers = [m for layer in _contract_layers() for m in layer]
    assert len(layers) == len(set(layers)), "a module is in two layers"
    modules = _modules()
    # A package's __init__ that imports nothing (a docstring: devices/, link/, station/, …)
    # belongs to no layer; its modules do.
    empty = {m for m, f in modules.items() if f.name == "__init__.py" and not any(
        isinstance(n, (ast.Import, ast.ImportFrom)) for n in ast.parse(f.read_text()).body)}
    unassigned = [m for m in modules if m != "cowlift_drake" and m not in empty
                  and not any(m == x or m.startswith(x + ".") for x in layers)]
    assert not unassigned, f"give these modules a layer in pyproject.toml: {unassigned}"


def test_import_linter_sees_imports_inside_functions(tmp_path):
    probe = tmp_path / "probe"
    probe.mkdir()
    (probe / "__init__.py").write_text("")
    (probe / "top.py").write_text("X = 1\n")
    (probe / "low.py").write_text("def f():\n    from probe import top\n    return top.X\n")
    (tmp_path / ".importlinter").write_text(
        "[importlinter]\nroot_package = probe\n\n[importlinter:contract:layers]\n"
        "name = probe layers\ntype = layers\nlayers =\n    probe.top\n    probe.low\n")
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    assert exe, "lint-imports is not installed beside this Python"
    proc = subprocess.run([exe], cwd=tmp_path, capture_output=True, text=True,
                          env={"PYTHONPATH": str(tmp_path), "PATH": str(Path(exe).parent)})
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "probe.low -> probe.top" in proc.stdout


def test_the_package_keeps_its_layers():
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    assert exe, "lint-imports is not installed beside this Python"
    proc = subprocess.run([exe], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]


def test_no_import_circle_in_the_package():
    """No module imports, directly or through others, a module that imports it back, counting
    imports inside functions (grimp's graph, the one import-linter checks): e.g. the former
    ``cli.run`` → ``cli.hardware`` → ``cli.run`` and ``cli`` → ``cli.analyze`` → ``cli``. What two
    modules share lives in a module both import (``cli/_common.py``, ``cli/_policy.py``)."""
    import grimp

    graph = grimp.build_graph("cowlift_drake")
    circles = set()
    for importer in sorted(graph.modules):
        for imported in graph.find_modules_directly_imported_by(importer):
            back = graph.find_shortest_chain(importer=imported, imported=importer)
            if back:
                circles.add(" -> ".join((importer, *back)))
    assert not circles, "import circles:\n" + "\n".join(sorted(circles))
