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
  :data:`~iwip_fmu.slave.common.STEP_RTOL` relative of parameter ``h`` (the nominal step) is taken as exactly
  ``h``, so a master's last-bit jitter (libcosim's integer-ns times) changes nothing.

Errors (see :meth:`AdapterSlave.fail`): pythonfmu 0.7.0 turns a Python exception into
``fmi2Fatal``, ignores the return value of ``exit_initialization_mode`` and maps
``do_step() -> False`` to ``fmi2Discard``. Every FMU the project builds therefore has the
loader of :mod:`iwip_fmu.export.loader` as its binary, which wraps each instance: a call
during which the slave logs a message with status ``fmi2Error`` and category
``logStatusError`` returns ``fmi2Error``, and the instance stays in the error state
(FMI 2.0: only getters, ``fmi2Reset`` and ``fmi2FreeInstance`` are then accepted).
:meth:`AdapterSlave.fail` logs such a message, naming the FMI call and the variable, and returns
``False`` (no exception). An unexpected exception still gives ``fmi2Fatal``.

Every message is logged with ``%`` doubled: the FMI logger's message is a printf format,
and the loader formats it back to the text.

In Initialization Mode FMI masters such as ecos and libcosim read the outputs
(``initial="calculated"``, FMI 2.0 section 3.2.3): the output getters return
``AdapterSlave.provisional_outputs`` there, computed from the current parameters and
inputs without advancing any state.
"""

from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from pythonfmu import (
    Boolean,
    Fmi2Causality,
    Fmi2Initial,
    Fmi2Slave,
    Fmi2Variability,
    Integer,
    Real,
    String,
)
from pythonfmu.enums import Fmi2Status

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
    unit_definitions,
    variable_attrs,
)

__all__ = [
    "AdapterSlave",
    "STEP_RTOL",
    "INSTANTIATED",
    "INITIALIZATION",
    "STEP_MODE",
    "TERMINATED",
]

_KINDS = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}


class AdapterSlave(SlaveCore, Fmi2Slave):
    """Base of the IWIP slaves: the declared variables, the FMI state machine, error reporting.

    The state machine, the checks and the messages are :class:`iwip_fmu.slave.common.SlaveCore`'s.
    """

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare(_KINDS, Fmi2Causality, Fmi2Variability, Fmi2Initial)

    # --- the modelDescription ----------------------------------------------------------

    def to_xml(self, model_options=None) -> Element:
        """The complete ``modelDescription.xml`` root, from :attr:`~iwip_fmu.slave.common.SlaveCore.spec` (called by pythonfmu's builder).

        pythonfmu 0.7.0's ``to_xml`` gives the header, ``CoSimulation`` and ``LogCategories``;
        ``UnitDefinitions``, ``DefaultExperiment``, ``ModelVariables`` (with ``unit``,
        ``min``, ``max`` and shortest-repr starts: ``9.8``, not ``9.800000000000001``) and
        ``ModelStructure`` (``Outputs`` with ``dependencies``, ``InitialUnknowns``) are
        written here.
        """
        spec = self.spec
        root = super().to_xml(
            dict(
                model_options or {},
                needsExecutionTool=False,
                canHandleVariableCommunicationStepSize=True,
                canGetAndSetFMUstate=spec.handles_state,
                canSerializeFMUstate=spec.handles_state,
            )
        )
        for tag in ("ModelVariables", "ModelStructure", "DefaultExperiment", "UnitDefinitions"):
            for node in root.findall(tag):
                root.remove(node)
        pos = list(root).index(root.find("CoSimulation")) + 1
        units = spec.units()
        if units:
            root.insert(pos, unit_definitions(units))
        default_experiment(root, spec)
        mv = SubElement(root, "ModelVariables")
        index = {}
        for i, v in enumerate(spec.variables):
            index[v.name] = i + 1
            sv = SubElement(mv, "ScalarVariable", variable_attrs(i, v))
            t = {} if v.start is None else {"start": fmt(v.start, v.type)}
            SubElement(sv, v.type, add_bounds(t, v))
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

    # --- getters and setters -------------------------------------------------------------
    # Fast Real access: one cached attrgetter per value-reference list in step mode; the
    # checks (unknown reference, type) run once per list, then the cache hits.

    def get_real(self, vrs):
        key = tuple(vrs)
        get = self._real_get.get(key)
        if get is None:
            return self._get(key, "Real")
        v = get(self)
        return list(v) if len(key) > 1 else [v]

    def get_integer(self, vrs):
        return self._get(tuple(vrs), "Integer")

    def _get(self, key, type_: str):
        key = tuple(key)
        cast = CASTS[type_]
        for vr in key:
            if self._type.get(vr) != type_:
                self._bad_reference(self.get_call(type_), vr, type_)
                return [DUMMY[type_]] * len(key)
        if type_ == "Real":
            self._cache_reals(key)
        return [cast(self.vars[vr].getter()) for vr in key]

    def set_real(self, vrs, values):
        self._set(vrs, values, "Real")

    def set_integer(self, vrs, values):
        self._set(vrs, values, "Integer")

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
        self.log(
            f"{self.modelName} '{self.instance_name}': {message}",
            status=Fmi2Status.error,
            category="logStatusError",
        )
        return False


def _unknown(node: Element, index: dict[str, int], name: str, deps: dict) -> None:
    u = SubElement(node, "Unknown", index=str(index[name]))
    if name in deps:
        u.set("dependencies", " ".join(str(i) for i in sorted(index[d] for d in set(deps[name]))))
