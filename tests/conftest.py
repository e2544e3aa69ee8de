"""Shared fixtures: the FMUs, built once per test session into a temporary folder."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory) -> dict[str, Path]:
    """Every FMU of ``iwip_fmu.export.FMUS``, built once into a session tmp dir: name -> .fmu path."""
    from iwip_fmu.export.builder import FMUS, build_fmus

    out = tmp_path_factory.mktemp("fmus")
    built = build_fmus(out, list(FMUS))
    assert set(built) == set(FMUS)
    return built


@pytest.fixture(scope="session")
def fmu_dir(built_fmus) -> Path:
    """The folder holding :func:`built_fmus`."""
    return next(iter(built_fmus.values())).parent


#: The test tiers; every test carries at least one (pyproject.toml's markers).
TIERS = ("core", "fmu", "integration", "interop", "network", "slow")


def pytest_collection_modifyitems(config, items):
    """Fail every test that carries no tier marker, so a marker selection never drops it."""
    for item in items:
        if not any(item.get_closest_marker(t) for t in TIERS):
            item.add_marker(pytest.mark.unmarked_tier)


def pytest_runtest_setup(item):
    if item.get_closest_marker("unmarked_tier"):
        pytest.fail(
            f"{item.nodeid}: no tier marker (one of {', '.join(TIERS)}); add pytestmark",
            pytrace=False,
        )


def pytest_configure(config):
    """Every FMU library that fmpy loads in this process (tests also use ``fmpy`` directly) is kept
    mapped and finalised at exit by :func:`iwip_fmu.host.fmu.keep_loaded`, as the project's own
    hosts do: without it, pythonfmu's ELF destructor can corrupt the heap at interpreter exit
    (PythonFMU #229, seen here as "corrupted double-linked list" after all tests had passed)."""
    import fmpy.fmi1

    from iwip_fmu.host.fmu import keep_loaded

    init = fmpy.fmi1._FMU.__init__
    if getattr(init, "_iwip_keeps_loaded", False):
        return

    def __init__(self, *args, **kwargs):
        init(self, *args, **kwargs)
        keep_loaded(self.dll._name)

    __init__._iwip_keeps_loaded = True
    fmpy.fmi1._FMU.__init__ = __init__


_SESSION: dict[str, int] = {}


def pytest_sessionfinish(session, exitstatus):
    _SESSION["exitstatus"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """Leave the test process without interpreter finalisation, after every report is written.

    The test process hosts hundreds of FMU instances of many builds, third-party hosts' copies
    of their libraries and foreign C FMUs; its final run once ended in a segmentation fault
    after the summary line (exit 139, every test reported). The FMUs' own exit paths are tested
    where they belong (tests/test_hosts_exit.py: fmpy, ecospy, libcosim and C threads in one
    process, exit 0); here the exit status is pytest's. Coverage data is still written
    (``[tool.coverage.run] patch = ["_exit"]``).
    """
    if "exitstatus" in _SESSION:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_SESSION["exitstatus"])
