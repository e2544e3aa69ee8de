"""FMI-side plumbing shared by the pythonfmu slave scripts in ``fmus/`` (slave side only).

Not imported by the FMI-free core. Each slave class derives from :class:`AdapterSlave`
and declares its variables once, as class attributes::

    parameters = (("i1", "real", 0.031468, "[kg.m2] inertia of the pendulum body"), ...)
    inputs     = (("tau", 0.0, "[N.m] motor torque on the wheel"), ...)
    outputs    = (("theta1", "[rad] pendulum angle"), ...)
    output_dependencies  = {"theta1": (), ...}          # ModelStructure/Outputs
    initial_dependencies = {"theta1": ("theta1_0",), ...}  # ModelStructure/InitialUnknowns

``iwip_fmu.build`` reads the two dependency maps to write the ModelStructure that
pythonfmu 0.7.0 omits (PythonFMU #131).

Errors (see :meth:`AdapterSlave.fail`): pythonfmu 0.7.0 ignores the return value of
``exit_initialization_mode`` and maps ``do_step() -> False`` to ``fmi2Discard``; the only
way to make an FMI call fail is a Python exception, which its C++ layer turns into
``fmi2Fatal`` after logging ``"Fatal py exception encountered: ..."``. :meth:`fail` therefore
first logs the message (status ``fmi2Error``, category ``logStatusError``) and then raises.
The C++ layer releases the instance, its log queue and the class once in its exception
handler and once more in ``fmi2FreeInstance``; :meth:`fail` parks one extra reference to
each in :data:`_RELEASED_TWICE` so that freeing a failed instance is safe.
"""
from __future__ import annotations

import math
from typing import ClassVar

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from .params import DEFAULT, PARAM_INFO

#: References kept for instances that failed (see the module docstring).
_RELEASED_TWICE: list[tuple[object, object, object]] = []

_KINDS = {"real": Real, "integer": Integer, "boolean": Boolean}
_CASTS = {"real": float, "integer": int, "boolean": bool}

#: The model parameters of Table I as ``parameters`` rows (every FMU has its own copy).
MODEL_PARAMETERS = tuple(
    (name, "real", getattr(DEFAULT, name), f"[{unit}] {text} (Table I)") for name, (unit, text) in PARAM_INFO.items()
)


class FmuError(RuntimeError):
    """Raised by :meth:`AdapterSlave.fail`; pythonfmu reports it as ``fmi2Fatal``."""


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

    def fail(self, message: str) -> None:
        """Log ``message`` as an ``fmi2Error`` naming this instance, then raise :class:`FmuError`.

        The log line reads ``"<ModelName> '<instance>': <message>"``; the FMI call then
        returns ``fmi2Fatal`` (pythonfmu 0.7.0, see the module docstring).
        """
        text = f"{self.modelName} '{self.instance_name}': {message}"
        self.log(text, status=Fmi2Status.error, category="logStatusError")
        _RELEASED_TWICE.append((self, self.log_queue, type(self)))
        raise FmuError(text)

    def bad_inputs(self, t: float) -> None:
        """Fail naming the first non-finite input (slow path, only after a cheap check failed)."""
        for name, _, _ in self.inputs:
            v = getattr(self, name)
            if not math.isfinite(v):
                self.fail(f"input '{name}' must be finite, got {v!r} at t={t!r} s")
        self.fail(f"non-finite input at t={t!r} s")

    def bad_outputs(self, t: float, values) -> None:
        """Fail naming the first non-finite value of ``values`` (in :attr:`outputs` order)."""
        for (name, _), v in zip(self.outputs, values):
            if not math.isfinite(v):
                self.fail(f"output '{name}' would become {v!r} at t={t!r} s from finite inputs (check parameters and step size)")
        self.fail(f"non-finite output at t={t!r} s")
