"""Run import-linter on the package as it is installed: ``iwip_fmu`` with ``orchestration/``
inside it as ``iwip_fmu.orchestration`` (the source tree maps it with ``package-dir``, which
grimp, walking one folder, cannot follow). Copies the Python files into a temporary tree
and runs ``lint-imports`` with the contracts of ``pyproject.toml``; exit code is its."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="iwip_lint_") as tmp:
        pkg = Path(tmp) / "iwip_fmu"
        ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
        shutil.copytree(ROOT / "src" / "iwip_fmu", pkg, ignore=ignore)
        shutil.copytree(ROOT / "orchestration", pkg / "orchestration", ignore=ignore)
        shutil.copy(ROOT / "pyproject.toml", Path(tmp) / "pyproject.toml")
        env = dict(os.environ, PYTHONPATH=tmp, PYTHONNOUSERSITE="1")
        exe = shutil.which("lint-imports") or "lint-imports"
        code = ("import sys; sys.path.insert(0, sys.argv[1]); sys.argv = ['lint-imports']; "
                "from importlinter.cli import lint_imports_command; lint_imports_command()")
        return subprocess.run([sys.executable, "-c", code, tmp], cwd=tmp, env=env).returncode if exe else 1


if __name__ == "__main__":
    sys.exit(main())
