"""FMI-side plumbing shared by the pythonfmu slave scripts in ``fmus/`` (slave side only).

Not imported by the FMI-free core. Each slave class derives from :class:`AdapterSlave`
and declares its variables once, as class attributes::

    parameters = (("i1", "real", 0.031468, "[kg.m2] inertia of the pendulum body"), ...)
    inputs     = (("tau", 0.0, "[N.m] motor torque on the wheel"), ...)
    outputs    = (("theta1", "[rad] pendulum angle"), ...)
    output_dependencies  = {"theta1": (), ...}          # ModelStructure/Outputs
    initial_dependencies = {"theta1": ("theta1_0",), ...}  # ModelStructure/InitialUnknowns

``iwip_fmu.build.fmus`` reads the two dependency maps to write the ModelStructure that
pythonfmu 0.7.0 omits (PythonFMU #131).

Errors (see :meth:`AdapterSlave.fail`): pythonfmu 0.7.0 turns a Python exception into
``fmi2Fatal``, ignores the return value of ``exit_initialization_mode`` and maps
``do_step() -> False`` to ``fmi2Discard``. Every FMU the project builds therefore has the
loader of :mod:`iwip_fmu.build.loader` as its binary, which wraps each instance: a call
during which the slave logs a message with status ``fmi2Error`` and category
``logStatusError`` returns ``fmi2Error``, and the instance stays in the error state
(FMI 2.0: only getters, ``fmi2Reset`` and ``fmi2FreeInstance`` are then accepted).
:meth:`fail` logs such a message and returns ``False`` (no exception): ``do_step`` returns
it, ``exit_initialization_mode`` just returns. An unexpected exception still gives
``fmi2Fatal`` (pythonfmu releases the Python instance in its handler; the loader then
does not call pythonfmu's ``fmi2FreeInstance``, which would release it a second time).

Every message is logged with ``%`` doubled: the FMI logger's message is a printf format,
and the loader formats it back to the text.

In Initialization Mode (before ``exit_initialization_mode`` has run), FMI masters such as
ecos and libcosim read the outputs (``initial="calculated"``, FMI 2.0 section 3.2.3): the
slaves give output getters (:meth:`AdapterSlave.provisional_outputs`) computing them from
the current parameters and inputs without advancing any state.
"""
from __future__ import annotations

import math
import operator
from typing import ClassVar

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from ..model.params import DEFAULT, PARAM_INFO

_KINDS = {"real": Real, "integer": Integer, "boolean": Boolean}
_CASTS = {"real": float, "integer": int, "boolean": bool}

#: The model parameters of Table I as ``parameters`` rows (every FMU has its own copy).
MODEL_PARAMETERS = tuple(
    (name, "real", getattr(DEFAULT, name), f"[{unit}] {text} (Table I)") for name, (unit, text) in PARAM_INFO.items()
)


#: relative tolerance of :meth:`AdapterSlave.check_step` (libcosim passes 1 ms as e.g.
#: 0.0009999999999994458 s: integer-ns time points differenced as doubles)
STEP_RTOL = 1e-6


class AdapterSlave(Fmi2Slave):
    """Base of the IWIP slaves: declared variables, start time, error reporting."""

    parameters: ClassVar[tuple[tuple[str, str, object, str], ...]] = ()
    inputs: ClassVar[tuple[tuple[str, float, str], ...]] = ()
    outputs: ClassVar[tuple[tuple[str, str], ...]] = ()
    output_dependencies: ClassVar[dict[str, tuple[str, ...]]] = {}
    initial_dependencies: ClassVar[dict[str, tuple[str, ...]]] = {}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.start_time = 0.0
        for name, kind, default, text in self.parameters:
            setattr(self, name, _CASTS[kind](default))
            self.register_variable(
                _KINDS[kind](name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed, description=text)
            )
        for name, default, text in self.inputs:
            setattr(self, name, float(default))
            self.register_variable(
                Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous, description=text)
            )
        for name, text in self.outputs:
            setattr(self, name, 0.0)
            self.register_variable(
                Real(
                    name,
                    causality=Fmi2Causality.output,
                    variability=Fmi2Variability.continuous,
                    initial=Fmi2Initial.calculated,
                    description=text,
                )
            )

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.start_time = float(start_time)

    # Fast Real access: pythonfmu's get_real/set_real call an isinstance check and a lambda
    # per value reference; one cached attrgetter per value-reference list halves the cost.
    # Before exit_initialization_mode the provisional getters (and pythonfmu's checks) apply.

    def _real_names(self) -> dict[int, str]:
        names = self.__dict__.get("_real_vr")
        if names is None:
            names = self._real_vr = {vr: v.name for vr, v in self.vars.items() if isinstance(v, Real)}
            self._real_get = {}
        return names

    def get_real(self, vrs):
        if self.initialized():
            key = tuple(vrs)
            get = self.__dict__.get("_real_get", {}).get(key)
            if get is None:
                names = self._real_names()
                if not all(vr in names for vr in key):
                    return super().get_real(vrs)  # raises pythonfmu's TypeError naming the reference
                get = self._real_get[key] = operator.attrgetter(*(names[vr] for vr in key))
            return [float(v) for v in get(self)] if len(key) > 1 else [float(get(self))]
        return super().get_real(vrs)

    def set_real(self, vrs, values):
        names = self._real_names()
        d = self.__dict__
        try:
            for vr, v in zip(vrs, values):
                d[names[vr]] = v
        except KeyError:
            super().set_real(vrs, values)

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

    def bad_inputs(self, t: float) -> bool:
        """Fail naming the first non-finite input (slow path, only after a cheap check failed)."""
        for name, _, _ in self.inputs:
            v = getattr(self, name)
            if not math.isfinite(v):
                return self.fail(f"input '{name}' must be finite, got {v!r} at t={t!r} s")
        return self.fail(f"non-finite input at t={t!r} s")

    def bad_outputs(self, t: float, values) -> bool:
        """Fail naming the first non-finite value of ``values`` (in :attr:`outputs` order)."""
        for (name, _), v in zip(self.outputs, values):
            if not math.isfinite(v):
                return self.fail(f"output '{name}' would become {v!r} at t={t!r} s from finite inputs (check parameters and step size)")
        return self.fail(f"non-finite output at t={t!r} s")

    def check_step(self, t: float, step_size: float) -> bool:
        """True when ``step_size`` equals parameter ``h`` within :data:`STEP_RTOL`; else :meth:`fail`.

        The slave then advances by ``h``, not by the step given, so a master's last-bit
        jitter (libcosim) changes nothing.
        """
        h = self.h
        if abs(step_size - h) <= STEP_RTOL * h:
            return True
        return self.fail(f"step size {step_size!r} s at t={t!r} s differs from parameter 'h' = {h!r} s")

    def provisional_outputs(self) -> tuple[float, ...] | None:
        """Outputs in Initialization Mode (:attr:`outputs` order), or None for the stored values.

        Called by the output getters while :meth:`initialized` is False; must not raise
        nor change state. Default: None.
        """
        return None

    def initialized(self) -> bool:
        """True once ``exit_initialization_mode`` has succeeded (slaves override)."""
        return True

    def install_provisional_getters(self) -> None:
        """Make the output getters return :meth:`provisional_outputs` until :meth:`initialized`."""
        index = {name: i for i, (name, _) in enumerate(self.outputs)}
        for var in self.vars.values():
            if var.name in index:
                var.getter = self._getter(var.name, index[var.name])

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
