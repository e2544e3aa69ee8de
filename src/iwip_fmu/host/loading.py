"""Load an FMI 2.0 or 3.0 co-simulation FMU into the process (:func:`~iwip_fmu.host.loading.load_fmu`): one read of
its modelDescription, one extraction (:func:`iwip_fmu.host.libraries.shared_unzip_dir`), its
library loaded and kept (:func:`iwip_fmu.host.libraries.keep_loaded`), cached per file while
its size and mtime do not change; plus the errors and status codes of the host side.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from iwip_fmu.errors import IwipError
from iwip_fmu.fmi_names import STATUS_NAMES, TYPES2, fmi_version_of

from .libraries import keep_loaded, shared_unzip_dir

__all__ = [
    "CosimError",
    "FmuLoadError",
    "OK",
    "WARNING",
    "DISCARD",
    "ERROR",
    "FATAL",
    "PENDING",
    "STATUS",
    "STATUS_NAMES",
    "VarInfo",
    "Interface",
    "Var",
    "LoadedFMU",
    "fmi_version_of",
    "load_fmu",
    "interface_of_fmus",
]

#: FMI status codes -> names (lower case).
STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
#: FMI status codes, as in ``fmi2Error`` / ``fmi3Error``.
OK, WARNING, DISCARD, ERROR, FATAL, PENDING = range(6)


class CosimError(IwipError):
    """An FMU failed during the run: the message names the instance, the FMI call and the time."""


class FmuLoadError(IwipError):
    """A ``.fmu`` is missing, corrupt or not a co-simulation FMU 2.0/3.0 (before any step)."""


@dataclass(frozen=True)
class VarInfo:
    """What the scenario checks need to know about an FMU variable."""

    causality: str  # parameter, input, output, local, calculatedParameter, independent
    variability: str  # constant, fixed, tunable, discrete, continuous
    type: str  # Real, Integer, Boolean, String, Enumeration


#: ``{component: {variable: VarInfo}}``
Interface = dict[str, dict[str, VarInfo]]


@dataclass(frozen=True)
class Var:
    """An FMI 3.0 variable as the master sees it: ``type`` in FMI 2.0's names
    (:data:`iwip_fmu.fmi_names.TYPES2`), ``fmi_type`` as the modelDescription has it."""

    name: str
    valueReference: int
    causality: str
    variability: str
    type: str
    start: Any
    fmi_type: str
    unit: str | None = None
    declaredType: Any = None


@dataclass
class LoadedFMU:
    """An extracted FMU with its library loaded (cached per file for the process).

    ``slave`` is fmpy's ``FMU2Slave`` / ``FMU3Slave``, library loaded, not instantiated through
    fmpy; ``variables`` maps names to fmpy's FMI 2.0 ScalarVariables or to :class:`Var`.
    """

    path: Path
    model_description: Any
    unzip_dir: Path
    slave: Any
    variables: dict[str, Any]
    stamp: tuple
    fmi_major: int = 2

    @property
    def fmi_version(self) -> str:
        """``"2.0"`` or ``"3.0"``."""
        return f"{self.fmi_major}.0"

    def interface(self) -> dict[str, VarInfo]:
        """``{variable: VarInfo}`` from the modelDescription."""
        return {n: VarInfo(v.causality, v.variability, v.type) for n, v in self.variables.items()}

    def feedthrough(self) -> dict[str, set[str] | None]:
        """``{output: inputs it depends on}`` (None = all, attribute missing)."""
        deps: dict[str, set[str] | None] = {}
        for u in self.model_description.outputs:
            deps[u.variable.name] = (
                None if u.dependencies is None else {v.name for v in u.dependencies}
            )
        for n, v in self.variables.items():
            if v.causality == "output" and n not in deps:
                deps[n] = None
        return deps

    def is_current(self) -> bool:
        """The file still has the size and mtime it was loaded with."""
        try:
            st = self.path.stat()
        except OSError:
            return False
        return (st.st_size, st.st_mtime_ns) == self.stamp


_CACHE: dict[Path, LoadedFMU] = {}


def load_fmu(path: str | Path, component: str = "") -> LoadedFMU:
    """Read, extract and load an FMI 2.0 or 3.0 co-simulation FMU (cached while its size and
    mtime do not change). Raises :exc:`FmuLoadError` naming the component and file."""
    p = Path(path).resolve()
    who = f"{component}: " if component else ""
    if not p.is_file():
        raise FmuLoadError(
            f"{who}{p}: FMU not found (build the FMUs with `iwip-fmu build` or pass --fmu-dir)"
        )
    st = p.stat()
    stamp = (st.st_size, st.st_mtime_ns)
    hit = _CACHE.get(p)
    if hit is not None and hit.stamp == stamp:
        return hit
    major = 3 if fmi_version_of(p).startswith("3.") else 2
    try:
        md = read_model_description(str(p), validate=False)
    except Exception as e:
        raise FmuLoadError(f"{who}{p}: not a readable FMU: {e}") from None
    if major == 3 and md.coSimulation is None:
        raise FmuLoadError(f"{who}{p}: not an FMI 3.0 co-simulation FMU (no CoSimulation element)")
    if major == 2 and (not str(md.fmiVersion).startswith("2.") or md.coSimulation is None):
        raise FmuLoadError(
            f"{who}{p}: not an FMI 2.0 co-simulation FMU (fmiVersion {md.fmiVersion})"
        )
    try:
        unzip = Path(shared_unzip_dir(p))
        slave = (FMU3Slave if major == 3 else FMU2Slave)(
            guid=md.guid,
            unzipDirectory=str(unzip),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=component or None,
        )
        keep_loaded(slave.dll._name)  # mapped until exit, finalised then (PythonFMU #229)
    except Exception as e:
        raise FmuLoadError(f"{who}{p}: cannot extract or load the FMU's library: {e}") from None
    if major == 3:
        variables: dict[str, Any] = {
            v.name: Var(
                v.name,
                v.valueReference,
                v.causality,
                v.variability,
                TYPES2.get(v.type, v.type),
                v.start,
                v.type,
                getattr(v, "unit", None),
                getattr(v, "declaredType", None),
            )
            for v in md.modelVariables
        }
    else:
        variables = {v.name: v for v in md.modelVariables}
    lf = _CACHE[p] = LoadedFMU(p, md, unzip, slave, variables, stamp, major)
    return lf


def interface_of_fmus(sources: Mapping[str, str | Path]) -> Interface:
    """``{component: {variable: VarInfo}}`` from the modelDescriptions of ``{component: .fmu path}``."""
    return {c: load_fmu(p, c).interface() for c, p in sources.items()}
