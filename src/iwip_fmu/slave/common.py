"""What the FMI 2.0 and FMI 3.0 slave bases share (no pythonfmu import: both versions use it).

:class:`SlaveCore` is mixed into :class:`iwip_fmu.slave.fmi2.AdapterSlave` (pythonfmu,
FMI 2.0) and :class:`iwip_fmu.slave.fmi3.AdapterSlave3` (pythonfmu3, FMI 3.0), before
the pythonfmu base. It holds the version-independent part: the table-driven registration
of the variables, the co-simulation state machine (FMI 2.0 section 4.2.4, FMI 3.0 section
4.2.1: Instantiated, Initialization Mode, Step Mode, Terminated), the step checks and the
snap to ``h``, the setter checks and their messages, the provisional output getters and
:meth:`SlaveCore.bad_inputs`/:meth:`SlaveCore.bad_outputs`.

Messages are written with FMI 2.0 call names; the FMI 3.0 base's ``fail`` rewrites them
(``fmi2DoStep`` -> ``fmi3DoStep``, ...). What a version names differently is a class
attribute of its base (:attr:`SlaveCore.INSTANTIATE`, :meth:`SlaveCore.type_name`,
:meth:`SlaveCore.set_call`). Each base supplies ``fail``, ``log`` and the modelDescription;
the helpers :func:`fmt`, :func:`unit_definitions`, :func:`variable_attrs`,
:func:`add_bounds` and :func:`default_experiment` write what both modelDescriptions share.
"""

from __future__ import annotations

import math
from typing import ClassVar
from xml.etree.ElementTree import Element, SubElement

from ..model import variables as V

#: relative tolerance of the snap to the nominal step ``h`` (libcosim passes 1 ms as e.g.
#: 0.0009999999999994458 s: integer-ns time points differenced as doubles)
STEP_RTOL = 1e-6

#: Python type of each table type, a placeholder returned with an error, the start of a variable without one
CASTS = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
DUMMY = {"Real": float("nan"), "Integer": 0, "Boolean": False, "String": ""}
ZERO = {"Real": 0.0, "Integer": 0, "Boolean": False, "String": ""}
VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")

# the co-simulation states (FMI 2.0 section 4.2.4, FMI 3.0 section 4.2.1)
INSTANTIATED, INITIALIZATION, STEP_MODE, TERMINATED = (
    "instantiated",
    "initialization mode",
    "step mode",
    "terminated",
)


def fmt(value, type_: str) -> str:
    """``value`` of table type ``type_`` as a modelDescription attribute (shortest-repr Reals)."""
    if type_ == "Boolean":
        return "true" if value else "false"
    if type_ == "Real":
        return repr(float(value))
    return str(value)


def unit_definitions(units) -> Element:
    """The ``UnitDefinitions`` element of the unit names ``units`` (base units from :data:`V.UNITS`)."""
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
    #: the FMI call that creates an instance, named in the state errors
    INSTANTIATE: ClassVar[str] = "fmi2Instantiate"

    def declare(self, kinds: dict, causality, variability, initial) -> None:
        """Register every variable of :attr:`spec` (pythonfmu classes ``kinds`` and enums), set its start.

        Called by the base's ``__init__`` after the pythonfmu base's; the output getters
        answer :meth:`provisional_outputs` before initialisation.
        """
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

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        if self.fmu_state != INSTANTIATED:
            return self.fail(
                f"fmi2SetupExperiment in {self.fmu_state} (allowed only after {self.INSTANTIATE})"
            )
        self.start_time = self.time = float(start_time)

    def enter_initialization_mode(self):
        if self.fmu_state != INSTANTIATED:
            return self.fail(
                f"fmi2EnterInitializationMode in {self.fmu_state} (allowed only after {self.INSTANTIATE})"
            )
        self._enter(INITIALIZATION)

    def exit_initialization_mode(self):
        if self.fmu_state != INITIALIZATION:
            return self.fail(
                f"fmi2ExitInitializationMode in {self.fmu_state} (allowed only in initialization mode)"
            )
        if self.initialize():
            self.time = self.start_time
            self._enter(STEP_MODE)

    def terminate(self):
        if self.fmu_state != STEP_MODE:
            return self.fail(
                f"fmi2Terminate in {self.fmu_state} (allowed only after initialization)"
            )
        self._enter(TERMINATED)
        self.on_terminate()

    def do_step(self, current_time, step_size):
        if self.fmu_state != STEP_MODE:
            return self.fail(
                f"fmi2DoStep at t={current_time!r} s in {self.fmu_state} "
                "(allowed only between fmi2ExitInitializationMode and fmi2Terminate)"
            )
        if not (step_size > 0.0 and math.isfinite(step_size)):
            return self.fail(
                f"fmi2DoStep: communicationStepSize must be finite and > 0, got {step_size!r} "
                f"at t={current_time!r} s"
            )
        if abs(current_time - self.time) > STEP_RTOL * max(
            step_size, self._last_step
        ) + 1e-12 * abs(self.time):
            return self.fail(
                f"fmi2DoStep: currentCommunicationPoint {current_time!r} s differs from the FMU's "
                f"time {self.time!r} s (the end of the last step)"
            )
        h = getattr(self, "h", 0.0)
        dt = h if abs(step_size - h) <= STEP_RTOL * h else step_size
        self.time = current_time + step_size
        self._last_step = step_size
        return self.step(current_time, dt)

    # --- what a slave implements -------------------------------------------------------

    def initialize(self) -> bool:
        """Build the model from the parameters (``fmi2/fmi3ExitInitializationMode``); False after :meth:`fail`."""
        return True

    def step(self, t: float, dt: float) -> bool:
        """Advance from ``t`` over ``dt`` (already checked and snapped); False after :meth:`fail`."""
        return True

    def on_terminate(self) -> None:
        """Release resources at ``fmi2/fmi3Terminate``."""

    def provisional_outputs(self) -> tuple | None:
        """Outputs in Initialization Mode (:attr:`output_names` order), or None for the stored values.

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

    def _set(self, vrs, values, type_: str):
        names = self._settable[type_]
        if not all(vr in names for vr in vrs):
            return self._refuse_set(vrs, values, type_)
        d = self.__dict__
        for vr, v in zip(vrs, values):
            d[names[vr]] = v

    def type_name(self, type_: str) -> str:
        """The FMI name of table type ``type_`` in messages (FMI 2.0: the table's)."""
        return type_

    def set_call(self, type_: str) -> str:
        """The FMI setter of table type ``type_``."""
        return f"fmi2Set{type_}"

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
                return self.fail(f"{call}: variable '{v.name}' cannot be set after fmi2Terminate")
            return self.fail(
                f"{call}: parameter '{v.name}' is fixed; it can be set only before "
                "fmi2ExitInitializationMode"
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
                return self.fail(
                    f"{call}: output '{name}' would become {v!r} at t={t!r} s from finite inputs "
                    "(check parameters and step size)"
                )
        return self.fail(f"{call}: non-finite output at t={t!r} s")
