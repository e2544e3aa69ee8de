"""The error hierarchy of iwip-fmu: every error the CLI reports as one line derives from :exc:`~iwip_fmu.errors.IwipError`."""

from __future__ import annotations


class IwipError(Exception):
    """Base of the errors the CLI reports as one line (no traceback)."""


class ParameterError(IwipError, ValueError):
    """A parameter value is not physical; the message names the parameter and value."""


class BuildError(IwipError):
    """A slave script or a built FMU is not as expected (``iwip-fmu build``)."""


class StateError(IwipError, ValueError):
    """A saved FMU state cannot be used (another FMU or build, truncated, altered...); the message says why."""
