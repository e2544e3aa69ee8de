"""The FMI 3.0 twin of :mod:`iwip_fmu.fmu.adapter`: a pythonfmu3 slave base from the same tables.

The slave scripts in ``fmus/`` are written once. ``iwip-fmu build --fmi-version 3``
(:mod:`iwip_fmu.build.fmi3`) rewrites, in the copy it packs, the adapter import
(``.fmu.adapter`` -> ``.fmu.adapter3``) and the base class (``_adapter.AdapterSlave`` ->
``_adapter.Fmi3Slave``, the name pythonfmu3's binary looks for in the script); the class
body (the physics calls) is the same code. So this base offers what the scripts use from
:class:`iwip_fmu.fmu.adapter.AdapterSlave`: ``spec``, the variables as attributes,
``initialize``/``step``/``on_terminate``/``provisional_outputs``, ``fail``,
``bad_inputs``, ``bad_outputs``, ``log``, ``start_time``, ``instance_name``.

What differs from FMI 2.0 (docs/fmi3.md):

* the modelDescription (:meth:`AdapterSlave3.to_xml`, written whole from :attr:`spec`):
  ``fmiVersion="3.0"``, ``instantiationToken``, ``<Float64>``/``<Int32>``/``<Boolean>``/
  ``<String>`` variable elements carrying ``unit``/``min``/``max``/``start`` themselves,
  ``ModelStructure`` by value reference (``<Output valueReference= dependencies=>``,
  ``<InitialUnknown>``), and the independent variable ``time`` (FMI 3.0 requires exactly
  one; pythonfmu3's builder adds none). The table's variables keep their FMI 2.0 value
  references (0..n-1); ``time`` gets n. ``canHandleVariableCommunicationStepSize="true"``
  is written explicitly (pythonfmu3 0.3.4's ``to_xml`` would copy ``canSerializeFMUState``'s
  value into it);
* the state machine (FMI 3.0 section 4.2.1: Instantiated, Initialization Mode, Step Mode,
  Terminated): no ``fmi3SetupExperiment``; the start time comes from
  ``fmi3EnterInitializationMode``, which pythonfmu3 0.3.4 does not pass to Python: the FMU's
  loader (``native/pyhost_loader3.c``) hands it over first with the real binary's
  ``fmi3SetTime`` (:meth:`AdapterSlave3.set_time`);
* errors: the loader turns a message logged by :meth:`fail` (status ``fmi3Error``,
  category ``logStatusError``) into ``fmi3Error`` for the call, as the FMI 2.0 loader does;
  the FMI 2.0 call names in the scripts' messages are written with their FMI 3.0 names
  (``fmi2DoStep`` -> ``fmi3DoStep``, ``fmi2SetReal`` -> ``fmi3SetFloat64``, ...);
* log messages are plain text (FMI 3.0's logger has no printf format): no ``%`` doubling.

Same as FMI 2.0: any positive step (one within :data:`STEP_RTOL` relative of ``h`` is taken
as exactly ``h``), fixed parameters settable only before ``fmi3ExitInitializationMode``,
outputs never, nothing after ``fmi3Terminate``; unknown references and wrong types are
errors; provisional outputs in Initialization Mode. Left out deliberately: clocks,
scheduled execution, event mode, early return, intermediate update, FMU state
get/set/serialise, directional/adjoint derivatives, arrays, Float32/Int8..UInt64/Binary
variables (none in the tables).
"""
from __future__ import annotations

import math
import re
import uuid
from datetime import datetime, timezone
from typing import ClassVar
from xml.etree.ElementTree import Element, SubElement

from pythonfmu3 import Boolean, Fmi3Causality, Fmi3Initial, Fmi3Variability, Float64, Int32, String
from pythonfmu3 import Fmi3Slave as _PythonFmu3Slave
from pythonfmu3.enums import Fmi3Status

from ..model import variables as V

#: relative tolerance of the snap to the nominal step ``h`` (as :data:`iwip_fmu.fmu.adapter.STEP_RTOL`)
STEP_RTOL = 1e-6
#: the FMI 3.0 type of each table type
FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
#: FMI 2.0 call names in the scripts' messages -> FMI 3.0 names (others: ``fmi2X`` -> ``fmi3X``)
FMI3_CALLS = {"fmi2SetReal": "fmi3SetFloat64", "fmi2GetReal": "fmi3GetFloat64", "fmi2SetInteger": "fmi3SetInt32",
              "fmi2GetInteger": "fmi3GetInt32", "fmi2SetupExperiment": "fmi3EnterInitializationMode"}
#: name of the independent variable
TIME = "time"

_KINDS = {"Real": Float64, "Integer": Int32, "Boolean": Boolean, "String": String}
_CASTS = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
_DUMMY = {"Real": float("nan"), "Integer": 0, "Boolean": False, "String": ""}
_ZERO = {"Real": 0.0, "Integer": 0, "Boolean": False, "String": ""}
_CAUSALITY = {c: getattr(Fmi3Causality, c) for c in V.CAUSALITIES}
_VARIABILITY = {v: getattr(Fmi3Variability, v) for v in ("constant", "fixed", "tunable", "discrete", "continuous")}
_CALL = re.compile(r"\bfmi2(\w+)")

INSTANTIATED, INITIALIZATION, STEP_MODE, TERMINATED = "instantiated", "initialization mode", "step mode", "terminated"
# the slave scripts' name for the step state (adapter.STEP_COMPLETE)
STEP_COMPLETE = STEP_MODE


def fmi3_call(text: str) -> str:
    """``text`` with every FMI 2.0 call name replaced by its FMI 3.0 name."""
    return _CALL.sub(lambda m: FMI3_CALLS.get(m[0], "fmi3" + m[1]), text)


def _fmt(value, type_: str) -> str:
    if type_ == "Boolean":
        return "true" if value else "false"
    if type_ == "Real":
        return repr(float(value))
    return str(value)


class AdapterSlave3(_PythonFmu3Slave):
    """Base of the IWIP FMI 3.0 slaves: the declared variables, the FMI 3.0 state machine, errors."""

    spec: ClassVar[V.FmuSpec]

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        spec = self.spec
        self.modelName = spec.name
        self.description = spec.description
        self.start_time = 0.0
        self.fmu_state = INSTANTIATED
        self.time = 0.0
        self._last_step = 0.0
        self.input_names = spec.names("input")
        self.output_names = spec.names("output")
        self._type: dict[int, str] = {}
        self._var: dict[int, V.Var] = {}
        for v in spec.variables:
            setattr(self, v.name, _CASTS[v.type](_ZERO[v.type] if v.start is None else v.start))
            sv = _KINDS[v.type](v.name, causality=_CAUSALITY[v.causality], variability=_VARIABILITY[v.variability],
                                description=v.description,
                                initial=Fmi3Initial.calculated if v.causality == "output" else None)
            self.register_variable(sv)
            self._type[sv.value_reference] = v.type
            self._var[sv.value_reference] = v
        tv = Float64(TIME, causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous,
                     description="simulation time")
        self.register_variable(tv)
        self.time_vr = tv.value_reference
        index = {name: i for i, name in enumerate(self.output_names)}
        for vr, v in self._var.items():
            if v.name in index:
                self.vars[vr].getter = self._getter(v.name, index[v.name])
        self._enter(INSTANTIATED)

    # --- the modelDescription ----------------------------------------------------------

    def to_xml(self, model_options=None) -> Element:
        """The complete FMI 3.0 ``modelDescription.xml`` root, from :attr:`spec` (pythonfmu3's builder calls it)."""
        spec = self.spec
        root = Element("fmiModelDescription", {
            "fmiVersion": "3.0", "modelName": spec.name, "description": spec.description,
            "instantiationToken": "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "iwip-fmu/fmi3/" + spec.name)) + "}",
            "generationTool": "iwip-fmu (pythonfmu3)",
            "generationDateAndTime": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "variableNamingConvention": "flat"})
        SubElement(root, "CoSimulation", {
            "modelIdentifier": spec.name, "needsExecutionTool": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
            "canGetAndSetFMUState": "false", "canSerializeFMUState": "false",
            "canHandleVariableCommunicationStepSize": "true", "providesIntermediateUpdate": "false",
            "canReturnEarlyAfterIntermediateUpdate": "false", "hasEventMode": "false"})
        units = spec.units()
        if units:
            ud = SubElement(root, "UnitDefinitions")
            for name in units:
                u = SubElement(ud, "Unit", name=name)
                exps = V.UNITS[name]
                if exps:
                    SubElement(u, "BaseUnit", {k: str(e) for k, e in exps.items()})
        cats = SubElement(root, "LogCategories")
        for name, text in self.log_categories.items():
            SubElement(cats, "Category", name=name, description=text)
        SubElement(root, "DefaultExperiment", startTime="0.0", stopTime=repr(spec.stop_time), stepSize=repr(spec.step))
        mv = SubElement(root, "ModelVariables")
        vrs = {}
        for i, v in enumerate(spec.variables):
            vrs[v.name] = i
            attrs = {"name": v.name, "valueReference": str(i), "description": v.description,
                     "causality": v.causality, "variability": v.variability}
            if v.causality == "output":
                attrs["initial"] = "calculated"
            if v.type == "Real" and v.unit:
                attrs["unit"] = v.unit
            if v.type in ("Real", "Integer"):
                for key in ("min", "max"):
                    b = getattr(v, key)
                    if b is not None:
                        attrs[key] = _fmt(b, v.type)
            if v.start is not None and v.type != "String":
                attrs["start"] = _fmt(v.start, v.type)
            node = SubElement(mv, FMI3_TYPES[v.type], attrs)
            if v.type == "String":
                SubElement(node, "Start", value=str(v.start))
        SubElement(mv, "Float64", {"name": TIME, "valueReference": str(len(spec.variables)),
                                   "description": "simulation time", "causality": "independent",
                                   "variability": "continuous", "unit": "s"})
        if "s" not in units:
            ud = root.find("UnitDefinitions")
            if ud is None:
                ud = Element("UnitDefinitions")
                root.insert(list(root).index(root.find("CoSimulation")) + 1, ud)
            SubElement(SubElement(ud, "Unit", name="s"), "BaseUnit", s="1")
        ms = SubElement(root, "ModelStructure")
        outputs = spec.names("output")
        for tag, deps in (("Output", spec.output_dependencies), ("InitialUnknown", spec.initial_dependencies)):
            for name in outputs:
                u = SubElement(ms, tag, valueReference=str(vrs[name]))
                if name in deps:
                    u.set("dependencies", " ".join(str(r) for r in sorted(vrs[d] for d in set(deps[name]))))
        return root

    # --- the state machine ---------------------------------------------------------------

    def _enter(self, state: str) -> None:
        self.fmu_state = state
        settable = {t: {} for t in _KINDS}
        for vr, v in self._var.items():
            if state == TERMINATED or v.causality == "output":
                continue
            if v.causality == "input" or v.variability == "tunable" or state in (INSTANTIATED, INITIALIZATION):
                settable[v.type][vr] = v.name
        self._settable = settable

    def set_time(self, time: float):
        """The start time from ``fmi3EnterInitializationMode`` (the loader calls this just before it)."""
        if self.fmu_state != INSTANTIATED:
            return self.fail(f"fmi3EnterInitializationMode in {self.fmu_state} (allowed only after fmi3InstantiateCoSimulation)")
        self.start_time = self.time = float(time)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):  # not called by pythonfmu3 0.3.4
        return self.set_time(start_time)

    def enter_initialization_mode(self):
        if self.fmu_state != INSTANTIATED:
            return self.fail(f"fmi3EnterInitializationMode in {self.fmu_state} (allowed only after fmi3InstantiateCoSimulation)")
        self._enter(INITIALIZATION)

    def exit_initialization_mode(self):
        if self.fmu_state != INITIALIZATION:
            return self.fail(f"fmi3ExitInitializationMode in {self.fmu_state} (allowed only in initialization mode)")
        if self.initialize():
            self.time = self.start_time
            self._enter(STEP_MODE)

    def terminate(self):
        if self.fmu_state != STEP_MODE:
            return self.fail(f"fmi3Terminate in {self.fmu_state} (allowed only after initialization)")
        self._enter(TERMINATED)
        self.on_terminate()

    def do_step(self, current_time, step_size):
        if self.fmu_state != STEP_MODE:
            return self.fail(f"fmi3DoStep at t={current_time!r} s in {self.fmu_state} "
                             "(allowed only between fmi3ExitInitializationMode and fmi3Terminate)")
        if not (step_size > 0.0 and math.isfinite(step_size)):
            return self.fail(f"fmi3DoStep: communicationStepSize must be finite and > 0, got {step_size!r} "
                             f"at t={current_time!r} s")
        if abs(current_time - self.time) > STEP_RTOL * max(step_size, self._last_step) + 1e-12 * abs(self.time):
            return self.fail(f"fmi3DoStep: currentCommunicationPoint {current_time!r} s differs from the FMU's "
                             f"time {self.time!r} s (the end of the last step)")
        h = getattr(self, "h", 0.0)
        dt = h if abs(step_size - h) <= STEP_RTOL * h else step_size
        self.time = current_time + step_size
        self._last_step = step_size
        return bool(self.step(current_time, dt))  # pythonfmu3: a false value is fmi3Discard (the loader: fmi3Error)

    # --- what a slave implements (as adapter.AdapterSlave) ---------------------------------

    def initialize(self) -> bool:
        """Build the model from the parameters (``fmi3ExitInitializationMode``); False after :meth:`fail`."""
        return True

    def step(self, t: float, dt: float) -> bool:
        """Advance from ``t`` over ``dt`` (already checked and snapped); False after :meth:`fail`."""
        return True

    def on_terminate(self) -> None:
        """Release resources at ``fmi3Terminate``."""

    def provisional_outputs(self) -> tuple | None:
        """Outputs in Initialization Mode (:attr:`output_names` order), or None for the stored values."""
        return None

    def initialized(self) -> bool:
        """True once ``fmi3ExitInitializationMode`` has succeeded."""
        return self.fmu_state in (STEP_MODE, TERMINATED)

    # --- getters and setters -------------------------------------------------------------

    def get_float64(self, vrs):
        return self._get(vrs, "Real")

    def get_int32(self, vrs):
        return self._get(vrs, "Integer")

    def get_boolean(self, vrs):
        return self._get(vrs, "Boolean")

    def get_string(self, vrs):
        return self._get(vrs, "String")

    def get_int64(self, vrs):
        return self._wrong(vrs, "fmi3GetInt64", "Int64")

    def get_uint64(self, vrs):
        return self._wrong(vrs, "fmi3GetUInt64", "UInt64")

    def _get(self, vrs, type_: str):
        cast = _CASTS[type_]
        out = []
        for vr in vrs:
            if vr == self.time_vr and type_ == "Real":
                out.append(float(self.time))
                continue
            if self._type.get(vr) != type_:
                self._bad_reference(f"fmi3Get{FMI3_TYPES[type_]}", vr, type_)
                return [_DUMMY[type_]] * len(vrs)
            out.append(cast(self.vars[vr].getter()))
        return out

    def _wrong(self, vrs, call: str, fmi3_type: str):
        for vr in vrs:
            self._bad_reference(call, vr, fmi3_type)
            break
        return [0] * len(vrs)

    def set_float64(self, vrs, values):
        self._set(vrs, values, "Real")

    def set_int32(self, vrs, values):
        self._set(vrs, values, "Integer")

    def set_boolean(self, vrs, values):
        self._set(vrs, values, "Boolean")

    def set_string(self, vrs, values):
        self._set(vrs, values, "String")

    def set_int64(self, vrs, values):
        self._wrong(vrs, "fmi3SetInt64", "Int64")

    def set_uint64(self, vrs, values):
        self._wrong(vrs, "fmi3SetUInt64", "UInt64")

    def _set(self, vrs, values, type_: str):
        names = self._settable[type_]
        if len(values) != len(vrs) or not all(vr in names for vr in vrs):
            return self._refuse_set(vrs, values, type_)
        d = self.__dict__
        for vr, v in zip(vrs, values):
            d[names[vr]] = v

    def _bad_reference(self, call: str, vr: int, type_: str) -> bool:
        if vr == self.time_vr:
            return self.fail(f"{call}: variable '{TIME}' (value reference {vr}) is Float64, not {FMI3_TYPES.get(type_, type_)}")
        v = self._var.get(vr)
        if v is None:
            return self.fail(f"{call}: unknown value reference {vr}")
        return self.fail(f"{call}: variable '{v.name}' (value reference {vr}) is {FMI3_TYPES[v.type]}, "
                         f"not {FMI3_TYPES.get(type_, type_)}")

    def _refuse_set(self, vrs, values, type_: str) -> bool:
        call = f"fmi3Set{FMI3_TYPES[type_]}"
        if len(values) != len(vrs):
            return self.fail(f"{call}: {len(values)} values for {len(vrs)} value references")
        for vr in vrs:
            if vr == self.time_vr:
                return self.fail(f"{call}: variable '{TIME}' is the independent variable; it cannot be set")
            if self._type.get(vr) != type_:
                return self._bad_reference(call, vr, type_)
            if vr in self._settable[type_]:
                continue
            v = self._var[vr]
            if v.causality == "output":
                return self.fail(f"{call}: variable '{v.name}' is an output; outputs cannot be set")
            if self.fmu_state == TERMINATED:
                return self.fail(f"{call}: variable '{v.name}' cannot be set after fmi3Terminate")
            return self.fail(f"{call}: parameter '{v.name}' is fixed; it can be set only before "
                             "fmi3ExitInitializationMode")
        return self.fail(f"{call}: refused")

    def _getter(self, name: str, i: int):
        def get():
            if not self.initialized():
                try:
                    y = self.provisional_outputs()
                except Exception:  # a getter must not raise (fmi3Fatal): exit_initialization_mode reports it
                    y = None
                if y is not None:
                    return y[i]
            return getattr(self, name)
        return get

    # --- errors ----------------------------------------------------------------------------

    def log(self, msg, status=Fmi3Status.ok, category=None, debug=False):
        """pythonfmu3's ``log`` (plain text: FMI 3.0's logger takes no format)."""
        super().log(str(msg), status, category, debug)

    def fail(self, message: str) -> bool:
        """Log ``message`` (FMI 2.0 call names written as FMI 3.0's) as an ``fmi3Error``; return False.

        The line reads ``"<ModelName> '<instance>': <message>"`` (status ``fmi3Error``,
        category ``logStatusError``); the loader makes the current call return ``fmi3Error``.
        """
        self.log(f"{self.modelName} '{self.instance_name}': {fmi3_call(message)}", status=Fmi3Status.error,
                 category="logStatusError")
        return False

    def bad_inputs(self, t: float, call: str = "fmi3DoStep") -> bool:
        """Fail naming ``call`` and the first non-finite input."""
        for name in self.input_names:
            v = getattr(self, name)
            if not math.isfinite(v):
                return self.fail(f"{call}: input '{name}' must be finite, got {v!r} at t={t!r} s")
        return self.fail(f"{call}: non-finite input at t={t!r} s")

    def bad_outputs(self, t: float, values, call: str = "fmi3DoStep") -> bool:
        """Fail naming ``call`` and the first non-finite value of ``values`` (:attr:`output_names` order)."""
        for name, v in zip(self.output_names, values):
            if not math.isfinite(v):
                return self.fail(f"{call}: output '{name}' would become {v!r} at t={t!r} s from finite inputs "
                                 "(check parameters and step size)")
        return self.fail(f"{call}: non-finite output at t={t!r} s")


#: the name pythonfmu3's binary and builder look for in a slave script (``class X(...Fmi3Slave...)``)
Fmi3Slave = AdapterSlave3
