"""The package as a user gets it: a wheel (not editable) installed into a new virtual
environment, used from an empty folder (issue 18 item 7).

The venv sees the test machine's site-packages for the third-party dependencies (nothing is
fetched), but ``iwip_fmu`` itself must come from the wheel: the test checks where it imports
from, that no top-level ``orchestration`` package exists, and that nothing is written inside
the installed package.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest
from test_results_pinned import PINNED

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd, cwd, timeout=600):
    r = subprocess.run(
        [str(c) for c in cmd],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")},
    )
    assert r.returncode == 0, f"{cmd}: rc={r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


def _tree(folder: Path) -> dict[str, int]:
    return {
        str(p.relative_to(folder)): p.stat().st_mtime_ns
        for p in folder.rglob("*")
        if "__pycache__" not in p.parts
    }


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"  # a copy: an in-tree build would leave build/ in the checkout
    skip = {ROOT / "build", ROOT / "fmus" / "build", ROOT / "out", ROOT / "results", ROOT / ".git"}

    def ignore(folder, names):
        return [
            n
            for n in names
            if Path(folder) / n in skip
            or n in ("__pycache__", ".pytest_cache")
            or n.endswith((".egg-info", ".fmu"))
        ]

    shutil.copytree(ROOT, src, ignore=ignore)
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            tmp / "dist",
            src,
        ],
        cwd=tmp,
    )
    (wheel,) = (tmp / "dist").glob("iwip_fmu-*.whl")
    env_dir = tmp / "venv"
    venv.EnvBuilder(system_site_packages=True, with_pip=False, symlinks=True).create(env_dir)
    py = env_dir / "bin" / "python"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            py,
            "install",
            "--no-deps",
            "--no-index",
            "-q",
            wheel,
        ],
        cwd=tmp,
    )
    site = Path(
        _run(
            [py, "-c", "import iwip_fmu, os; print(os.path.dirname(iwip_fmu.__file__))"], cwd=tmp
        ).stdout.strip()
    )
    return env_dir, site


def test_wheel_is_what_imports(installed, tmp_path):
    env_dir, site = installed
    py = env_dir / "bin" / "python"
    assert site.is_relative_to(env_dir), f"iwip_fmu imports from {site}, not the wheel in {env_dir}"
    assert (site / "orchestration" / "scenarios" / "paper_dostw.toml").is_file()
    assert (site / "fmus" / "iwip_plant.py").is_file()
    # every package of the source tree is in the wheel (pyproject's list is explicit)
    sources = {"src/iwip_fmu": site, "orchestration": site / "orchestration", "fmus": site / "fmus"}
    for rel, dest in sources.items():
        for init in (ROOT / rel).rglob("__init__.py"):
            if "build" in init.relative_to(ROOT / rel).parts[:-1] and rel != "src/iwip_fmu":
                continue
            sub = init.parent.relative_to(ROOT / rel)
            assert (dest / sub / "__init__.py").is_file(), (
                f"package {rel}/{sub} is missing from the wheel"
            )
    r = subprocess.run(
        [py, "-c", "import orchestration"], cwd=tmp_path, capture_output=True, text=True
    )
    assert r.returncode != 0 and "No module named 'orchestration'" in r.stderr


def test_build_validate_run_from_an_empty_folder(installed, tmp_path):
    env_dir, site = installed
    exe = env_dir / "bin" / "iwip-fmu"
    before = _tree(site)
    work = tmp_path / "empty"
    work.mkdir()
    _run([exe, "build"], cwd=work)
    assert sorted(p.name for p in (work / "fmus" / "build").glob("*.fmu")) == [
        "DisturbanceObserver.fmu",
        "HardwareGateway.fmu",
        "IWIPPlant.fmu",
        "STWController.fmu",
    ]
    r = _run([exe, "validate"], cwd=work)
    assert r.stdout.count("0 problem(s)") == 4, r.stdout
    _run([exe, "run", "paper_dostw", "--no-figure", "--quiet"], cwd=work)
    digest = hashlib.sha256((work / "out" / "paper_dostw" / "results.csv").read_bytes()).hexdigest()
    assert digest == PINNED[("paper_dostw", "gauss-seidel")]
    assert _tree(site) == before, "something was written inside the installed package"


def test_cli_error_is_one_line_without_traceback(installed, tmp_path):
    env_dir, _ = installed
    r = subprocess.run(
        [env_dir / "bin" / "iwip-fmu", "run", "no_such_scenario"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode != 0
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "no_such_scenario" in r.stderr
