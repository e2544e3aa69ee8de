"""Static checks on the package as it is installed: import contracts, mypy, the API reference.

``iwip_fmu`` is mapped from three folders (``src/iwip_fmu``, ``orchestration``, ``fmus``:
``[tool.setuptools] package-dir``); grimp, under ``lint-imports``, finds a package by walking
its one folder, so it is given what setuptools installs: the project is copied (only the
files packaging reads, so a stale ``build/`` or a missing symlink cannot change the answer),
installed with ``pip install --target`` into a temporary folder, and ``lint-imports`` runs
against that tree. Works the same on a git checkout, a checkout without symlinks and an
unpacked sdist. Usage: ``python scripts/static_checks.py [--mypy] [--docs OUT] [PROJECT_DIR]``:

* always ``lint-imports`` (the contracts of ``[tool.importlinter]``);
* ``--mypy``: mypy on the typed part (``TYPED``: the model layer and the documented public API);
* ``--docs OUT``: the Sphinx API reference of every module (``docs/api``), nitpicky, warnings
  as errors, written to ``OUT``.

The exit code is non-zero if any of them fails.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

#: what setuptools reads to build the package (pyproject.toml, setup.py and the package-dir folders)
PACKAGING_INPUTS = (
    "pyproject.toml",
    "setup.py",
    "MANIFEST.in",
    "README.md",
    "src",
    "orchestration",
    "fmus",
)
#: the packages mypy must find clean (``[tool.mypy]`` in pyproject.toml holds the options)
TYPED = (
    "iwip_fmu.model",
    "iwip_fmu.errors",
    "iwip_fmu.fileio",
    "iwip_fmu.fmi_names",
    "iwip_fmu.reference",
    "iwip_fmu.export.builder",
    "iwip_fmu.orchestration.scenario",
    "iwip_fmu.orchestration.ssp",
)
IGNORED = shutil.ignore_patterns("__pycache__", "*.pyc", "*.so", "*.fmu", "build", "*.egg-info")


def main(argv: list[str]) -> int:
    mypy = "--mypy" in argv
    argv = [a for a in argv if a != "--mypy"]
    docs = None
    if "--docs" in argv:
        i = argv.index("--docs")
        docs = Path(argv[i + 1]).resolve()
        del argv[i : i + 2]
    root = Path(argv[0] if argv else Path(__file__).resolve().parents[1]).resolve()
    with tempfile.TemporaryDirectory(prefix="iwip-lint-") as tmp:
        copy, target = Path(tmp) / "project", Path(tmp) / "site"
        copy.mkdir()
        for name in PACKAGING_INPUTS:
            src = root / name
            if src.is_dir():
                shutil.copytree(src, copy / name, ignore=IGNORED)
            elif src.is_file():
                shutil.copy2(src, copy / name)
        pip = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation"]
        pip += ["--no-compile", "--disable-pip-version-check", "--target", str(target), str(copy)]
        r = subprocess.run(pip, capture_output=True, text=True)
        if r.returncode != 0:
            print(f"static_checks: installing {root} failed:\n{r.stderr[-2000:]}", file=sys.stderr)
            return 2
        lint = shutil.which("lint-imports") or "lint-imports"
        cmd = [lint, str(root / "pyproject.toml"), "--no-cache"]
        # cwd = the installed tree: grimp imports by name, so sys.path[0] must hold that iwip_fmu
        rc = subprocess.run(cmd, cwd=target, env=_env(target)).returncode
        if mypy:
            cmd = [sys.executable, "-m", "mypy", "--config-file", str(root / "pyproject.toml")]
            cmd += [a for p in TYPED for a in ("-p", p)]
            rc = subprocess.run(cmd, cwd=target, env=_env(target)).returncode or rc
        if docs is not None:
            cmd = [sys.executable, "-m", "sphinx", "-E", "-W", "-n", "-q", "-b", "html"]
            cmd += ["-d", str(Path(tmp) / "doctrees"), str(root / "docs" / "api"), str(docs)]
            rc = subprocess.run(cmd, cwd=target, env=_env(target)).returncode or rc
        return rc


def _env(target: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONHOME",)}
    env["PYTHONPATH"] = str(target)
    return env


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
