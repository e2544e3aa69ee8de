"""Helpers shared by the third-party tool tests (not a test module): skip a missing tool, fail in CI."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest


def missing(reason: str):
    """Skip when a third-party tool is missing, except in CI (CI=true), which installs them all:
    there a missing tool is a broken install step, not a reason to pass."""
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(f"in CI every interop tool must be installed: {reason}")
    pytest.skip(reason)


def ecos_or_skip() -> Path:
    from iwip_fmu.orchestration.studies.interop.tools import ToolMissing, ecos_executable

    try:
        exe = ecos_executable()
    except ToolMissing as e:
        missing(str(e))
    proc = subprocess.run([str(exe), "--version"], capture_output=True, text=True)
    if proc.returncode != 0:  # e.g. libtbb.so.12 missing
        missing(f"ecos does not start: {proc.stderr.strip()[:200]} (apt-get install libtbb12)")
    return exe


def libcosim_or_skip() -> None:
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        missing("libcosimpy is not installed (pip install libcosimpy)")


def toolbox_or_skip() -> None:
    try:
        import fmu_manipulation_toolbox  # noqa: F401
    except ImportError:
        missing("fmu-manipulation-toolbox is not installed (pip install fmu-manipulation-toolbox)")


def cc_or_skip() -> None:
    if not (shutil.which("gcc") or shutil.which("cc")):
        missing("no C compiler: the native-host loader is compiled at build time")


def built_fmus(tmp_path_factory) -> Path:
    """The FMUs, built (native-loadable) into a fresh folder."""
    cc_or_skip()
    from iwip_fmu.export.builder import build_fmus
    from iwip_fmu.export.loader import is_native_loadable

    d = tmp_path_factory.mktemp("fmus")
    built = build_fmus(d)
    assert all(is_native_loadable(p) for p in built.values())
    return d


def check_cross_check_folder(folder: Path) -> dict[str, float]:
    """Re-run a cross-check folder as an importer would; max |result - ref| per output."""
    import numpy as np

    from iwip_fmu.orchestration.studies.interop.fmi_xc import read_xc_csv, simulate_alone

    opt = dict(
        line.split(",", 1)
        for line in (folder / f"{folder.name}_ref.opt").read_text().splitlines()
        if "," in line
    )
    stop, h = float(opt["StopTime"]), float(opt["StepSize"])
    fmu = folder / f"{folder.name}.fmu"
    ref = read_xc_csv(folder / f"{folder.name}_ref.csv")
    in_path = folder / f"{folder.name}_in.csv"
    inputs = read_xc_csv(in_path) if in_path.exists() else None
    outs = [c for c in ref if c != "time"]
    got = simulate_alone(fmu, inputs, stop, h, outs)
    return {o: float(np.max(np.abs(got[o] - ref[o]))) for o in outs}
