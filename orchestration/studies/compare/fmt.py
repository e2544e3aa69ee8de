"""Number and table formatting shared by the claim details and the report (Markdown)."""

from __future__ import annotations

import math

import numpy as np

from .cases import WINDOW


def num(x, n: int = 4) -> str:
    """``x`` with ``n`` significant digits; ``—`` for None, yes/no for booleans."""
    if x is None:
        return "—"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    x = float(x)
    if not math.isfinite(x):
        return str(x)
    if x == 0.0:
        return "0"
    return f"{x:.{n}g}"


def seconds(x) -> str:
    """A settling time with its unit, or "not settled" (None)."""
    return f"> {WINDOW:g} s (not settled)" if x is None else f"{num(x)} s"


def seconds_short(x) -> str:
    """A settling time without unit (``> 9`` for None), for table cells."""
    return f"> {WINDOW:g}" if x is None else num(x)


def at_time(x) -> str:
    """``t = x s``, or ``—`` for None."""
    return "—" if x is None else f"t = {num(x)} s"


def table(header: list[str], rows: list[list[str]]) -> list[str]:
    """A Markdown table as lines."""
    return ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"] + [
        "| " + " | ".join(r) + " |" for r in rows
    ]
