"""The master's host side for FMI 3.0 co-simulation FMUs (``fmpy.fmi3.FMU3Slave``), next to :mod:`.fmu`.

:func:`load_any` / :func:`instantiate_any` dispatch on the FMU's ``fmiVersion``: FMI 2.0 goes
to :func:`iwip_fmu.host.fmu.load_fmu` / :func:`~iwip_fmu.host.fmu.instantiate` unchanged, FMI
3.0 to :class:`LoadedFMU3` / :class:`Instance3`. So one SSP 1.0 file runs a folder of FMI 2.0
FMUs, one of FMI 3.0 FMUs, or a mix; value references are resolved by name from each FMU's
own modelDescription.

:class:`Instance3` speaks the master's (FMI 2.0 shaped) calls: ``call("fmi2SetupExperiment",
...)`` keeps the experiment for ``fmi3EnterInitializationMode`` (FMI 3.0 has no
SetupExperiment), ``fmi2SetReal``/``fmi2GetReal`` become ``fmi3SetFloat64``/``fmi3GetFloat64``
(with ``nValues``), ``fmi2SetInteger`` ``fmi3SetInt32``, ``fmi2SetBoolean`` ``fmi3SetBoolean``
(C ``bool``), the rest by name; a name starting with ``fmi3`` is called as it is.
:meth:`Instance3.fmi_name` gives the FMI 3.0 name of a call for messages. Its
``setReal``/``doStep``/``getReal`` slots hold the FMI 3.0 functions and ``fmi3`` is true:
the steppers (:mod:`iwip_fmu.orchestration.master.stepping`, ``native/cstep.c``) call them
with FMI 3.0's signatures (``fmi3DoStep`` with its four out-arguments).

Variable types are given with FMI 2.0's names (``Float64`` -> ``Real``, ``Int32`` -> ``Integer``)
in :attr:`LoadedFMU3.variables`, so scenario checks and the master treat both versions alike;
``fmi3_type`` keeps the FMI 3.0 name.
"""

from __future__ import annotations

import ctypes
import zipfile
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

from fmpy import read_model_description
from fmpy.fmi3 import (
    FMU3Slave,
    fmi3Boolean,
    fmi3Float64,
    fmi3IntermediateUpdateCallback,
    fmi3LogMessageCallback,
)

from .fmu import (
    FATAL,
    LOGS,
    OK,
    CosimError,
    FmuLoadError,
    Instance,
    LoadedFMU,
    instance_opened,
    keep_loaded,
    load_fmu,
    shared_unzip_dir,
)
from .fmu import instantiate as instantiate2

__all__ = [
    "fmi_version_of",
    "load_any",
    "instantiate_any",
    "LoadedFMU3",
    "Instance3",
    "Var3",
    "FMI2_TYPE",
    "FMI3_CALL",
    "is_fmi3",
    "fmi_name",
    "fmi_prefix",
]

#: FMI 3.0 type -> the FMI 2.0 name the master uses
FMI2_TYPE = {
    "Float64": "Real",
    "Float32": "Real",
    "Int32": "Integer",
    "Int8": "Integer",
    "Int16": "Integer",
    "UInt8": "Integer",
    "UInt16": "Integer",
    "Boolean": "Boolean",
    "String": "String",
    "Enumeration": "Enumeration",
}
#: FMI 2.0 call -> FMI 3.0 call
FMI3_CALL = {
    "fmi2SetupExperiment": "fmi3EnterInitializationMode",
    "fmi2SetReal": "fmi3SetFloat64",
    "fmi2GetReal": "fmi3GetFloat64",
    "fmi2SetInteger": "fmi3SetInt32",
    "fmi2GetInteger": "fmi3GetInt32",
    "fmi2SetBoolean": "fmi3SetBoolean",
    "fmi2GetBoolean": "fmi3GetBoolean",
    "fmi2SetString": "fmi3SetString",
    "fmi2GetString": "fmi3GetString",
    "fmi2Instantiate": "fmi3InstantiateCoSimulation",
}


def fmi_version_of(path: str | Path) -> str:
    """``fmiVersion`` of the ``.fmu`` at ``path`` ("" if unreadable)."""
    try:
        with zipfile.ZipFile(path) as zf:
            return ElementTree.fromstring(zf.read("modelDescription.xml")).get("fmiVersion", "")
    except Exception:
        return ""


@dataclass(frozen=True)
class Var3:
    """An FMI 3.0 variable as the master sees it (``type`` in FMI 2.0's names)."""

    name: str
    valueReference: int
    causality: str
    variability: str
    type: str
    start: Any
    fmi3_type: str


@dataclass
class LoadedFMU3(LoadedFMU):
    """An extracted FMI 3.0 FMU with its library loaded (``slave``: ``fmpy.fmi3.FMU3Slave``)."""

    fmi_version: str = "3.0"


_CACHE3: dict[Path, LoadedFMU3] = {}


def _load3(p: Path, component: str) -> LoadedFMU3:
    who = f"{component}: " if component else ""
    st = p.stat()
    stamp = (st.st_size, st.st_mtime_ns)
    hit = _CACHE3.get(p)
    if hit is not None and hit.stamp == stamp:
        return hit
    try:
        md = read_model_description(str(p), validate=False)
    except Exception as e:
        raise FmuLoadError(f"{who}{p}: not a readable FMU: {e}") from None
    if md.coSimulation is None:
        raise FmuLoadError(f"{who}{p}: not an FMI 3.0 co-simulation FMU (no CoSimulation element)")
    try:
        unzip = Path(shared_unzip_dir(p))
        slave = FMU3Slave(
            guid=md.guid,
            unzipDirectory=str(unzip),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=component or None,
        )
        keep_loaded(slave.dll._name)
    except Exception as e:
        raise FmuLoadError(f"{who}{p}: cannot extract or load the FMU's library: {e}") from None
    variables = {
        v.name: Var3(
            v.name,
            v.valueReference,
            v.causality,
            v.variability,
            FMI2_TYPE.get(v.type, v.type),
            v.start,
            v.type,
        )
        for v in md.modelVariables
    }
    lf = LoadedFMU3(p, md, unzip, slave, variables, stamp)
    _CACHE3[p] = lf
    return lf


def load_any(path: str | Path, component: str = "") -> LoadedFMU:
    """:func:`iwip_fmu.host.fmu.load_fmu` for FMI 2.0, :class:`LoadedFMU3` for FMI 3.0 (cached alike)."""
    p = Path(path).resolve()
    if p.is_file() and fmi_version_of(p).startswith("3."):
        return _load3(p, component)
    return load_fmu(p, component)


class Instance3(Instance):
    """One instantiated FMI 3.0 FMU, with the master's FMI 2.0 shaped :meth:`call`."""

    __slots__ = ("experiment", "_ev", "_term", "_early", "_last")
    fmi_prefix = "fmi3"
    fmi3 = True

    def __init__(self, name: str = "", fmu: LoadedFMU | None = None):
        super().__init__(name, fmu)
        self.experiment = (False, 0.0, 0.0, False, 0.0)
        self._ev, self._term, self._early, self._last = (
            fmi3Boolean(),
            fmi3Boolean(),
            fmi3Boolean(),
            fmi3Float64(),
        )

    def step_outs(self) -> tuple:
        """``fmi3DoStep``'s four out-arguments (eventHandlingNeeded, terminateSimulation, earlyReturn,
        lastSuccessfulTime) as ``byref`` objects, and the terminateSimulation flag itself."""
        return (
            ctypes.byref(self._ev),
            ctypes.byref(self._term),
            ctypes.byref(self._early),
            ctypes.byref(self._last),
        ), self._term

    def fmi_name(self, call: str) -> str:
        """The FMI 3.0 name of the master's call ``call``."""
        if call.startswith("fmi2"):
            return FMI3_CALL.get(call, "fmi3" + call[4:])
        return call

    def call(self, function: str, *args) -> int:
        fn = self.fmu.slave._functions
        c = self.component
        if function.startswith("fmi3"):
            return fn[function](c, *args)
        if function == "fmi2SetupExperiment":
            tol_def, tol, t0, stop_def, t1 = args
            self.experiment = (bool(tol_def), float(tol), float(t0), bool(stop_def), float(t1))
            return OK
        if function == "fmi2EnterInitializationMode":
            return fn["fmi3EnterInitializationMode"](c, *self.experiment)
        if function in (
            "fmi2SetReal",
            "fmi2GetReal",
            "fmi2SetInteger",
            "fmi2GetInteger",
            "fmi2SetString",
            "fmi2GetString",
        ):
            vr, n, values = args
            return fn[FMI3_CALL[function]](c, vr, n, values, n)
        if function == "fmi2SetBoolean":
            vr, n, values = args
            return fn["fmi3SetBoolean"](
                c, vr, n, (fmi3Boolean * n)(*[bool(x) for x in values[:n]]), n
            )
        if function == "fmi2FreeInstance":
            fn["fmi3FreeInstance"](c)
            return OK
        return fn["fmi3" + function[4:]](c, *args)


def is_fmi3(inst: Instance) -> bool:
    """True for an :class:`Instance3` (the steppers then use FMI 3.0's signatures)."""
    return isinstance(inst, Instance3)


def fmi_name(inst: Instance, call: str) -> str:
    """The name of the master's call ``call`` (``"fmi2DoStep"``...) in ``inst``'s FMI version."""
    return inst.fmi_name(call) if isinstance(inst, Instance3) else call


def fmi_prefix(inst: Instance) -> str:
    """``"fmi2"`` or ``"fmi3"`` (for status names: ``fmi3Error``)."""
    return "fmi3" if isinstance(inst, Instance3) else "fmi2"


def instantiate_any(f: LoadedFMU, name: str) -> Instance:
    """:func:`iwip_fmu.host.fmu.instantiate` for FMI 2.0; ``fmi3InstantiateCoSimulation`` for :class:`LoadedFMU3`.

    Raises :class:`CosimError` naming the instance, the file and the FMU's last log message.
    """
    if not isinstance(f, LoadedFMU3):
        return instantiate2(f, name)
    inst = Instance3(name, f)
    env, q = _make_env()
    inst.env, inst.log = env, q
    fn = f.slave._functions
    try:
        c = fn["fmi3InstantiateCoSimulation"](
            name.encode(),
            f.model_description.guid.encode(),
            str(Path(f.unzip_dir, "resources")).encode() + b"/",
            False,
            True,
            False,
            False,
            None,
            0,
            ctypes.c_void_p(env),
            _LOGGER[0],
            fmi3IntermediateUpdateCallback(),
        )
    except Exception as e:
        c = None
        q.append((FATAL, f"{type(e).__name__}: {e}"))
    if not c:
        LOGS.pop(env, None)
        m = inst.last_log()
        raise CosimError(
            f"{name}: fmi3InstantiateCoSimulation failed ({f.path.name}){': ' + m if m else ''}"
        )
    inst.component = c
    instance_opened(str(f.unzip_dir))
    inst.doStep, inst.getReal, inst.setReal = (
        fn["fmi3DoStep"],
        fn["fmi3GetFloat64"],
        fn["fmi3SetFloat64"],
    )
    return inst


# FMI 3.0's logger (instanceEnvironment, status, category, message), dispatched by environment
# into the same per-instance queues as FMI 2.0's (host.fmu.LOGS).
def _log3(env, status, category, message):  # pragma: no cover - called from C
    try:
        q = LOGS.get(env or 0)
        if q is not None:
            q.append((status, message.decode("utf-8", "replace") if message else ""))
    except Exception:
        pass


_LOGGER: list = []
_NEXT = [1 << 30]  # FMI 3.0 environments, apart from host.fmu's FMI 2.0 ids


def _make_env():
    if not _LOGGER:
        _LOGGER.append(fmi3LogMessageCallback(_log3))
    env = _NEXT[0]
    _NEXT[0] += 1
    q = deque(maxlen=50)
    LOGS[env] = q
    return env, q
