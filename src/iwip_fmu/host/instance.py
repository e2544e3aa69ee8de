"""The one instance API of the host side, for FMI 2.0 and 3.0 alike.

An :class:`Instance` is one instantiated FMU (its raw component pointer), its log and the
master's prebuilt buffers. The FMI calls are methods of the same names in both versions,
implemented by the adapters :class:`iwip_fmu.host.fmi2.Fmi2Instance` and
:class:`iwip_fmu.host.fmi3.Fmi3Instance`; each returns the FMI status code:

========================  ================================  ==================================
method                    FMI 2.0                           FMI 3.0
========================  ================================  ==================================
``setup(t0, t1)``         ``fmi2SetupExperiment``           kept for ``EnterInitializationMode``
``enter_init()``          ``fmi2EnterInitializationMode``   ``fmi3EnterInitializationMode``
``exit_init()``           ``fmi2ExitInitializationMode``    ``fmi3ExitInitializationMode``
``set_reals(vr, n, x)``   ``fmi2SetReal``                   ``fmi3SetFloat64``
``get_reals(vr, n, x)``   ``fmi2GetReal``                   ``fmi3GetFloat64``
``do_step(t, h)``         ``fmi2DoStep``                    ``fmi3DoStep``
``set_value(var, x)``     ``fmi2Set<type>``                 ``fmi3Set<type>``
``terminate()``           ``fmi2Terminate``                 ``fmi3Terminate``
``reset()``               ``fmi2Reset``                     ``fmi3Reset``
``free()``                ``fmi2FreeInstance``              ``fmi3FreeInstance``
``get_state(s)``          ``fmi2GetFMUstate``               ``fmi3GetFMUState``
``set_state(s)``          ``fmi2SetFMUstate``               ``fmi3SetFMUState``
``free_state(s)``         ``fmi2FreeFMUstate``              ``fmi3FreeFMUState``
``serialize_state(s)``    ``fmi2SerializeFMUstate``         ``fmi3SerializeFMUState``
``deserialize_state``     ``fmi2DeSerializeFMUstate``       ``fmi3DeserializeFMUState``
========================  ================================  ==================================

The FMU-state calls have the same signatures in both versions; a state handle ``s`` is a
``ctypes.c_void_p`` (NULL for a new one). ``serialize_state`` returns ``(status, bytes)``
(``fmi2SerializedFMUstateSize`` first).

:meth:`Instance.name_of` names a :class:`iwip_fmu.fmi_names.Call` in the instance's version,
for messages. The hot path does not go through these methods: ``setReal``/``doStep``/
``getReal`` hold the FMU's ctypes functions, called by the master's steppers with the
version's signature (``fmi_major``; FMI 3.0: ``step_outs()``).
"""

from __future__ import annotations

import ctypes
from collections import deque
from typing import Any

from iwip_fmu.fmi_names import Call, call_name, status_name

from .libraries import LOGS, instance_freed
from .loading import ERROR, OK, WARNING, LoadedFMU

__all__ = ["Instance", "reset_instance", "terminate_instance", "free_instance"]


class Instance:
    """One instantiated FMU (base of the FMI 2.0 and 3.0 adapters).

    ``doStep``, ``getReal`` and ``setReal`` are the FMU's ctypes functions (called with
    ``component`` first); the buffer slots (``in_vr`` ... ``out_offset``) are filled by the
    master's run. ``log`` holds the last 50 ``(status, message)`` of this instance.
    """

    __slots__ = (
        "name",
        "fmu",
        "component",
        "env",
        "log",
        "doStep",
        "getReal",
        "setReal",
        "in_vr",
        "in_buf",
        "n_in",
        "out_vr",
        "out_view",
        "n_out",
        "gather",
        "out_names",
        "out_offset",
        "initialized",
        "fatal",
        "failed",
    )
    #: The FMI major version of the adapter.
    fmi_major = 0
    #: The hot-path getter/setter call as source text for the master's generated step
    #: (``{f}`` the ctypes function, ``{c}`` the component, ``{vr}``, ``{n}``, ``{buf}``).
    VALUES_CALL = "{f}({c}, {vr}, {n}, {buf})"
    #: The hot-path step call as source text (``{f}``, ``{c}``; ``{outs}`` :meth:`step_outs`).
    STEP_CALL = "{f}({c}, t, h, 1)"

    def __init__(self, name: str = "", fmu: LoadedFMU | None = None):
        self.name, self.fmu, self.component = name, fmu, None
        self.initialized = self.fatal = self.failed = False
        self.env = 0
        self.log: Any = deque(maxlen=50)

    def name_of(self, call: Call) -> str:
        """The standard's name of ``call`` in this instance's FMI version (for messages)."""
        return call_name(call, self.fmi_major)

    def status_name(self, status: int) -> str:
        """``"fmi2Error"``, ``"fmi3Warning"``... for the status code ``status``."""
        return status_name(status, self.fmi_major)

    def last_log(self) -> str:
        """The most recent Error message (else Warning-or-worse, else any), first line only.

        pythonfmu reports a Python exception as a Fatal status with a traceback; the adapters
        log their own one-line message with status Error just before, which is preferred.
        """
        for want in (lambda s: s == ERROR, lambda s: s >= WARNING, lambda s: True):
            msgs = [m for s, m in self.log if want(s) and m.strip()]
            if msgs:
                return msgs[-1].strip().splitlines()[0]
        return ""

    def call(self, function: str, *args) -> int:
        """The raw call ``function(component, *args)`` by its name in this FMU's version (e.g.
        ``"fmi2SetupExperiment"``); the FMI status. Prefer the methods below."""
        return self.fmu.slave._functions[function](self.component, *args)

    def step_outs(self) -> tuple | None:
        """The step call's out-arguments and its terminate flag, if the version has them."""
        return None

    def _fn(self, call: Call):
        return self.fmu.slave._functions[call_name(call, self.fmi_major)]

    # --- the adapters' methods (same names and arguments in every version)
    def setup(self, t0: float, t1: float) -> int:
        """Experiment from ``t0`` to ``t1`` (no tolerance)."""
        raise NotImplementedError

    def enter_init(self) -> int:
        """Enter initialisation mode."""
        return self._fn(Call.ENTER_INIT)(self.component)

    def exit_init(self) -> int:
        """Exit initialisation mode."""
        return self._fn(Call.EXIT_INIT)(self.component)

    def set_reals(self, vr, n: int, values) -> int:
        """Set ``n`` real (FMI 3.0: Float64) inputs ``vr`` (ctypes arrays) to ``values``."""
        raise NotImplementedError

    def get_reals(self, vr, n: int, values) -> int:
        """Read ``n`` real (FMI 3.0: Float64) variables ``vr`` into ``values``."""
        raise NotImplementedError

    def do_step(self, t: float, h: float) -> int:
        """One communication step from ``t`` of size ``h``."""
        raise NotImplementedError

    def set_value(self, var: str, value: Any) -> int:
        """Set the variable ``var`` (type from the modelDescription)."""
        raise NotImplementedError

    def terminate(self) -> int:
        """Terminate (the instance stays allocated)."""
        return self._fn(Call.TERMINATE)(self.component)

    def reset(self) -> int:
        """Reset to the instantiated state."""
        return self._fn(Call.RESET)(self.component)

    def free(self) -> int:
        """Free the component (never dlclose)."""
        self._fn(Call.FREE)(self.component)
        return OK

    # --- FMU state (same signatures in FMI 2.0 and 3.0)
    def get_state(self, state: ctypes.c_void_p) -> int:
        """Save the FMU's state into ``state`` (NULL: a new state; else overwritten)."""
        return self._fn(Call.GET_STATE)(self.component, ctypes.byref(state))

    def set_state(self, state: ctypes.c_void_p) -> int:
        """Restore the FMU's state from ``state``."""
        return self._fn(Call.SET_STATE)(self.component, state)

    def free_state(self, state: ctypes.c_void_p) -> int:
        """Free ``state`` and set it to NULL (FMI 2.0 section 2.1.8 says the FMU does; pythonfmu's
        layer does not); NULL is a no-op."""
        if not state:
            return OK
        st = self._fn(Call.FREE_STATE)(self.component, ctypes.byref(state))
        state.value = None
        return st

    def serialize_state(self, state: ctypes.c_void_p) -> tuple[int, bytes]:
        """``(status, the serialized state)`` of ``state`` (empty bytes on failure)."""
        size = ctypes.c_size_t()
        st = self._fn(Call.STATE_SIZE)(self.component, state, ctypes.byref(size))
        if st not in (OK, WARNING):
            return st, b""
        fn = self._fn(Call.SERIALIZE)
        buf = (fn.argtypes[2]._type_ * size.value)()
        st = fn(self.component, state, buf, size.value)
        return st, bytes(buf) if st in (OK, WARNING) else b""

    def deserialize_state(self, data: bytes, state: ctypes.c_void_p) -> int:
        """Deserialize ``data`` into ``state`` (NULL: a new state; else overwritten)."""
        fn = self._fn(Call.DESERIALIZE)
        buf = (fn.argtypes[1]._type_ * len(data)).from_buffer_copy(data)
        return fn(self.component, buf, len(data), ctypes.byref(state))


def reset_instance(inst: Instance) -> bool:
    """Reset for reuse (log cleared, flags reset); False if the FMU refused."""
    inst.log.clear()
    try:
        st = inst.reset()
    except Exception:
        st = ERROR
    if st in (OK, WARNING):
        inst.initialized = inst.fatal = inst.failed = False
        return True
    return False


def terminate_instance(inst: Instance) -> bool:
    """Terminate if initialised (the instance stays allocated); False if the call failed."""
    st = ERROR
    try:
        st = inst.terminate() if inst.initialized else OK
    except Exception:
        pass
    inst.initialized = False
    return st in (OK, WARNING)


def free_instance(inst: Instance) -> None:
    """Terminate (if initialised and not fatal) and free ``inst``, never dlclose.

    A fatal pythonfmu instance is freed without terminating it: the IWIP slaves keep the
    references pythonfmu releases twice (iwip_fmu.slave.fmi2), so freeing is safe. The
    resources folder each instantiation puts on sys.path leaves it with the last instance
    of its unzip folder (:func:`iwip_fmu.host.libraries.instance_freed`).
    """
    if inst.component is None:
        return
    try:
        if inst.initialized and not inst.fatal:
            inst.terminate()
    except Exception:
        pass
    try:
        inst.free()
    except Exception:
        pass
    inst.component = None
    LOGS.pop(inst.env, None)
    instance_freed(str(inst.fmu.unzip_dir))
