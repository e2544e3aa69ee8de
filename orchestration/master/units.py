"""Units of the SSD's connectors against the loaded modelDescriptions (issue 27).

:func:`~iwip_fmu.orchestration.master.system.check_connections` checks every connected name, its causality and type; this
adds the unit: a connector whose SSD ``ssc:Real/@unit`` differs from the FMU variable's
``unit`` (or that the FMU declares without a unit) is refused in one line naming the SSD, the
component, the FMU file, the connector and both units, before any FMI call. A connector
without a unit in the SSD is not checked.
"""

from __future__ import annotations

from lxml import etree

from iwip_fmu.host.fmu import LoadedFMU

from ..ssp import SspError, SystemStructure

__all__ = ["connector_units", "check_connector_units"]

_SSD = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"
_SSC = "{http://ssp-standard.org/SSP1/SystemStructureCommon}"


def connector_units(system: SystemStructure) -> dict[tuple[str, str], str]:
    """``{(component, connector): unit}`` of the SSD's connectors that declare a Real unit."""
    root = etree.parse(str(system.path)).getroot()
    out: dict[tuple[str, str], str] = {}
    for comp in root.iter(f"{_SSD}Component"):
        for conn in comp.iter(f"{_SSD}Connector"):
            real = conn.find(f"{_SSC}Real")
            if real is not None and real.get("unit"):
                out[(comp.get("name"), conn.get("name"))] = real.get("unit")
    return out


def check_connector_units(system: SystemStructure, fmus: dict[str, LoadedFMU]) -> None:
    """Raise ``iwip_fmu.orchestration.SspError`` for the first connector whose unit the FMU does not declare."""
    for (comp, name), unit in connector_units(system).items():
        f = fmus.get(comp)
        v = f.variables.get(name) if f is not None else None
        if v is None:
            continue  # a missing name is check_connections' to report
        have = getattr(v, "unit", None) or getattr(getattr(v, "declaredType", None), "unit", None)
        if have != unit:
            got = f"unit {have!r}" if have else "no unit"
            raise SspError(
                f"{system.path}: component {comp!r} ({f.path.name}): connector {name!r} has unit "
                f"{unit!r} in the SSD, the FMU declares {got}"
            )
