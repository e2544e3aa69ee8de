"""FMI-side plumbing shared by the pythonfmu slave scripts in ``fmus/`` (slave side only).

Each slave class derives from :class:`AdapterSlave` and names its declaration table
(:mod:`iwip_fmu.model.variables`)::

    class IWIPPlant(AdapterSlave):
        spec = variables.PLANT
        def initialize(self) -> bool: ...          # build the model; False after fail()
        def step(self, t, dt) -> bool: ...         # advance over [t, t + dt]

The base registers every variable of the table, writes the whole modelDescription
(:meth:`AdapterSlave.to_xml`: units, ``UnitDefinitions``, min/max, shortest-repr starts,
``ModelStructure`` with dependencies and ``InitialUnknowns``, ``DefaultExperiment``,
``needsExecutionTool="false"``; pythonfmu 0.7.0's builder calls ``instance.to_xml()``)
and enforces the FMI 2.0 co-simulation state machine (section 4.2.4):

* fixed parameters can be set only before ``fmi2ExitInitializationMode``; outputs never;
  nothing after ``fmi2Terminate``;
* an unknown value reference or a wrong type is an error, in getters and setters;
* ``fmi2DoStep`` before initialisation, after termination, with a step that is not finite
  and > 0, or with a ``currentCommunicationPoint`` other than the FMU's time (the end of the
  last step, relative tolerance 1e-6 of the step) is an error;
* any positive step is accepted (``canHandleVariableCommunicationStepSize``); one within
  :data:`STEP_RTOL` relative of parameter ``h`` (the nominal step) is taken as exactly
  ``h``, so a master's last-bit jitter (libcosim's integer-ns times) changes nothing.

Errors (see :meth:`AdapterSlave.fail`): pythonfmu 0.7.0 turns a Python exception into
``fmi2Fatal``, ignores the return value of ``exit_initialization_mode`` and maps
``do_step() -> False`` to ``fmi2Discard``. Every FMU the project builds therefore has the
loader of :mod:`iwip_fmu.build.loader` as its binary, which wraps each instance: a call
during which the slave logs a message with status ``fmi2Error`` and category
``logStatusError`` returns ``fmi2Error``, and the instance stays in the error state
(FMI 2.0: only getters, ``fmi2Reset`` and ``fmi2FreeInstance`` are then accepted).
:meth:`fail` logs such a message, naming the FMI call and the variable, and returns
``False`` (no exception). An unexpected exception still gives ``fmi2Fatal``.

Every message is logged with ``%`` doubled: the FMI logger's message is a printf format,
and the loader formats it back to the text.

In Initialization Mode FMI masters such as ecos and libcosim read the outputs
(``initial="calculated"``, FMI 2.0 section 3.2.3): the output getters return
:meth:`AdapterSlave.provisional_outputs` there, computed from the current parameters and
inputs without advancing any state.
"""
from __future__ import annotations

import math
import operator
from typing import ClassVar
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from ..model import variables as V

#: relative tolerance of the snap to the nominal step ``h`` (libcosim passes 1 ms as e.g.
#: 0.0009999999999994458 s: integer-ns time points differenced as doubles)
STEP_RTOL = 1e-6

_KINDS = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_CASTS = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
_DUMMY = {"Real": float("nan"), "Integer": 0, "Boolean": False, "String": ""}
_ZERO = {"Real": 0.0, "Integer": 0, "Boolean": False, "String": ""}
_CAUSALITY = {c: getattr(Fmi2Causality, c) for c in V.CAUSALITIES}
_VARIABILITY = {v: getattr(Fmi2Variability, v) for v in ("constant", "fixed", "tunable", "discrete", "continuous")}

# FMI 2.0 co-simulation states (section 4.2.4)
INSTANTIATED, INITIALIZATION, STEP_COMPLETE, TERMINATED = "instantiated", "initialization mode", "step mode", "terminated"


def _fmt(value, type_: str) -> str:
    if type_ == "Boolean":
        return "true" if value else "false"
    if type_ == "Real":
        return repr(float(value))
    return str(value)


class AdapterSlave(Fmi2Slave):
    """Base of the IWIP slaves: the declared variables, the FMI state machine, error reporting."""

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
                                initial=Fmi2Initial.calculated if v.causality == "output" else None)
            self.register_variable(sv)
            self._type[sv.value_reference] = v.type
            self._var[sv.value_reference] = v
        index = {name: i for i, name in enumerate(self.output_names)}
        for vr, v in self._var.items():
            if v.name in index:
                self.vars[vr].getter = self._getter(v.name, index[v.name])
        self._enter(INSTANTIATED)

    # --- the modelDescription ----------------------------------------------------------

    def to_xml(self, model_options=None) -> Element:
        """The complete ``modelDescription.xml`` root, from :attr:`spec` (called by pythonfmu's builder).

        pythonfmu 0.7.0's ``to_xml`` gives the header, ``CoSimulation`` and ``LogCategories``;
        ``UnitDefinitions``, ``DefaultExperiment``, ``ModelVariables`` (with ``unit``,
        ``min``, ``max`` and shortest-repr starts: ``9.8``, not ``9.800000000000001``) and
        ``ModelStructure`` (``Outputs`` with ``dependencies``, ``InitialUnknowns``) are
        written here.
        """
        spec = self.spec
        root = super().to_xml(dict(model_options or {}, needsExecutionTool=False,
                                   canHandleVariableCommunicationStepSize=True))
        for tag in ("ModelVariables", "ModelStructure", "DefaultExperiment", "UnitDefinitions"):
            for node in root.findall(tag):
                root.remove(node)
        pos = list(root).index(root.find("CoSimulation")) + 1
        units = spec.units()
        if units:
            ud = Element("UnitDefinitions")
            for name in units:
                u = SubElement(ud, "Unit", name=name)
                exps = V.UNITS[name]
                if exps:
                    SubElement(u, "BaseUnit", {k: str(e) for k, e in exps.items()})
            root.insert(pos, ud)
        SubElement(root, "DefaultExperiment", startTime="0.0", stopTime=repr(spec.stop_time), stepSize=repr(spec.step))
        mv = SubElement(root, "ModelVariables")
        index = {}
        for i, v in enumerate(spec.variables):
            index[v.name] = i + 1
            attrs = {"name": v.name, "valueReference": str(i), "description": v.description,
                     "causality": v.causality, "variability": v.variability}
            if v.causality == "output":
                attrs["initial"] = "calculated"
            sv = SubElement(mv, "ScalarVariable", attrs)
            t = {}
            if v.start is not None:
                t["start"] = _fmt(v.start, v.type)
            if v.type == "Real" and v.unit:
                t["unit"] = v.unit
            if v.type in ("Real", "Integer"):
                for key in ("min", "max"):
                    b = getattr(v, key)
                    if b is not None:
                        t[key] = _fmt(b, v.type)
            SubElement(sv, v.type, t)
        ms = SubElement(root, "ModelStructure")
        outputs = spec.names("output")
        if outputs:
            node = SubElement(ms, "Outputs")
            for name in outputs:
                _unknown(node, index, name, spec.output_dependencies)
            node = SubElement(ms, "InitialUnknowns")  # every output is initial="calculated"
            for name in outputs:
                _unknown(node, index, name, spec.initial_dependencies)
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
        self._real_get = {}

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        if self.fmu_state != INSTANTIATED:
            return self.fail(f"fmi2SetupExperiment in {self.fmu_state} (allowed only after fmi2Instantiate)")
        self.start_time = self.time = float(start_time)

    def enter_initialization_mode(self):
        if self.fmu_state != INSTANTIATED:
            return self.fail(f"fmi2EnterInitializationMode in {self.fmu_state} (allowed only after fmi2Instantiate)")
        self._enter(INITIALIZATION)

    def exit_initialization_mode(self):
        if self.fmu_state != INITIALIZATION:
            return self.fail(f"fmi2ExitInitializationMode in {self.fmu_state} (allowed only in initialization mode)")
        if self.initialize():
            self.time = self.start_time
            self._enter(STEP_COMPLETE)

    def terminate(self):
        if self.fmu_state not in (STEP_COMPLETE,):
            return self.fail(f"fmi2Terminate in {self.fmu_state} (allowed only after initialization)")
        self._enter(TERMINATED)
        self.on_terminate()

    def do_step(self, current_time, step_size):
        if self.fmu_state != STEP_COMPLETE:
            return self.fail(f"fmi2DoStep at t={current_time!r} s in {self.fmu_state} "
                             "(allowed only between fmi2ExitInitializationMode and fmi2Terminate)")
        if not (step_size > 0.0 and math.isfinite(step_size)):
            return self.fail(f"fmi2DoStep: communicationStepSize must be finite and > 0, got {step_size!r} "
                             f"at t={current_time!r} s")
        if abs(current_time - self.time) > STEP_RTOL * max(step_size, self._last_step) + 1e-12 * abs(self.time):
            return self.fail(f"fmi2DoStep: currentCommunicationPoint {current_time!r} s differs from the FMU's "
                             f"time {self.time!r} s (the end of the last step)")
        h = getattr(self, "h", 0.0)
        dt = h if abs(step_size - h) <= STEP_RTOL * h else step_size
        self.time = current_time + step_size
        self._last_step = step_size
        return self.step(current_time, dt)

    # --- what a slave implements -------------------------------------------------------

    def initialize(self) -> bool:
        """Build the model from the parameters (``fmi2ExitInitializationMode``); False after :meth:`fail`."""
        return True

    def step(self, t: float, dt: float) -> bool:
        """Advance from ``t`` over ``dt`` (already checked and snapped); False after :meth:`fail`."""
        return True

    def on_terminate(self) -> None:
        """Release resources at ``fmi2Terminate``."""

    def provisional_outputs(self) -> tuple | None:
        """Outputs in Initialization Mode (:attr:`output_names` order), or None for the stored values.

        Called by the output getters before initialisation; must not raise nor change state.
        """
        return None

    def initialized(self) -> bool:
        """True once ``fmi2ExitInitializationMode`` has succeeded."""
        return self.fmu_state in (STEP_COMPLETE, TERMINATED)

    # --- getters and setters -------------------------------------------------------------
    # Fast Real access: one cached attrgetter per value-reference list in step mode; the
    # checks (unknown reference, type) run once per list, then the cache hits.

    def get_real(self, vrs):
        key = tuple(vrs)
        get = self._real_get.get(key)
        if get is None:
            return self._get(key, "Real")
        v = get(self)
        return [float(x) for x in v] if len(key) > 1 else [float(v)]

    def get_integer(self, vrs):
        return self._get(tuple(vrs), "Integer")

    def get_boolean(self, vrs):
        return self._get(tuple(vrs), "Boolean")

    def get_string(self, vrs):
        return self._get(tuple(vrs), "String")

    def _get(self, key, type_: str):
        cast = _CASTS[type_]
        for vr in key:
            if self._type.get(vr) != type_:
                self._bad_reference(f"fmi2Get{type_}", vr, type_)
                return [_DUMMY[type_]] * len(key)
        if type_ == "Real" and self.initialized():
            self._real_get[key] = operator.attrgetter(*(self._var[vr].name for vr in key))
        return [cast(self.vars[vr].getter()) for vr in key]

    def set_real(self, vrs, values):
        self._set(vrs, values, "Real")

    def set_integer(self, vrs, values):
        self._set(vrs, values, "Integer")

    def set_boolean(self, vrs, values):
        self._set(vrs, values, "Boolean")

    def set_string(self, vrs, values):
        self._set(vrs, values, "String")

    def _set(self, vrs, values, type_: str):
        names = self._settable[type_]
        if not all(vr in names for vr in vrs):
            return self._refuse_set(vrs, type_)
        d = self.__dict__
        for vr, v in zip(vrs, values):
            d[names[vr]] = v

    def _bad_reference(self, call: str, vr: int, type_: str) -> bool:
        v = self._var.get(vr)
        if v is None:
            return self.fail(f"{call}: unknown value reference {vr}")
        return self.fail(f"{call}: variable '{v.name}' (value reference {vr}) is {v.type}, not {type_}")

    def _refuse_set(self, vrs, type_: str) -> bool:
        call = f"fmi2Set{type_}"
        for vr in vrs:
            if self._type.get(vr) != type_:
                return self._bad_reference(call, vr, type_)
            if vr in self._settable[type_]:
                continue
            v = self._var[vr]
            if v.causality == "output":
                return self.fail(f"{call}: variable '{v.name}' is an output; outputs cannot be set")
            if self.fmu_state == TERMINATED:
                return self.fail(f"{call}: variable '{v.name}' cannot be set after fmi2Terminate")
            return self.fail(f"{call}: parameter '{v.name}' is fixed; it can be set only before "
                             "fmi2ExitInitializationMode")
        return self.fail(f"{call}: refused")

    def _getter(self, name: str, i: int):
        def get():
            if not self.initialized():
                try:
                    y = self.provisional_outputs()
                except Exception:  # a getter must not raise (fmi2Fatal): exit_initialization_mode reports it
                    y = None
                if y is not None:
                    return y[i]
            return getattr(self, name)
        return get

    # --- errors ----------------------------------------------------------------------------

    def log(self, msg, status=Fmi2Status.ok, category=None, debug=None):
        """pythonfmu's ``log`` with ``%`` doubled (the loader formats the message like printf)."""
        super().log(str(msg).replace("%", "%%"), status, category, debug)

    def fail(self, message: str) -> bool:
        """Log ``message`` as an ``fmi2Error`` naming this instance and return ``False``.

        The log line reads ``"<ModelName> '<instance>': <message>"`` (status ``fmi2Error``,
        category ``logStatusError``); the loader makes the current FMI call return
        ``fmi2Error`` (see the module docstring). Callers return right after:
        ``return self.fail(...)``.
        """
        self.log(f"{self.modelName} '{self.instance_name}': {message}", status=Fmi2Status.error, category="logStatusError")
        return False

    def bad_inputs(self, t: float, call: str = "fmi2DoStep") -> bool:
        """Fail naming ``call`` and the first non-finite input (slow path, after a cheap check failed)."""
        for name in self.input_names:
            v = getattr(self, name)
            if not math.isfinite(v):
                return self.fail(f"{call}: input '{name}' must be finite, got {v!r} at t={t!r} s")
        return self.fail(f"{call}: non-finite input at t={t!r} s")

    def bad_outputs(self, t: float, values, call: str = "fmi2DoStep") -> bool:
        """Fail naming ``call`` and the first non-finite value of ``values`` (:attr:`output_names` order)."""
        for name, v in zip(self.output_names, values):
            if not math.isfinite(v):
                return self.fail(f"{call}: output '{name}' would become {v!r} at t={t!r} s from finite inputs "
                                 "(check parameters and step size)")
        return self.fail(f"{call}: non-finite output at t={t!r} s")


def _unknown(node: Element, index: dict[str, int], name: str, deps: dict) -> None:
    u = SubElement(node, "Unknown", index=str(index[name]))
    if name in deps:
        u.set("dependencies", " ".join(str(i) for i in sorted(index[d] for d in set(deps[name]))))
