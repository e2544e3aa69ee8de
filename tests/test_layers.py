"""The structure rules of the redesign (issue 18) that import-linter does not check.

The layer contracts themselves are in ``pyproject.toml`` and run by ``lint-imports``
(part of the test command); here: no function-level import of a project module (they hide
cycles), no library module over 700 lines, and no import of a private name across modules.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.core

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = [
    p
    for base in (ROOT / "src" / "iwip_fmu", ROOT / "orchestration")
    for p in sorted(base.rglob("*.py"))
    if "__pycache__" not in p.parts
]


def _project(node: ast.AST) -> bool:
    if isinstance(node, ast.ImportFrom):
        return node.level > 0 or (node.module or "").split(".")[0] == "iwip_fmu"
    if isinstance(node, ast.Import):
        return any(a.name.split(".")[0] == "iwip_fmu" for a in node.names)
    return False


def test_orchestration_is_visible_inside_the_package_folder():
    """``lint-imports`` (grimp) walks ``src/iwip_fmu``: the symlink makes ``iwip_fmu.orchestration`` part of it."""
    link = ROOT / "src" / "iwip_fmu" / "orchestration"
    assert link.is_symlink() and link.resolve() == (ROOT / "orchestration").resolve()


def test_library_modules_found():
    assert len(LIBRARY) > 40 and any(p.name == "plant.py" for p in LIBRARY)


def test_no_function_level_project_imports():
    found = []
    for path in LIBRARY:
        for fn in ast.walk(ast.parse(path.read_text())):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                found += [
                    f"{path.relative_to(ROOT)}:{n.lineno}" for n in ast.walk(fn) if _project(n)
                ]
    assert found == [], f"function-level imports of project modules: {found}"


def test_no_library_module_over_700_lines():
    big = {
        str(p.relative_to(ROOT)): n for p in LIBRARY if (n := len(p.read_text().splitlines())) > 700
    }
    assert big == {}


@pytest.mark.parametrize("folder", ["src", "orchestration", "tests", "benchmarks", "fmus"])
def test_no_private_name_imported_across_modules(folder):
    found = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        if "__pycache__" in path.parts or "build" in path.relative_to(ROOT).parts[:2]:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and _project(node):
                found += [
                    f"{path.relative_to(ROOT)}:{node.lineno} {a.name}"
                    for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")
                ]
    assert found == [], f"private names imported from another module: {found}"
