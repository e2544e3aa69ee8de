"""``require_native()``: the native stepper, else skip -- or fail under ``CI=true`` (not a test module)."""

from __future__ import annotations

import os

import pytest

from iwip_fmu.host.native import library, unavailable_reason


def require_native():
    """The loaded native stepper library; a skip locally, a failure in CI, when it is not built."""
    why = unavailable_reason()
    if why is not None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"the native stepper is unavailable under CI: {why}")
        pytest.skip(f"no native stepper here: {why}")
    return library()
