"""Campaign targets: what an override or an axis sets in a case's scenario dict.

A target is ``component.variable`` (a parameter or input of an FMU; ``controller.preset``
selects a preset), ``simulation.stop_time|step|scheme``, ``push.FIELD`` (every pulse) or
``push.N.FIELD`` (the N-th pulse, from 1); see docs/campaigns.md.
"""

from __future__ import annotations

import math
from typing import Any

from iwip_fmu.model.params import DEFAULT, PARAM_INFO

from ... import checks
from ...scenario import Interface, ScenarioError


class CampaignError(ScenarioError):
    """A campaign is invalid; the message names the file, the key and what was expected."""


#: push.<field> -> the [[pulse]] key it sets (``time`` is an alias of ``start``).
PULSE_FIELDS = {
    "start": "start",
    "time": "start",
    "duration": "duration",
    "magnitude": "magnitude",
    "target": "target",
}
SIM_TARGETS = ("stop_time", "step", "scheme")
#: Keys a preset stands for: a preset target drops them from the base table so the preset applies.
PRESET_KEYS = ("k1", "k2", "alpha1", "reading")


def target_kind(src: str, where: str, target: str, interface: Interface) -> tuple:
    """Classify and check a target.

    Returns ``("sim", key)``, ``("push", index or None, field)`` or ``("var", comp, var, info)``
    (``info`` None for ``controller.preset`` and for a component without a declaration table,
    whose names the master checks). Raises :exc:`CampaignError` naming ``src`` and ``where``.
    """
    if not isinstance(target, str):
        raise CampaignError(f"{src}: {where}: expected a target string, got {target!r}")
    head, _, rest = target.partition(".")
    if head == "simulation":
        if rest not in SIM_TARGETS:
            raise CampaignError(
                f"{src}: {where}: unknown simulation target {target!r}; expected simulation.{{{', '.join(SIM_TARGETS)}}}"
            )
        return ("sim", rest)
    if head == "push":
        parts = rest.split(".")
        idx = None
        if len(parts) == 2 and parts[0].isdigit() and int(parts[0]) >= 1:
            idx, parts = int(parts[0]), parts[1:]
        if len(parts) != 1 or parts[0] not in PULSE_FIELDS:
            raise CampaignError(
                f"{src}: {where}: unknown push target {target!r}; expected push.FIELD or push.N.FIELD "
                f"with FIELD one of {', '.join(PULSE_FIELDS)} and N >= 1"
            )
        return ("push", idx, PULSE_FIELDS[parts[0]])
    comp, _, var = target.partition(".")
    if var == "preset" and "k1" in (interface.get(comp) or {}):
        return ("var", comp, var, None)
    comp, var, info = checks.split_target(src, where, target, interface, error=CampaignError)
    if info is None:
        return ("var", comp, var, None)
    if info.causality not in ("parameter", "input") or info.variability == "constant":
        raise CampaignError(
            f"{src}: {where}: expected a parameter or input, but {target} has causality {info.causality!r}"
        )
    return ("var", comp, var, info)


def is_integer_target(src: str, target: str, interface: Interface) -> bool:
    """Whether ``target`` is an Integer or Enumeration variable (its values are rounded)."""
    kind = target_kind(src, "target", target, interface)
    return kind[0] == "var" and kind[3] is not None and kind[3].type in ("Integer", "Enumeration")


def apply_target(d: dict, target: str, value: Any, interface: Interface) -> None:
    """Set ``target`` to ``value`` in the scenario dict ``d`` (targets are checked at load).

    A float for an Integer variable is rounded; ``component.preset`` drops the table's
    :data:`PRESET_KEYS`.
    """
    kind = target_kind("<campaign>", "target", target, interface)
    if kind[0] == "sim":
        d.setdefault("simulation", {})[kind[1]] = value
    elif kind[0] == "push":
        _, idx, fld = kind
        pulses = d.get("pulse", [])
        if idx is not None and idx > len(pulses):
            raise CampaignError(f"target {target!r}: the scenario has {len(pulses)} pulse(s)")
        for p in pulses if idx is None else [pulses[idx - 1]]:
            p[fld] = value
    else:
        _, comp, var, info = kind
        tab = d.setdefault(comp, {})
        if var == "preset":
            for k in PRESET_KEYS:
                tab.pop(k, None)
        elif (
            info is not None
            and info.type in ("Integer", "Enumeration")
            and isinstance(value, float)
            and math.isfinite(value)
        ):
            value = int(round(value))
        tab[var] = value


def base_value(d: dict, target: str, interface: Interface, src: str, axis: str) -> float:
    """The value a relative axis multiplies: the scenario's, else the variable's default
    (:func:`default_start`). Raises :exc:`CampaignError` if it is not a number."""
    kind = target_kind(src, f"[[axis]] {axis!r} targets", target, interface)
    v = None
    if kind[0] == "sim":
        v = d.get("simulation", {}).get(kind[1])
    elif kind[0] == "push":
        _, idx, fld = kind
        pulses = d.get("pulse", [])
        if pulses:
            v = pulses[(idx or 1) - 1].get(fld) if (idx or 1) <= len(pulses) else None
    else:
        _, comp, var, _info = kind
        v = d.get(comp, {}).get(var)
        if v is None:
            v = default_start(comp, var, interface)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise CampaignError(
            f"{src}: [[axis]] {axis!r}: relative = true needs a numeric base value of {target!r} "
            f"(set it in the base scenario or [overrides]), got {v!r}"
        )
    return float(v)


def default_start(comp: str, var: str, interface: Interface) -> float | None:
    """Default of ``comp.var``: Table I for the model parameters (every FMU's default), else
    the start value ``interface`` declares (the declaration tables,
    :data:`iwip_fmu.model.variables.SPECS`; no FMU is read); None if unknown."""
    if var in PARAM_INFO:
        return getattr(DEFAULT, var)
    start = getattr((interface.get(comp) or {}).get(var), "start", None)
    if start in (None, "") or isinstance(start, bool):
        return None
    try:
        return float(start)
    except (TypeError, ValueError):
        return None
