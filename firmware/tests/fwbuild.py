"""Build helpers for the firmware tests (tests/test_firmware_*.py): run ``make -C firmware``.

Under ``CI=true`` a missing compiler or a failed build is a test failure; elsewhere a missing
``cc``/``make`` skips, a failed build still fails.
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

FIRMWARE = Path(__file__).resolve().parents[1]
BUILD = FIRMWARE / "build"
BENCH = BUILD / "iwip-bench"
ASAN_BENCH = BUILD / "asan" / "iwip-bench"
PLANT_SO = BUILD / "libiwip_plant.so"


def make(*targets: str, timeout: float = 300.0) -> None:
    """``make -C firmware TARGETS``; fails (CI) or skips (no toolchain) with the compiler's output."""
    ci = os.environ.get("CI", "").lower() == "true"
    missing = [t for t in ("make", os.environ.get("CC", "cc")) if shutil.which(t) is None]
    if missing:
        msg = f"cannot build firmware/: {', '.join(missing)} not found"
        if ci:
            pytest.fail(msg)
        pytest.skip(msg)
    r = subprocess.run(["make", "-C", str(FIRMWARE), *targets], capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        pytest.fail(f"make -C firmware {' '.join(targets)} failed (rc={r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
