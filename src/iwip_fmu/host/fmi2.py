"""FMI 2.0 adapter of the host's instance API (:mod:`~iwip_fmu.host.instance`): only what FMI 2.0 spells
its own way -- the call signatures, the callbacks struct, the value types.

Errors: a slave's reported error (bad parameter, non-finite input, wrong step size) makes
the call return ``fmi2Error`` (the native loader of every built FMU, see
:mod:`iwip_fmu.slave.fmi2`); its message reaches the logger with status 3 and is kept in the
instance's ``log``. An unexpected Python exception in the slave is ``fmi2Fatal``.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

from fmpy import calloc, free
from fmpy.fmi2 import (
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2CoSimulation,
    fmi2False,
    fmi2Integer,
    fmi2Real,
    fmi2String,
    fmi2True,
    fmi2ValueReference,
)

from iwip_fmu.fmi_names import Call, call_name, setter_call

from .instance import Instance
from .libraries import LOGS, instance_opened, log_message, new_log
from .loading import FATAL, CosimError, LoadedFMU

__all__ = ["Fmi2Instance", "instantiate", "set_args"]


def _logger(env, instance, status, category, message):  # pragma: no cover - called from C
    log_message(env, status, message)


_CALLBACKS: list = []  # the ctypes callback objects, alive for the process


def _callbacks(env: int) -> fmi2CallbackFunctions:
    if not _CALLBACKS:
        _CALLBACKS.extend(
            [
                fmi2CallbackLoggerTYPE(_logger),
                fmi2CallbackAllocateMemoryTYPE(calloc),
                fmi2CallbackFreeMemoryTYPE(free),
            ]
        )
    cb = fmi2CallbackFunctions()
    cb.logger, cb.allocateMemory, cb.freeMemory = _CALLBACKS
    cb.componentEnvironment = env
    return cb


def set_args(v: Any, value: Any) -> tuple:
    """``(vr, 1, values)`` for the ``fmi2Set<type>`` call setting the ScalarVariable ``v``."""
    vr = (fmi2ValueReference * 1)(v.valueReference)
    if v.type == "Real":
        return vr, 1, (fmi2Real * 1)(float(value))
    if v.type in ("Integer", "Enumeration"):
        return vr, 1, (fmi2Integer * 1)(int(value))
    if v.type == "Boolean":
        return vr, 1, (fmi2Boolean * 1)(1 if value else 0)
    return vr, 1, (fmi2String * 1)(str(value).encode())


class Fmi2Instance(Instance):
    """One instantiated FMI 2.0 FMU (``fmi2Component``)."""

    __slots__ = ("callbacks",)
    fmi_major = 2

    def setup(self, t0: float, t1: float) -> int:
        """``fmi2SetupExperiment(c, fmi2False, 0.0, t0, fmi2True, t1)``."""
        return self._fn(Call.SETUP)(self.component, 0, 0.0, t0, 1, t1)

    def set_reals(self, vr, n: int, values) -> int:
        """``fmi2SetReal(c, vr, n, values)``."""
        return self.setReal(self.component, vr, n, values)

    def get_reals(self, vr, n: int, values) -> int:
        """``fmi2GetReal(c, vr, n, values)``."""
        return self.getReal(self.component, vr, n, values)

    def do_step(self, t: float, h: float) -> int:
        """``fmi2DoStep(c, t, h, noSetFMUStatePriorToCurrentPoint = fmi2True)``."""
        return self.doStep(self.component, t, h, 1)

    def set_value(self, var: str, value: Any) -> int:
        """``fmi2Set<type>`` of one variable by name."""
        v = self.fmu.variables[var]
        return self._fn(setter_call(v.type))(self.component, *set_args(v, value))


def instantiate(f: LoadedFMU, name: str) -> Fmi2Instance:
    """``fmi2Instantiate`` ``f`` as ``name`` (co-simulation, loggingOn, the dispatching logger).

    Raises ``iwip_fmu.orchestration.CosimError`` naming the instance, the file and the FMU's last log message.
    """
    inst = Fmi2Instance(name, f)
    inst.env, inst.log = new_log()
    inst.callbacks = _callbacks(inst.env)
    fn = f.slave._functions
    try:
        c = fn[call_name(Call.INSTANTIATE, 2)](
            name.encode(),
            fmi2CoSimulation,
            f.model_description.guid.encode(),
            Path(f.unzip_dir, "resources").as_uri().encode(),
            ctypes.byref(inst.callbacks),
            fmi2False,
            fmi2True,
        )
    except Exception as e:
        c, _ = None, inst.log.append((FATAL, f"{type(e).__name__}: {e}"))
    if not c:
        LOGS.pop(inst.env, None)
        m = inst.last_log()
        raise CosimError(
            f"{name}: {inst.name_of(Call.INSTANTIATE)} failed ({f.path.name}){': ' + m if m else ''}"
        )
    inst.component = c
    instance_opened(str(f.unzip_dir))
    inst.doStep = fn[call_name(Call.DO_STEP, 2)]
    inst.getReal = fn[call_name(Call.GET_REAL, 2)]
    inst.setReal = fn[call_name(Call.SET_REAL, 2)]
    return inst
