"""What the FMI 2.0 and FMI 3.0 slave bases share (no pythonfmu import: both versions use it).

:class:`SlaveCore` is mixed into :class:`iwip_fmu.slave.fmi2.AdapterSlave` (pythonfmu,
FMI 2.0) and :class:`iwip_fmu.slave.fmi3.AdapterSlave3` (pythonfmu3, FMI 3.0), before
the pythonfmu base. It holds the version-independent part: the table-driven registration
of the variables, the co-simulation state machine (FMI 2.0 section 4.2.4, FMI 3.0 section
4.2.1: Instantiated, Initialization Mode, Step Mode, Terminated), the step checks and the
snap to ``h``, the setter checks and their messages, the provisional output getters and
:meth:`SlaveCore.bad_inputs`/:meth:`SlaveCore.bad_outputs`.

Messages name the FMI calls by role (:class:`iwip_fmu.fmi_names.Call`): :meth:`SlaveCore.call_name`
gives the standard's name in the base's version (:attr:`SlaveCore.FMI_VERSION`), so the same
code writes ``fmi2DoStep`` in an FMI 2.0 FMU and ``fmi3DoStep`` in an FMI 3.0 one (no text is
rewritten). What else a version names differently is a class attribute of its base
(:meth:`SlaveCore.type_name`). Each base supplies ``fail``, ``log`` and the modelDescription;
the helpers :func:`fmt`, :func:`unit_definitions`, :func:`variable_attrs`,
:func:`add_bounds` and :func:`default_experiment` write what both modelDescriptions share.
"""

from __future__ import annotations

import math
import operator
import sys
import uuid
import weakref
from typing import ClassVar
from xml.etree.ElementTree import Element, SubElement

from ..errors import StateError
from ..fmi_names import NAMES, Call
from ..model import state as S
from ..model import variables as V
from .state import FmuState, decode

#: relative tolerance of the snap to the nominal step ``h`` (libcosim passes 1 ms as e.g.
#: 0.0009999999999994458 s: integer-ns time points differenced as doubles)
STEP_RTOL = 1e-6

#: Python type of each table type, a placeholder returned with an error, the start of a variable without one
CASTS = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
DUMMY = {"Real": float("nan"), "Integer": 0, "Boolean": False, "String": ""}
ZERO = {"Real": 0.0, "Integer": 0, "Boolean": False, "String": ""}
#: the getter and setter call of each table type
GETTERS = {
    "Real": Call.GET_REAL,
    "Integer": Call.GET_INTEGER,
    "Boolean": Call.GET_BOOLEAN,
    "String": Call.GET_STRING,
}
SETTERS = {
    "Real": Call.SET_REAL,
    "Integer": Call.SET_INTEGER,
    "Boolean": Call.SET_BOOLEAN,
    "String": Call.SET_STRING,
}

# the co-simulation states (FMI 2.0 section 4.2.4, FMI 3.0 section 4.2.1)
INSTANTIATED, INITIALIZATION, STEP_MODE, TERMINATED = (
    "instantiated",
    "initialization mode",
    "step mode",
    "terminated",
)
MODES = (INSTANTIATED, INITIALIZATION, STEP_MODE, TERMINATED)
#: most value-reference lists a setter or getter cache keeps (then it starts again)
CACHE_MAX = 256

#: The build this core belongs to: its package name, ``iwip_fmu_core_<hash>`` inside an FMU
#: (the hash of the core, the slave script and the FMI version: :mod:`iwip_fmu.export.builder`),
#: ``iwip_fmu`` in the source tree. Part of the GUID / instantiation token and of a saved state.
BUILD_ID = __name__.partition(".")[0]


def instantiation_token(spec: V.FmuSpec, fmi_version: int) -> str:
    """The GUID (FMI 2.0) / ``instantiationToken`` (FMI 3.0) of ``spec`` built from this core.

    A name-based UUID of the version, the model and :data:`BUILD_ID`: every build of other
    sources gets another one, and the slave knows its own at run time (a saved state carries it).
    """
    key = f"iwip-fmu/fmi{fmi_version}/{spec.name}/{BUILD_ID}"
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, key)) + "}"


def fmt(value, type_: str) -> str:
    """``value`` of table type ``type_`` as a modelDescription attribute (shortest-repr Reals)."""
    if type_ == "Boolean":
        return "true" if value else "false"
    if type_ == "Real":
        return repr(float(value))
    return str(value)


def unit_definitions(units) -> Element:
    """The ``UnitDefinitions`` element of the unit names ``units`` (base units from ``V.UNITS``)."""
    ud = Element("UnitDefinitions")
    for name in units:
        u = SubElement(ud, "Unit", name=name)
        exps = V.UNITS[name]
        if exps:
            SubElement(u, "BaseUnit", {k: str(e) for k, e in exps.items()})
    return ud


def default_experiment(root: Element, spec: V.FmuSpec) -> None:
    """Append ``DefaultExperiment`` (start 0, the table's stop time and step) to ``root``."""
    SubElement(
        root,
        "DefaultExperiment",
        startTime="0.0",
        stopTime=repr(spec.stop_time),
        stepSize=repr(spec.step),
    )


def variable_attrs(i: int, v: V.Var) -> dict:
    """Name, value reference ``i``, description, causality, variability (and ``initial``) of ``v``."""
    attrs = {
        "name": v.name,
        "valueReference": str(i),
        "description": v.description,
        "causality": v.causality,
        "variability": v.variability,
    }
    if v.causality == "output":
        attrs["initial"] = "calculated"
    return attrs


def add_bounds(attrs: dict, v: V.Var) -> dict:
    """Add ``unit`` (Reals), ``min`` and ``max`` (Reals and Integers) of ``v`` to ``attrs``."""
    if v.type == "Real" and v.unit:
        attrs["unit"] = v.unit
    if v.type in ("Real", "Integer"):
        for key in ("min", "max"):
            b = getattr(v, key)
            if b is not None:
                attrs[key] = fmt(b, v.type)
    return attrs


class SlaveCore:
    """The version-independent part of the IWIP slave bases (mixed in before the pythonfmu base)."""

    spec: ClassVar[V.FmuSpec]
    #: the FMI major version of the base (2 or 3): the call names of the messages
    FMI_VERSION: ClassVar[int] = 2

    def call_name(self, call: Call | str) -> str:
        """The standard's name of ``call`` in this base's FMI version (a string is taken as it is)."""
        return call if isinstance(call, str) else NAMES[self.FMI_VERSION][call]

    def declare(self, kinds: dict, causality, variability, initial) -> None:
        """Register every variable of :attr:`SlaveCore.spec` (pythonfmu classes ``kinds`` and enums), set its start.

        Called by the base's ``__init__`` after the pythonfmu base's; the output getters
        answer :meth:`SlaveCore.provisional_outputs` before initialisation.
        """
        spec = self.spec
        self.modelName = spec.name
        self.description = spec.description
        self.guid = instantiation_token(spec, self.FMI_VERSION)  # pythonfmu writes it (FMI 2.0)
        self._own_class()
        self.start_time = 0.0
        self.fmu_state = INSTANTIATED
        self.time = 0.0
        self._last_step = 0.0
        self.input_names = spec.names("input")
        self.output_names = spec.names("output")
        self._type: dict[int, str] = {}
        self._var: dict[int, V.Var] = {}
        for v in spec.variables:
            setattr(self, v.name, CASTS[v.type](ZERO[v.type] if v.start is None else v.start))
            sv = kinds[v.type](
                v.name,
                causality=getattr(causality, v.causality),
                variability=getattr(variability, v.variability),
                description=v.description,
                initial=initial.calculated if v.causality == "output" else None,
            )
            self.register_variable(sv)
            self._type[sv.value_reference] = v.type
            self._var[sv.value_reference] = v
        index = {name: i for i, name in enumerate(self.output_names)}
        for vr, v in self._var.items():
            if v.name in index:
                self.vars[vr].getter = self._getter(v.name, index[v.name])
        self._enter(INSTANTIATED)

    # --- the state machine ---------------------------------------------------------------

    def _enter(self, state: str) -> None:
        self.fmu_state = state
        settable = {t: {} for t in CASTS}
        for vr, v in self._var.items():
            if state == TERMINATED or v.causality == "output":
                continue
            if (
                v.causality == "input"
                or v.variability == "tunable"
                or state in (INSTANTIATED, INITIALIZATION)
            ):
                settable[v.type][vr] = v.name
        self._settable = settable
        self._set_names: dict[tuple, tuple[str, ...]] = {}
        self._real_get: dict[tuple, operator.attrgetter] = {}

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        if self.fmu_state != INSTANTIATED:
            n = self.call_name
            return self.fail(
                f"{n(Call.SETUP)} in {self.fmu_state} (allowed only after {n(Call.INSTANTIATE)})"
            )
        self.start_time = self.time = float(start_time)

    def enter_initialization_mode(self):
        if self.fmu_state != INSTANTIATED:
            n = self.call_name
            return self.fail(
                f"{n(Call.ENTER_INIT)} in {self.fmu_state} "
                f"(allowed only after {n(Call.INSTANTIATE)})"
            )
        self._enter(INITIALIZATION)

    def exit_initialization_mode(self):
        if self.fmu_state != INITIALIZATION:
            return self.fail(
                f"{self.call_name(Call.EXIT_INIT)} in {self.fmu_state} "
                "(allowed only in initialization mode)"
            )
        if self.initialize():
            self.time = self.start_time
            self._enter(STEP_MODE)

    def terminate(self):
        if self.fmu_state != STEP_MODE:
            return self.fail(
                f"{self.call_name(Call.TERMINATE)} in {self.fmu_state} "
                "(allowed only after initialization)"
            )
        self._enter(TERMINATED)
        self.on_terminate()

    def do_step(self, current_time, step_size):
        if self.fmu_state != STEP_MODE:
            n = self.call_name
            return self.fail(
                f"{n(Call.DO_STEP)} at t={current_time!r} s in {self.fmu_state} "
                f"(allowed only between {n(Call.EXIT_INIT)} and {n(Call.TERMINATE)})"
            )
        if not 0.0 < step_size < math.inf:  # NaN fails too
            return self.fail(
                f"{self.call_name(Call.DO_STEP)}: communicationStepSize must be finite and > 0, "
                f"got {step_size!r} at t={current_time!r} s"
            )
        time = self.time
        if current_time != time and abs(current_time - time) > STEP_RTOL * max(
            step_size, self._last_step
        ) + 1e-12 * abs(time):
            return self.fail(
                f"{self.call_name(Call.DO_STEP)}: currentCommunicationPoint {current_time!r} s differs from "
                f"the FMU's time {self.time!r} s (the end of the last step)"
            )
        h = getattr(self, "h", 0.0)
        dt = h if step_size == h or abs(step_size - h) <= STEP_RTOL * h else step_size
        self.time = current_time + step_size
        self._last_step = step_size
        return self.step(current_time, dt)

    # --- what a slave implements -------------------------------------------------------

    def initialize(self) -> bool:
        """Build the model from the parameters (``fmi2/fmi3ExitInitializationMode``); False after ``fail``."""
        return True

    def step(self, t: float, dt: float) -> bool:
        """Advance from ``t`` over ``dt`` (already checked and snapped); False after ``fail``."""
        return True

    def on_terminate(self) -> None:
        """Release resources at ``fmi2/fmi3Terminate``."""

    def provisional_outputs(self) -> tuple | None:
        """Outputs in Initialization Mode (``output_names`` order), or None for the stored values.

        Called by the output getters before initialisation; must not raise nor change state.
        """
        return None

    def initialized(self) -> bool:
        """True once ``fmi2/fmi3ExitInitializationMode`` has succeeded."""
        return self.fmu_state in (STEP_MODE, TERMINATED)

    # --- getters and setters -------------------------------------------------------------

    def get_boolean(self, vrs):
        return self._get(vrs, "Boolean")

    def get_string(self, vrs):
        return self._get(vrs, "String")

    def set_boolean(self, vrs, values):
        self._set(vrs, values, "Boolean")

    def set_string(self, vrs, values):
        self._set(vrs, values, "String")

    # Fast paths: a setter checks a value-reference list once per FMI state and keeps its
    # variable names (_set_names), a Real getter keeps one attrgetter per list in step mode
    # (_real_get); both are emptied by every state change (_enter) and bounded (CACHE_MAX).

    def _set(self, vrs, values, type_: str):
        key = (type_, *vrs)
        names = self._set_names.get(key)
        if names is None:
            table = self._settable[type_]
            if not all(vr in table for vr in vrs):
                return self._refuse_set(vrs, values, type_)
            if len(self._set_names) >= CACHE_MAX:
                self._set_names.clear()
            names = self._set_names[key] = tuple(table[vr] for vr in vrs)
        self.__dict__.update(zip(names, values))

    def _cache_reals(self, key: tuple) -> None:
        """Keep an attrgetter for the (checked) Real value references ``key`` once initialised."""
        if self.initialized():
            if len(self._real_get) >= CACHE_MAX:
                self._real_get.clear()
            self._real_get[key] = operator.attrgetter(*(self._var[vr].name for vr in key))

    def type_name(self, type_: str) -> str:
        """The FMI name of table type ``type_`` in messages (FMI 2.0: the table's)."""
        return type_

    def set_call(self, type_: str) -> str:
        """The FMI setter of table type ``type_``."""
        return self.call_name(SETTERS[type_])

    def get_call(self, type_: str) -> str:
        """The FMI getter of table type ``type_``."""
        return self.call_name(GETTERS[type_])

    def _bad_reference(self, call: str, vr: int, type_: str) -> bool:
        v = self._var.get(vr)
        if v is None:
            return self.fail(f"{call}: unknown value reference {vr}")
        return self.fail(
            f"{call}: variable '{v.name}' (value reference {vr}) is {self.type_name(v.type)}, "
            f"not {self.type_name(type_)}"
        )

    def _refuse_reference(self, call: str, vr: int, type_: str) -> bool:
        return self._bad_reference(call, vr, type_)

    def _refuse_set(self, vrs, values, type_: str) -> bool:
        call = self.set_call(type_)
        for vr in vrs:
            if self._type.get(vr) != type_:
                return self._refuse_reference(call, vr, type_)
            if vr in self._settable[type_]:
                continue
            v = self._var[vr]
            if v.causality == "output":
                return self.fail(f"{call}: variable '{v.name}' is an output; outputs cannot be set")
            if self.fmu_state == TERMINATED:
                return self.fail(
                    f"{call}: variable '{v.name}' cannot be set after "
                    f"{self.call_name(Call.TERMINATE)}"
                )
            return self.fail(
                f"{call}: parameter '{v.name}' is fixed; it can be set only before "
                f"{self.call_name(Call.EXIT_INIT)}"
            )
        return self.fail(f"{call}: refused")

    def _getter(self, name: str, i: int):
        def get():
            if not self.initialized():
                try:
                    y = self.provisional_outputs()
                except Exception:  # a getter must not raise (fmi2Fatal/fmi3Fatal): exit_initialization_mode reports it
                    y = None
                if y is not None:
                    return y[i]
            return getattr(self, name)

        return get

    # --- errors ----------------------------------------------------------------------------

    def bad_inputs(self, t: float, call: Call | str = Call.DO_STEP) -> bool:
        """Fail naming ``call`` and the first non-finite input (slow path, after a cheap check failed)."""
        call = self.call_name(call)
        for name in self.input_names:
            v = getattr(self, name)
            if not math.isfinite(v):
                return self.fail(f"{call}: input '{name}' must be finite, got {v!r} at t={t!r} s")
        return self.fail(f"{call}: non-finite input at t={t!r} s")

    def bad_outputs(self, t: float, values, call: Call | str = Call.DO_STEP) -> bool:
        """Fail naming ``call`` and the first non-finite value of ``values`` (``output_names`` order)."""
        call = self.call_name(call)
        for name, v in zip(self.output_names, values):
            if not math.isfinite(v):
                return self.fail(
                    f"{call}: output '{name}' would become {v!r} at t={t!r} s from finite inputs "
                    "(check parameters and step size)"
                )
        return self.fail(f"{call}: non-finite output at t={t!r} s")

    # --- the FMU state (fmi2GetFMUstate... / fmi3GetFMUState..., issue 23) --------------------
    # pythonfmu(3) calls _get_fmu_state / _set_fmu_state on the instance and keeps the returned
    # object as the host's FMUstate (freed by a DECREF); it serializes with the *class* methods
    # _fmu_state_to_bytes / _fmu_state_from_bytes. So that those can report to the right
    # instance, every instance owns its class: each instantiation leaves a fresh subclass of the
    # script's class as the module attribute pythonfmu instantiates next (_own_class).

    _state_base: ClassVar[type | None] = None
    _owner: ClassVar[weakref.ref | None] = None
    _shared: ClassVar[bool] = False

    def _own_class(self) -> None:
        cls = type(self)
        other = cls._state_owner()  # after fmi2Reset: the replaced instance of the same name
        if cls.__dict__.get("_shared") or (
            other is not None and other is not self and other.instance_name != self.instance_name
        ):
            # two live instances of one class (instantiated concurrently from two threads): no
            # owner, so a refusal is reported by fmi2SetFMUstate instead of the wrong instance
            cls._owner, cls._shared = None, True
        else:
            cls._owner = weakref.ref(self)
        module = sys.modules.get(cls.__module__)
        if module is None or getattr(module, cls.__name__, None) is not cls:
            return
        base = cls._state_base or cls
        fresh = type(cls)(
            cls.__name__,
            (base,),
            {
                "__module__": cls.__module__,
                "__qualname__": cls.__qualname__,
                "__doc__": cls.__doc__,
                "_state_base": base,
                "_owner": None,
                "_shared": False,
            },
        )
        setattr(module, cls.__name__, fresh)

    @classmethod
    def _state_owner(cls):
        ref = cls.__dict__.get("_owner")
        return ref() if ref is not None else None

    @classmethod
    def state_identity(cls) -> dict:
        """What a saved state must match: model identifier, FMI version, GUID/token, build."""
        return {
            "model": cls.spec.name,
            "fmi": cls.FMI_VERSION,
            "token": instantiation_token(cls.spec, cls.FMI_VERSION),
            "build": BUILD_ID,
        }

    @classmethod
    def _state_call(cls, call: Call) -> str:
        return NAMES[cls.FMI_VERSION][call]

    @classmethod
    def _no_state(cls) -> str:
        return (
            f"{cls.spec.name} does not save or restore its state "
            f"(canGetAndSetFMUstate is false: {cls.spec.no_state_reason})"
        )

    def model_state(self) -> dict | None:
        """The slave's model state beyond its variables, as plain values (step mode and later).

        Overridden by the slave scripts (the plant's :meth:`iwip_fmu.model.plant.Plant.get_state`,
        the controller's integral, the observer's filter state); None: nothing.
        """
        return None

    @classmethod
    def restore_model(cls, values: dict, model: dict | None) -> dict:
        """The private attributes that restore ``model`` (:meth:`~iwip_fmu.slave.common.SlaveCore.model_state`, None before
        initialisation) given the saved variable ``values``; raises
        :class:`~iwip_fmu.errors.StateError` (or the model's ``ParameterError``) when it does not fit.
        Must not touch any instance: it also checks deserialized buffers."""
        if model is not None:
            raise StateError("this FMU saves no model state")
        return {}

    def capture_state(self) -> dict:
        """Everything that decides the future outputs, as plain values (the body of a state)."""
        mode = self.fmu_state
        return {
            "mode": mode,
            "time": self.time,
            "start_time": self.start_time,
            "last_step": self._last_step,
            "values": [CASTS[v.type](getattr(self, v.name)) for v in self.spec.variables],
            "model": self.model_state() if mode in (STEP_MODE, TERMINATED) else None,
        }

    @classmethod
    def plan_restore(cls, data) -> tuple[str, dict]:
        """``(mode, attributes)`` restoring the state body ``data``, every field checked first
        (new model objects each time; no instance is touched). Raises :exc:`~iwip_fmu.errors.StateError`."""
        keys = {"mode", "time", "start_time", "last_step", "values", "model"}
        if not isinstance(data, dict) or set(data) != keys:
            raise StateError(f"the state must have the fields {sorted(keys)}")
        mode = data["mode"]
        if mode not in MODES:
            raise StateError(f"state field mode must be one of {MODES}, got {mode!r}")
        attrs = {
            "time": S.number(data["time"], "time"),
            "start_time": S.number(data["start_time"], "start_time"),
            "_last_step": S.number(data["last_step"], "last_step"),
        }
        variables = cls.spec.variables
        values = S.array(data["values"], "values", len(variables))
        for v, x in zip(variables, values):
            what = f"values[{v.name}]"
            if v.type == "Real":
                x = S.number(x, what)
            elif v.type == "Integer":
                x = S.integer(x, what, -(2**31), 2**31 - 1)
            elif not isinstance(x, CASTS[v.type]):
                raise StateError(f"state field {what} must be a {v.type}, got {type(x).__name__}")
            attrs[v.name] = x
        model = data["model"]
        if (model is None) != (mode in (INSTANTIATED, INITIALIZATION)):
            raise StateError(f"state field model does not fit mode {mode!r}")
        attrs.update(cls.restore_model(dict(attrs), model))
        return mode, attrs

    @classmethod
    def _mismatch(cls, identity: dict) -> str:
        mine = cls.state_identity()
        name = cls.spec.name
        if identity.get("model") != mine["model"]:
            return f"the state is of FMU {identity.get('model')!r}, this FMU is {name!r}"
        if identity.get("fmi") != mine["fmi"]:
            return f"the state is of an FMI {identity.get('fmi')} FMU, this is FMI {mine['fmi']}"
        if identity.get("build") != mine["build"]:
            return (
                f"the state is from another build of {name} (core {identity.get('build')!r}, "
                f"this FMU's is {mine['build']!r})"
            )
        if identity != mine:
            return f"the state's GUID/instantiation token {identity.get('token')!r} is not {name}'s"
        return ""

    def _get_fmu_state(self):
        """pythonfmu's hook of ``fmi2GetFMUstate``/``fmi3GetFMUState``: an :class:`~iwip_fmu.slave.state.FmuState`."""
        if not self.spec.handles_state:
            self.fail(f"{self.call_name(Call.GET_STATE)}: {self._no_state()}")
            return FmuState(None, None, self._no_state())
        return FmuState(self.state_identity(), self.capture_state())

    def _set_fmu_state(self, state) -> None:
        """pythonfmu's hook of ``fmi2SetFMUstate``/``fmi3SetFMUState``: continue from ``state``.

        Everything is checked before anything changes: a refused state leaves the instance as it
        was (``fmi2Error``/``fmi3Error``, the message says why).
        """
        call = self.call_name(Call.SET_STATE)
        if not self.spec.handles_state:
            return self.fail(f"{call}: {self._no_state()}")
        if not isinstance(state, FmuState):  # another FMU's (its own core's class) or not a state
            identity = getattr(state, "identity", None)
            reason = self._mismatch(identity) if isinstance(identity, dict) else ""
            return self.fail(f"{call}: {reason or f'not an FMU state of {self.spec.name}'}")
        if state.refused:
            return self.fail(f"{call}: the state was refused: {state.refused}")
        reason = self._mismatch(state.identity or {})
        if reason:
            return self.fail(f"{call}: {reason}")
        try:
            mode, attrs = self.plan_restore(state.data)
        except Exception as e:  # a hook must not raise (fmi2Fatal): the message names it
            return self.fail(f"{call}: {_reason(e)}")
        self.__dict__.update(attrs)
        self._enter(mode)

    @classmethod
    def _fmu_state_to_bytes(cls, state) -> bytes:
        """pythonfmu's hook of ``fmi2SerializedFMUstateSize``/``fmi2SerializeFMUstate``."""
        if isinstance(state, FmuState) and not state.refused and state.identity is not None:
            try:
                return state.blob()
            except StateError as e:
                reason = str(e)
        else:
            reason = state.refused if isinstance(state, FmuState) else "not an FMU state"
        owner = cls._state_owner()
        if owner is not None:
            owner.fail(f"{cls._state_call(Call.SERIALIZE)}: {reason}")
        return b""

    @classmethod
    def _fmu_state_from_bytes(cls, buf: bytes):
        """pythonfmu's hook of ``fmi2DeSerializeFMUstate``: the :class:`~iwip_fmu.slave.state.FmuState` of ``buf``.

        A buffer of another FMU or build, truncated, altered, oversized or malformed is refused:
        the instance logs why (``fmi2Error``/``fmi3Error``) and gets a state that is refused again
        by ``fmi2SetFMUstate``; nothing of the instance changes.
        """
        try:
            if not cls.spec.handles_state:
                raise StateError(cls._no_state())
            identity, data = decode(bytes(buf))
            reason = cls._mismatch(identity)
            if reason:
                raise StateError(reason)
            cls.plan_restore(data)
            return FmuState(identity, data)
        except Exception as e:  # a hook must not raise (fmi2Fatal): the message names it
            reason = _reason(e)
        owner = cls._state_owner()
        if owner is not None:
            owner.fail(f"{cls._state_call(Call.DESERIALIZE)}: {reason}")
        return FmuState(None, None, reason)


def _reason(e: Exception) -> str:
    return str(e) if isinstance(e, (StateError, ValueError)) else f"{type(e).__name__}: {e}"
