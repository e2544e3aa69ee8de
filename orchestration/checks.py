"""Typed-value validators shared by the scenario and campaign parsers.

Each check takes ``src`` (the file), ``where`` (the key, e.g. ``"[simulation] step"``), the
value, and ``error``: the exception class to raise (``ScenarioError``, ``CampaignError``),
so that every message names the file, the key and what was expected.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from typing import Any


def suggest(key: str, allowed) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``allowed``, or ``""``."""
    close = difflib.get_close_matches(key, list(allowed), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def unknown(src: str, where: str, key: str, allowed, *, error: type[Exception]) -> Exception:
    """The error (to raise) for an unknown ``key`` under ``where``, listing ``allowed``."""
    return error(
        f"{src}: {where}: unknown key {key!r}{suggest(key, allowed)}; expected one of: {', '.join(allowed)}"
    )


def number(
    src: str,
    where: str,
    v: Any,
    *,
    positive: bool = False,
    nonneg: bool = False,
    error: type[Exception],
) -> float:
    """``v`` as a finite float (> 0 with ``positive``, >= 0 with ``nonneg``)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise error(f"{src}: {where}: expected a number, got {type(v).__name__} {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise error(f"{src}: {where}: expected a finite number, got {v!r}")
    if positive and x <= 0.0:
        raise error(f"{src}: {where}: expected a number > 0, got {v!r}")
    if nonneg and x < 0.0:
        raise error(f"{src}: {where}: expected a number >= 0, got {v!r}")
    return x


def integer(
    src: str, where: str, v: Any, minimum: int | None = None, *, error: type[Exception]
) -> int:
    """``v`` as an int (not a bool), at least ``minimum`` if given."""
    if isinstance(v, bool) or not isinstance(v, int):
        raise error(f"{src}: {where}: expected an integer, got {type(v).__name__} {v!r}")
    if minimum is not None and v < minimum:
        raise error(f"{src}: {where}: expected an integer >= {minimum}, got {v!r}")
    return v


def string(src: str, where: str, v: Any, *, error: type[Exception]) -> str:
    """``v``, checked to be a string."""
    if not isinstance(v, str):
        raise error(f"{src}: {where}: expected a string, got {type(v).__name__} {v!r}")
    return v


def table(src: str, where: str, v: Any, *, error: type[Exception]) -> dict:
    """``v``, checked to be a table (dict)."""
    if not isinstance(v, dict):
        raise error(f"{src}: {where}: expected a table, got {type(v).__name__} {v!r}")
    return v


def array(src: str, key: str, v: Any, *, error: type[Exception]) -> list:
    """``v``, checked to be an array of tables (``[[key]]``)."""
    if not isinstance(v, list):
        raise error(
            f"{src}: {key}: expected an array of tables ([[{key}]]), got {type(v).__name__}"
        )
    return v


def split_target(
    src: str,
    where: str,
    target: str,
    interface: Mapping[str, Mapping[str, Any] | None],
    *,
    error: type[Exception],
) -> tuple[str, str, Any]:
    """``(component, variable, info)`` of a ``"component.variable"`` string known to ``interface``
    (``{component: {variable: info}}``; a component mapped to None has no declared variables:
    any name is accepted and ``info`` is None)."""
    comp, dot, var = target.partition(".")
    if not dot or not comp or not var:
        raise error(f'{src}: {where}: expected "component.variable", got {target!r}')
    if comp not in interface:
        raise error(
            f"{src}: {where}: unknown component {comp!r}{suggest(comp, interface)}; expected one of: {', '.join(interface)}"
        )
    declared = interface[comp]
    if declared is None:
        return comp, var, None
    if var not in declared:
        raise error(
            f"{src}: {where}: component {comp!r} has no variable {var!r}{suggest(var, declared)}"
        )
    return comp, var, declared[var]
