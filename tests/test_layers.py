"""The structure rules that import-linter does not check.

The layer contracts themselves are in ``pyproject.toml`` and run by ``lint-imports``
(part of the test command); here: no function-level import of a project module (they hide
cycles), no library module over 700 lines, and no import of a private name across modules.
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import tarfile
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


def test_no_link_and_no_folder_named_build_in_the_package():
    """One folder per import package: no symlink anywhere under ``src/`` or the mapped folders, and
    no package folder with a name tools treat as output (``build``, ``dist``, ``out``)."""
    links, bad = [], []
    for base in (ROOT / "src", ROOT / "orchestration", ROOT / "fmus"):
        for p in base.rglob("*"):
            if p.is_symlink():
                links.append(str(p.relative_to(ROOT)))
            if p.is_dir() and p.name in ("build", "dist", "out") and (p / "__init__.py").exists():
                bad.append(str(p.relative_to(ROOT)))
    assert links == [] and bad == []


@pytest.mark.parametrize("folder", ["orchestration", "fmus"])
def test_a_mapped_folder_is_one_module_object(folder):
    """From the repository root, the folder is not a second top-level package next to
    ``iwip_fmu.<folder>`` (two module objects for one file): importing it by its folder name fails
    with a message naming the right import."""
    r = subprocess.run(
        [sys.executable, "-c", f"import {folder}"], cwd=ROOT, capture_output=True, text=True
    )
    assert r.returncode != 0 and f"import iwip_fmu.{folder}" in r.stderr
    r = subprocess.run(
        [sys.executable, "-c", f"import iwip_fmu.{folder} as m; print(m.__name__)"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0 and r.stdout.strip() == f"iwip_fmu.{folder}", r.stderr


def _copy_without_links(dst: Path) -> Path:
    """The checkout as Git for Windows leaves it (``core.symlinks=false``): files only."""

    def ignore(folder, names):
        return [n for n in names if n in ("__pycache__", ".git", "build", "out", ".pytest_cache")]

    shutil.copytree(ROOT, dst, symlinks=False, ignore=ignore)
    return dst


def _lint(project: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(project / "scripts" / "static_checks.py"), str(project)],
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.slow
def test_contracts_hold_on_a_copy_without_links(tmp_path):
    project = _copy_without_links(tmp_path / "checkout")
    r = _lint(project)
    assert r.returncode == 0 and "0 broken" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]


@pytest.mark.slow
def test_contracts_hold_on_the_unpacked_sdist_and_it_carries_its_tests(tmp_path):
    project = _copy_without_links(tmp_path / "checkout")
    dist = tmp_path / "dist"
    r = subprocess.run(
        [
            sys.executable,
            "-c",
            f"from setuptools import build_meta as b; print(b.build_sdist({str(dist)!r}))",
        ],
        cwd=project,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    sdist = dist / r.stdout.strip().splitlines()[-1]
    with tarfile.open(sdist) as tf:
        tf.extractall(tmp_path / "unpacked", filter="data")
    (unpacked,) = (tmp_path / "unpacked").iterdir()
    for needed in (
        "tests/test_layers.py",
        "docs/gateway-protocol.md",
        "firmware/Makefile",
        "scripts/test.sh",
    ):
        assert (unpacked / needed).is_file(), f"the sdist lacks {needed}"
    r = _lint(unpacked)
    assert r.returncode == 0 and "0 broken" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]
    # the contracts can fail: an upward import in the model layer breaks them on the same tree
    (unpacked / "src" / "iwip_fmu" / "model" / "_probe_upward.py").write_text(
        "import iwip_fmu.orchestration\n"
    )
    r = _lint(unpacked)
    assert r.returncode != 0 and "BROKEN" in r.stdout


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
        if "__pycache__" in path.parts or path.relative_to(ROOT).parts[:2] == ("fmus", "build"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and _project(node):
                found += [
                    f"{path.relative_to(ROOT)}:{node.lineno} {a.name}"
                    for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")
                ]
    assert found == [], f"private names imported from another module: {found}"


def test_the_test_index_is_current():
    """``tests/README.md`` maps every library module to the test files that import it (a module's
    tests are found from its name); regenerate it with ``python scripts/test_index.py``."""
    r = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "test_index.py"), "--check"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, "tests/README.md is stale: run python scripts/test_index.py"
