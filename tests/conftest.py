"""Shared fixtures: the FMUs, built once per test session into a temporary folder."""
from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory) -> dict[str, Path]:
    """Every FMU of ``iwip_fmu.build.FMUS``, built once into a session tmp dir: name -> .fmu path."""
    from iwip_fmu.build.fmus import FMUS, build_fmus

    out = tmp_path_factory.mktemp("fmus")
    built = build_fmus(out, list(FMUS))
    assert set(built) == set(FMUS)
    return built


@pytest.fixture(scope="session")
def fmu_dir(built_fmus) -> Path:
    """The folder holding :func:`built_fmus`."""
    return next(iter(built_fmus.values())).parent
