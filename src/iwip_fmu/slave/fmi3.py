"""The FMI 3.0 twin of :mod:`iwip_fmu.slave.fmi2`: a pythonfmu3 slave base from the same tables.

The slave scripts in ``fmus/`` are written once. They take their base from
:mod:`iwip_fmu.slave.base`, which picks this module in a core vendored into an FMI 3.0 FMU
(``slave/flavor.py``, written by :func:`iwip_fmu.export.builder.build_fmus`); the build
rewrites one thing in the copy it packs, the base class text (``_slave.AdapterSlave`` ->
``_slave.Fmi3Slave``, the name pythonfmu3's binary looks for in the script); the class
body (the physics calls) is the same code. So this base offers what the scripts use from
:class:`iwip_fmu.slave.fmi2.AdapterSlave`: ``spec``, the variables as attributes,
``initialize``/``step``/``on_terminate``/``provisional_outputs``, ``fail``,
``bad_inputs``, ``bad_outputs``, ``log``, ``start_time``, ``instance_name``.

What differs from FMI 2.0 (docs/fmi3.md):

* the modelDescription (:meth:`AdapterSlave3.to_xml`, written whole from :attr:`~iwip_fmu.slave.common.SlaveCore.spec`):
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
* errors: the loader turns a message logged by :meth:`AdapterSlave3.fail` (status ``fmi3Error``,
  category ``logStatusError``) into ``fmi3Error`` for the call, as the FMI 2.0 loader does;
  the messages name the calls by role (:class:`iwip_fmu.fmi_names.Call`), so they read
  ``fmi3DoStep``, ``fmi3SetFloat64``, ... here (:attr:`AdapterSlave3.FMI_VERSION` = 3);
* log messages are plain text (FMI 3.0's logger has no printf format): no ``%`` doubling.

Same as FMI 2.0: any positive step (one within :data:`~iwip_fmu.slave.common.STEP_RTOL` relative of ``h`` is taken
as exactly ``h``), fixed parameters settable only before ``fmi3ExitInitializationMode``,
outputs never, nothing after ``fmi3Terminate``; unknown references and wrong types are
errors; provisional outputs in Initialization Mode. Left out deliberately: clocks,
scheduled execution, event mode, early return, intermediate update, directional/adjoint
derivatives, arrays, Float32/Int8..UInt64/Binary
variables (none in the tables).
"""

from __future__ import annotations

from datetime import UTC, datetime
from xml.etree.ElementTree import Element, SubElement

from pythonfmu3 import Boolean, Float64, Fmi3Causality, Fmi3Initial, Fmi3Variability, Int32, String
from pythonfmu3 import Fmi3Slave as _PythonFmu3Slave
from pythonfmu3.enums import Fmi3Status
from pythonfmu3.fmi3slave import Fmi3StepResult

from ..fmi_names import TYPES3
from .common import (
    CASTS,
    DUMMY,
    INITIALIZATION,
    INSTANTIATED,
    STEP_MODE,
    STEP_RTOL,
    TERMINATED,
    SlaveCore,
    add_bounds,
    default_experiment,
    fmt,
    instantiation_token,
    unit_definitions,
    variable_attrs,
)

__all__ = [
    "AdapterSlave3",
    "Fmi3Slave",
    "TIME",
    "STEP_RTOL",
    "INSTANTIATED",
    "INITIALIZATION",
    "STEP_MODE",
    "TERMINATED",
]

#: name of the independent variable
TIME = "time"

_KINDS = {"Real": Float64, "Integer": Int32, "Boolean": Boolean, "String": String}


#: the two answers of :meth:`AdapterSlave3.do_step` (fmi3OK / fmi3Discard, never terminate)
_STEP_OK = Fmi3StepResult(status=Fmi3Status.ok)
_STEP_DISCARD = Fmi3StepResult(status=Fmi3Status.discard)


class AdapterSlave3(SlaveCore, _PythonFmu3Slave):
    """Base of the IWIP FMI 3.0 slaves: the declared variables, the FMI 3.0 state machine, errors.

    The state machine, the checks and the messages (FMI 3.0 call names from
    :data:`iwip_fmu.fmi_names.NAMES`) are :class:`iwip_fmu.slave.common.SlaveCore`'s.
    """

    FMI_VERSION = 3

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare(_KINDS, Fmi3Causality, Fmi3Variability, Fmi3Initial)
        tv = Float64(
            TIME,
            causality=Fmi3Causality.independent,
            variability=Fmi3Variability.continuous,
            description="simulation time",
        )
        self.register_variable(tv)
        self.time_vr = tv.value_reference

    # --- the modelDescription ----------------------------------------------------------

    def to_xml(self, model_options=None) -> Element:
        """The complete FMI 3.0 ``modelDescription.xml`` root, from :attr:`~iwip_fmu.slave.common.SlaveCore.spec` (pythonfmu3's builder calls it)."""
        spec = self.spec
        root = Element(
            "fmiModelDescription",
            {
                "fmiVersion": "3.0",
                "modelName": spec.name,
                "description": spec.description,
                "instantiationToken": instantiation_token(spec, 3),
                "generationTool": "iwip-fmu (pythonfmu3)",
                "generationDateAndTime": datetime.now(UTC).isoformat(timespec="seconds"),
                "variableNamingConvention": "flat",
            },
        )
        SubElement(
            root,
            "CoSimulation",
            {
                "modelIdentifier": spec.name,
                "needsExecutionTool": "false",
                "canBeInstantiatedOnlyOncePerProcess": "false",
                "canGetAndSetFMUState": fmt(spec.handles_state, "Boolean"),
                "canSerializeFMUState": fmt(spec.handles_state, "Boolean"),
                "canHandleVariableCommunicationStepSize": "true",
                "providesIntermediateUpdate": "false",
                "canReturnEarlyAfterIntermediateUpdate": "false",
                "hasEventMode": "false",
            },
        )
        units = spec.units()
        if units:
            root.append(unit_definitions(units))
        cats = SubElement(root, "LogCategories")
        for name, text in self.log_categories.items():
            SubElement(cats, "Category", name=name, description=text)
        default_experiment(root, spec)
        mv = SubElement(root, "ModelVariables")
        vrs = {}
        for i, v in enumerate(spec.variables):
            vrs[v.name] = i
            attrs = add_bounds(variable_attrs(i, v), v)
            if v.start is not None and v.type != "String":
                attrs["start"] = fmt(v.start, v.type)
            node = SubElement(mv, TYPES3[v.type], attrs)
            if v.type == "String":
                SubElement(node, "Start", value=str(v.start))
        SubElement(
            mv,
            "Float64",
            {
                "name": TIME,
                "valueReference": str(len(spec.variables)),
                "description": "simulation time",
                "causality": "independent",
                "variability": "continuous",
                "unit": "s",
            },
        )
        if "s" not in units:
            ud = root.find("UnitDefinitions")
            if ud is None:
                ud = Element("UnitDefinitions")
                root.insert(list(root).index(root.find("CoSimulation")) + 1, ud)
            SubElement(SubElement(ud, "Unit", name="s"), "BaseUnit", s="1")
        ms = SubElement(root, "ModelStructure")
        outputs = spec.names("output")
        for tag, deps in (
            ("Output", spec.output_dependencies),
            ("InitialUnknown", spec.initial_dependencies),
        ):
            for name in outputs:
                u = SubElement(ms, tag, valueReference=str(vrs[name]))
                if name in deps:
                    u.set(
                        "dependencies",
                        " ".join(str(r) for r in sorted(vrs[d] for d in set(deps[name]))),
                    )
        return root

    # --- the state machine (FMI 3.0 differences) ------------------------------------------

    def set_time(self, time: float):
        """The start time from ``fmi3EnterInitializationMode`` (the loader calls this just before it)."""
        return self.setup_experiment(time)

    def do_step(self, current_time, step_size):
        # pythonfmu3's binary asks the result for ``status`` and ``terminateSimulation``: a bool has
        # neither, so each step raised and swallowed two AttributeErrors; one prebuilt result each
        # way keeps the meaning (discard: the loader reports fmi3Error) without that cost
        return _STEP_OK if super().do_step(current_time, step_size) else _STEP_DISCARD

    # --- getters and setters -------------------------------------------------------------

    def get_float64(self, vrs):
        key = tuple(vrs)
        get = self._real_get.get(key)
        if get is not None:
            v = get(self)
            return list(v) if len(key) > 1 else [v]
        out = self._get(key, "Real")
        if self.time_vr not in key and all(self._type.get(vr) == "Real" for vr in key):
            self._cache_reals(key)
        return out

    def get_int32(self, vrs):
        return self._get(vrs, "Integer")

    def get_int64(self, vrs):
        return self._wrong(vrs, "fmi3GetInt64", "Int64")

    def get_uint64(self, vrs):
        return self._wrong(vrs, "fmi3GetUInt64", "UInt64")

    def _get(self, vrs, type_: str):
        cast = CASTS[type_]
        out = []
        for vr in vrs:
            if vr == self.time_vr and type_ == "Real":
                out.append(float(self.time))
                continue
            if self._type.get(vr) != type_:
                self._bad_reference(self.get_call(type_), vr, type_)
                return [DUMMY[type_]] * len(vrs)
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

    def set_int64(self, vrs, values):
        self._wrong(vrs, "fmi3SetInt64", "Int64")

    def set_uint64(self, vrs, values):
        self._wrong(vrs, "fmi3SetUInt64", "UInt64")

    def _set(self, vrs, values, type_: str):
        if len(values) != len(vrs):
            return self.fail(
                f"{self.set_call(type_)}: {len(values)} values for {len(vrs)} value references"
            )
        return super()._set(vrs, values, type_)

    def type_name(self, type_: str) -> str:
        """The FMI 3.0 name of table type ``type_`` (``Real`` -> ``Float64``, ...)."""
        return TYPES3.get(type_, type_)

    def _bad_reference(self, call: str, vr: int, type_: str) -> bool:
        if vr == self.time_vr:
            return self.fail(
                f"{call}: variable '{TIME}' (value reference {vr}) is Float64, not {self.type_name(type_)}"
            )
        return super()._bad_reference(call, vr, type_)

    def _refuse_reference(self, call: str, vr: int, type_: str) -> bool:
        if vr == self.time_vr:
            return self.fail(
                f"{call}: variable '{TIME}' is the independent variable; it cannot be set"
            )
        return super()._refuse_reference(call, vr, type_)

    # --- errors ----------------------------------------------------------------------------

    def log(self, msg, status=Fmi3Status.ok, category=None, debug=False):
        """pythonfmu3's ``log`` (plain text: FMI 3.0's logger takes no format)."""
        super().log(str(msg), status, category, debug)

    def fail(self, message: str) -> bool:
        """Log ``message`` as an ``fmi3Error`` naming this instance; return False.

        The line reads ``"<ModelName> '<instance>': <message>"`` (status ``fmi3Error``,
        category ``logStatusError``); the loader makes the current call return ``fmi3Error``.
        """
        self.log(
            f"{self.modelName} '{self.instance_name}': {message}",
            status=Fmi3Status.error,
            category="logStatusError",
        )
        return False


#: the name pythonfmu3's binary and builder look for in a slave script (``class X(...Fmi3Slave...)``)
Fmi3Slave = AdapterSlave3
