"""Shared by tests/test_fmi3*.py: the FMI 3.0 FMUs, built once per test process."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

_BUILT: dict[str, Path] = {}


def require_pythonfmu3() -> None:
    """Skip without pythonfmu3; under ``CI=true`` its absence is a failure."""
    try:
        import pythonfmu3  # noqa: F401
    except ImportError:
        if os.environ.get("CI") == "true":
            pytest.fail(
                "pythonfmu3 is not installed (scripts/setup.sh installs it via pyproject.toml)"
            )
        pytest.skip("pythonfmu3 not installed")


def fmi3_fmus() -> dict[str, Path]:
    """name -> FMI 3.0 ``.fmu`` of every FMU of ``iwip_fmu.export.builder.FMUS`` (built on first use)."""
    require_pythonfmu3()
    if not _BUILT:
        from iwip_fmu.export.builder import build_fmus

        out = Path(tempfile.mkdtemp(prefix="iwip_fmi3_test_"))
        _BUILT.update(build_fmus(out, fmi_version=3))
    return dict(_BUILT)
