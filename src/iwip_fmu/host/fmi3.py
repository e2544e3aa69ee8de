"""FMI 3.0 adapter of the host's instance API (:mod:`~iwip_fmu.host.instance`): only what FMI 3.0 spells
its own way -- no ``SetupExperiment`` (the experiment goes to ``fmi3EnterInitializationMode``),
``nValues`` after the values of every getter and setter, ``fmi3DoStep``'s four out-arguments,
``Float64``/``Int32``/``Boolean`` (C ``bool``) values and the logger's signature.

One SSP 1.0 file runs a folder of FMI 2.0 FMUs, one of FMI 3.0 FMUs, or a mix
(:func:`iwip_fmu.host.loading.load_fmu` reads either); value references are resolved by
name from each FMU's own modelDescription.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

from fmpy.fmi3 import (
    fmi3Boolean,
    fmi3Float64,
    fmi3Int32,
    fmi3IntermediateUpdateCallback,
    fmi3LogMessageCallback,
    fmi3String,
    fmi3ValueReference,
)

from iwip_fmu.fmi_names import Call, call_name, setter_call

from .instance import Instance
from .libraries import LOGS, instance_opened, log_message, new_log
from .loading import FATAL, CosimError, LoadedFMU

__all__ = ["Fmi3Instance", "instantiate", "set_args"]


def _logger(env, status, category, message):  # pragma: no cover - called from C
    log_message(env, status, message)


_LOGGER: list = []  # the ctypes callback object, alive for the process


def set_args(v: Any, value: Any) -> tuple:
    """``(vr, 1, values, 1)`` for the ``fmi3Set<type>`` call setting the variable ``v``."""
    vr = (fmi3ValueReference * 1)(v.valueReference)
    if v.type == "Real":
        return vr, 1, (fmi3Float64 * 1)(float(value)), 1
    if v.type in ("Integer", "Enumeration"):
        return vr, 1, (fmi3Int32 * 1)(int(value)), 1
    if v.type == "Boolean":
        return vr, 1, (fmi3Boolean * 1)(bool(value)), 1
    return vr, 1, (fmi3String * 1)(str(value).encode()), 1


class Fmi3Instance(Instance):
    """One instantiated FMI 3.0 FMU (``fmi3Instance``)."""

    __slots__ = ("experiment", "_ev", "_term", "_early", "_last")
    fmi_major = 3
    VALUES_CALL = "{f}({c}, {vr}, {n}, {buf}, {n})"
    STEP_CALL = "{f}({c}, t, h, True, *{outs})"

    def __init__(self, name: str = "", fmu: LoadedFMU | None = None):
        super().__init__(name, fmu)
        self.experiment = (False, 0.0, 0.0, False, 0.0)
        self._ev, self._term, self._early = fmi3Boolean(), fmi3Boolean(), fmi3Boolean()
        self._last = fmi3Float64()

    def step_outs(self) -> tuple:
        """``fmi3DoStep``'s four out-arguments (eventHandlingNeeded, terminateSimulation,
        earlyReturn, lastSuccessfulTime) as ``byref`` objects, and the terminateSimulation flag."""
        return (
            ctypes.byref(self._ev),
            ctypes.byref(self._term),
            ctypes.byref(self._early),
            ctypes.byref(self._last),
        ), self._term

    def setup(self, t0: float, t1: float) -> int:
        """Keep the experiment (no tolerance, stop time ``t1``) for :meth:`Fmi3Instance.enter_init`."""
        self.experiment = (False, 0.0, float(t0), True, float(t1))
        return 0

    def enter_init(self) -> int:
        """``fmi3EnterInitializationMode(c, toleranceDefined, tolerance, t0, stopDefined, t1)``."""
        return self._fn(Call.ENTER_INIT)(self.component, *self.experiment)

    def set_reals(self, vr, n: int, values) -> int:
        """``fmi3SetFloat64(c, vr, n, values, n)``."""
        return self.setReal(self.component, vr, n, values, n)

    def get_reals(self, vr, n: int, values) -> int:
        """``fmi3GetFloat64(c, vr, n, values, n)``."""
        return self.getReal(self.component, vr, n, values, n)

    def do_step(self, t: float, h: float) -> int:
        """``fmi3DoStep(c, t, h, noSetFMUStatePriorToCurrentPoint = true, *out-arguments)``."""
        return self.doStep(self.component, t, h, True, *self.step_outs()[0])

    def set_value(self, var: str, value: Any) -> int:
        """``fmi3Set<type>`` of one variable by name."""
        v = self.fmu.variables[var]
        return self._fn(setter_call(v.type))(self.component, *set_args(v, value))


def instantiate(f: LoadedFMU, name: str) -> Fmi3Instance:
    """``fmi3InstantiateCoSimulation`` of ``f`` as ``name`` (loggingOn, the dispatching logger).

    Raises ``iwip_fmu.orchestration.CosimError`` naming the instance, the file and the FMU's last log message.
    """
    inst = Fmi3Instance(name, f)
    inst.env, inst.log = new_log()
    if not _LOGGER:
        _LOGGER.append(fmi3LogMessageCallback(_logger))
    fn = f.slave._functions
    try:
        c = fn[call_name(Call.INSTANTIATE, 3)](
            name.encode(),
            f.model_description.guid.encode(),
            str(Path(f.unzip_dir, "resources")).encode() + b"/",
            False,
            True,
            False,
            False,
            None,
            0,
            ctypes.c_void_p(inst.env),
            _LOGGER[0],
            fmi3IntermediateUpdateCallback(),
        )
    except Exception as e:
        c = None
        inst.log.append((FATAL, f"{type(e).__name__}: {e}"))
    if not c:
        LOGS.pop(inst.env, None)
        m = inst.last_log()
        raise CosimError(
            f"{name}: {inst.name_of(Call.INSTANTIATE)} failed ({f.path.name}){': ' + m if m else ''}"
        )
    inst.component = c
    instance_opened(str(f.unzip_dir))
    inst.doStep = fn[call_name(Call.DO_STEP, 3)]
    inst.getReal = fn[call_name(Call.GET_REAL, 3)]
    inst.setReal = fn[call_name(Call.SET_REAL, 3)]
    return inst
