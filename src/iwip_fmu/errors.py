"""The error hierarchy of iwip-fmu: every error the CLI reports as one line derives from :class:`IwipError`."""

from __future__ import annotations


class IwipError(Exception):
    """Base of the errors the CLI reports as one line (no traceback)."""


class ParameterError(IwipError, ValueError):
    """A parameter value is not physical; the message names the parameter and value."""
