"""Plain-value checks for saved model states (stdlib only; used by ``Plant.set_state`` and the slaves).

A saved state (:mod:`iwip_fmu.slave.state`) is a tree of plain values read back from JSON; these
helpers turn each field into the type the model needs or raise
:class:`~iwip_fmu.errors.StateError` naming the field, so a malformed state never reaches the
model's arithmetic.
"""

from __future__ import annotations

import math

from ..errors import StateError

__all__ = ["StateError", "array", "finite", "floats", "integer", "number"]


def number(value, what: str) -> float:
    """``value`` as a float if it is a JSON number (not a bool), else :exc:`~iwip_fmu.errors.StateError`."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise StateError(f"state field {what} must be a number, got {type(value).__name__}")
    return float(value)


def finite(value, what: str) -> float:
    """``value`` as a finite float, else :exc:`~iwip_fmu.errors.StateError`."""
    v = number(value, what)
    if not math.isfinite(v):
        raise StateError(f"state field {what} must be finite, got {v!r}")
    return v


def integer(value, what: str, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an int in ``[lo, hi]``, else :exc:`~iwip_fmu.errors.StateError`."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise StateError(f"state field {what} must be an integer, got {type(value).__name__}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise StateError(f"state field {what} must be in [{lo}, {hi}], got {value}")
    return value


def array(value, what: str, n: int | None = None, most: int | None = None) -> list:
    """``value`` as a list (of exactly ``n`` or at most ``most`` items), else :exc:`~iwip_fmu.errors.StateError`."""
    if not isinstance(value, list):
        raise StateError(f"state field {what} must be a list, got {type(value).__name__}")
    if (n is not None and len(value) != n) or (most is not None and len(value) > most):
        size = n if n is not None else f"at most {most}"
        raise StateError(f"state field {what} must have {size} items, got {len(value)}")
    return value


def floats(value, what: str, n: int) -> tuple[float, ...]:
    """``value`` as a tuple of ``n`` floats, else :exc:`~iwip_fmu.errors.StateError`."""
    return tuple(number(v, f"{what}[{i}]") for i, v in enumerate(array(value, what, n)))
