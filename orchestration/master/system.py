"""The system a master runs: the SSD's components with their loaded FMUs.

All of it is decided before any FMI call: every connection endpoint is checked against the
modelDescriptions (exists, output -> input, Real), the Gauss-Seidel order is a topological
sort of the direct-feedthrough graph, and the result columns are laid out.
"""

from __future__ import annotations

from pathlib import Path

from iwip_fmu.host.loading import LoadedFMU, load_fmu

from ..scenario import Scenario
from ..ssp import SspError, SystemStructure

__all__ = [
    "load_fmus",
    "check_connections",
    "gauss_seidel_order",
    "connection_sources",
    "layout",
    "columns",
]


def load_fmus(system: SystemStructure, fmu_dir: str | Path | None = None) -> dict[str, LoadedFMU]:
    """``{component: LoadedFMU}`` in SSD order (``fmu_dir``: where ``resources/X.fmu`` resolves);
    FMI 2.0 and 3.0 FMUs alike (:func:`iwip_fmu.host.loading.load_fmu`)."""
    return {c: load_fmu(p, c) for c, p in system.fmu_paths(fmu_dir).items()}


def check_connections(system: SystemStructure, fmus: dict[str, LoadedFMU]) -> None:
    """Raise ``iwip_fmu.orchestration.SspError`` naming the SSD, the connection and the FMU file for a bad endpoint."""
    ssd = system.path
    for c in system.connections:
        for elem, var, want in (
            (c.start_element, c.start_connector, "output"),
            (c.end_element, c.end_connector, "input"),
        ):
            f = fmus[elem]
            v = f.variables.get(var)
            if v is None:
                have = ", ".join(n for n, x in f.variables.items() if x.causality == want)
                raise SspError(
                    f"{ssd}: connection {c.start} -> {c.end}: component {elem!r} ({f.path.name}) "
                    f"has no variable {var!r} (its {want}s: {have})"
                )
            if v.causality != want:
                raise SspError(
                    f"{ssd}: connection {c.start} -> {c.end}: {elem}.{var} in {f.path.name} has causality "
                    f"{v.causality!r}, expected {want!r} (connections go output -> input)"
                )
            if v.type != "Real":
                raise SspError(
                    f"{ssd}: connection {c.start} -> {c.end}: {elem}.{var} in {f.path.name} is {v.type}, "
                    "only Real connections are supported"
                )
    for name, comp in system.components.items():
        f = fmus[name]
        for conn, kind in comp.connectors.items():
            v = f.variables.get(conn)
            if v is None:
                raise SspError(
                    f"{ssd}: component {name!r}: connector {conn!r} is not a variable of {f.path.name}"
                )
            if kind in ("input", "output") and v.causality != kind:
                raise SspError(
                    f"{ssd}: component {name!r}: connector {conn!r} has kind {kind!r} but {f.path.name} "
                    f"declares causality {v.causality!r}"
                )


def gauss_seidel_order(system: SystemStructure, fmus: dict[str, LoadedFMU]) -> list[str]:
    """Topological sort of the direct-feedthrough graph (stable in SSD order).

    ``a`` steps before ``b`` when an output of ``a`` feeds an input of ``b`` that some output
    of ``b`` depends on (modelDescription ``ModelStructure``; a missing dependency list
    counts as "all inputs"). Raises ``iwip_fmu.orchestration.SspError`` on an algebraic loop.
    """
    comps = list(system.components)
    edges: dict[str, set[str]] = {c: set() for c in comps}  # a -> b: b must step after a
    for c in system.connections:
        deps = fmus[c.end_element].feedthrough()
        if any(d is None or c.end_connector in d for d in deps.values()):
            if c.start_element != c.end_element:
                edges[c.start_element].add(c.end_element)
    indeg = {c: 0 for c in comps}
    for a in comps:
        for b in edges[a]:
            indeg[b] += 1
    order, ready = [], [c for c in comps if indeg[c] == 0]
    while ready:
        a = ready.pop(0)
        order.append(a)
        for b in comps:
            if b in edges[a]:
                indeg[b] -= 1
                if indeg[b] == 0:
                    ready.append(b)
    if len(order) != len(comps):
        loop = [c for c in comps if c not in order]
        raise SspError(
            f"{system.path}: algebraic loop through {', '.join(loop)} (direct feedthrough both ways); "
            "no Gauss-Seidel order exists"
        )
    return order


def connection_sources(system: SystemStructure) -> dict[str, str]:
    """``{input "comp.var": source "comp.var"}``."""
    return {c.end: c.start for c in system.connections}


def layout(
    system: SystemStructure, fmus: dict[str, LoadedFMU], comp: str, scenario: Scenario | None
) -> tuple[list[str], list[str]]:
    """Columns of ``comp`` as qualified names: (read variables = connected outputs + the
    scenario's extras, in the SSD's connector order, other extras after; unconnected Real inputs
    that the SSD declares as connectors of ``comp`` (all of them if it declares none) or that an
    event of the scenario targets; any other input keeps its start value)."""
    starts = {c.start for c in system.connections}
    ends = {c.end for c in system.connections}
    f = fmus[comp]
    declared = list(system.components[comp].connectors) or list(f.variables)
    extra = [
        e
        for e in (scenario.extra_outputs if scenario is not None else ())
        if e.startswith(comp + ".")
    ]
    targets = (
        ({p.target for p in scenario.pulses} | {c.target for c in scenario.changes})
        if scenario is not None
        else set()
    )
    ins = [
        f"{comp}.{n}"
        for n, v in f.variables.items()
        if v.causality == "input"
        and v.type == "Real"
        and f"{comp}.{n}" not in ends
        and (n in declared or f"{comp}.{n}" in targets)
    ]
    want = starts | set(extra)
    outs = [f"{comp}.{n}" for n in declared if f"{comp}.{n}" in want and f"{comp}.{n}" not in ins]
    outs += [
        f"{comp}.{n}"
        for n, v in f.variables.items()
        if v.causality == "output" and f"{comp}.{n}" in starts and f"{comp}.{n}" not in outs
    ]
    outs += [e for e in extra if e not in outs and e not in ins]
    return outs, ins


def columns(
    system: SystemStructure, fmus: dict[str, LoadedFMU], scenario: Scenario | None
) -> list[str]:
    """``time``, then per component in SSD order its :func:`layout` (read variables, then
    unconnected inputs); every name is ``component.variable``."""
    cols = ["time"]
    for c in system.components:
        outs, ins = layout(system, fmus, c, scenario)
        cols += outs + ins
    return cols
