"""Model parameters of the inertia wheel inverted pendulum (Table I of the paper).

One place defines the physical parameters, their units and the derived constants
``I = m l**2 + M L**2 + i1`` and ``m0 = m l + M L`` (Sec. III). Every FMU, the
reference simulation and the tests take their defaults from here.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from functools import cached_property

from ..errors import IwipError, ParameterError  # noqa: F401  (re-exported for the slave scripts)

#: name -> (unit, description); the order is Table I's.
PARAM_INFO: dict[str, tuple[str, str]] = {
    "i1": ("kg.m2", "inertia of the pendulum body"),
    "i2": ("kg.m2", "inertia of the wheel"),
    "l": ("m", "body centre-of-mass position"),
    "L": ("m", "wheel centre-of-mass position"),
    "m": ("kg", "body mass"),
    "M": ("kg", "wheel mass"),
    "g": ("m/s2", "gravitational acceleration"),
}


#: The smallest accepted value of each parameter of Table I (the declared ``min``, docs/model.md
#: "Declared ranges"): a positive physical floor for the masses [kg], lengths [m] and inertias
#: [kg.m2]; ``g`` may be 0 (a horizontal rig, a spin-up test): its floor is 0 itself.
FLOORS: dict[str, float] = {
    "i1": 1e-9,
    "i2": 1e-9,
    "l": 1e-6,
    "L": 1e-6,
    "m": 1e-6,
    "M": 1e-6,
    "g": 0.0,
}
#: The smallest accepted nominal step ``h`` [s] (1 ns: libcosim's time resolution).
STEP_MIN = 1e-9
#: The smallest accepted gain (STW ``k1``, ``k2``, ``alpha1``; observer ``phi``).
GAIN_MIN = 1e-9


def check_positive(name: str, value: float) -> float:
    """Return ``float(value)`` or raise :exc:`~iwip_fmu.errors.ParameterError` unless it is finite and > 0."""
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ParameterError(f"parameter '{name}' must be finite and > 0, got {value!r}")
    return v


def check_nonnegative(name: str, value: float) -> float:
    """Return ``float(value)`` or raise :exc:`~iwip_fmu.errors.ParameterError` unless it is finite and >= 0."""
    v = float(value)
    if not math.isfinite(v) or v < 0.0:
        raise ParameterError(f"parameter '{name}' must be finite and >= 0, got {value!r}")
    return v


def check_at_least(name: str, value: float, floor: float) -> float:
    """Return ``float(value)`` unless it is not finite, not > 0 (:func:`check_positive`'s message)
    or below the positive ``floor``, the parameter's declared ``min`` (:exc:`~iwip_fmu.errors.ParameterError`)."""
    v = check_positive(name, value)
    if v < floor:
        raise ParameterError(
            f"parameter '{name}' must be >= {floor!r} (its declared min), got {value!r}"
        )
    return v


def check_step(value: float) -> float:
    """The nominal step ``h`` [s]: finite and >= :data:`STEP_MIN` (:func:`check_at_least`)."""
    return check_at_least("h", value, STEP_MIN)


def check_finite(name: str, value: float) -> float:
    """Return ``float(value)`` or raise :exc:`~iwip_fmu.errors.ParameterError` unless it is finite."""
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(f"parameter '{name}' must be finite, got {value!r}")
    return v


@dataclass(frozen=True)
class IWIPParams:
    """Physical parameters of the IWIP, Table I of the paper (SI units).

    Attributes
    ----------
    i1 : float
        Inertia of the pendulum body [kg.m2].
    i2 : float
        Inertia of the wheel [kg.m2].
    l : float
        Body centre-of-mass position [m].
    L : float
        Wheel centre-of-mass position [m].
    m : float
        Body mass [kg].
    M : float
        Wheel mass [kg].
    g : float
        Gravitational acceleration [m/s2].
    """

    i1: float = 0.031468
    i2: float = 4.176e-4
    l: float = 0.06  # noqa: E741
    L: float = 0.044
    m: float = 3.228
    M: float = 0.86422
    g: float = 9.8

    @cached_property  # computed once per parameter set: the plants read it every step
    def I(self) -> float:  # noqa: E743 - the paper's name
        """Pendulum inertia about the pivot, ``I = m l^2 + M L^2 + i1`` [kg.m2] (Sec. III)."""
        return self.m * self.l**2 + self.M * self.L**2 + self.i1

    @cached_property
    def m0(self) -> float:
        """Gravity moment arm times mass, ``m0 = m l + M L`` [kg.m] (Sec. III)."""
        return self.m * self.l + self.M * self.L

    def validated(self) -> IWIPParams:
        """Return ``self`` after checking every parameter is finite and at least its floor
        (:data:`FLOORS`: ``g >= 0``, the others positive).

        Raises
        ------
        ParameterError
            Naming the first offending parameter and its value.
        """
        for f in fields(self):
            floor = FLOORS[f.name]
            v = getattr(self, f.name)
            if floor > 0.0:
                check_at_least(f.name, v, floor)
            else:
                check_nonnegative(f.name, v)
        return self

    def with_(self, **changes: float) -> IWIPParams:
        """Return a copy with some parameters changed (unknown names raise ``TypeError``)."""
        return replace(self, **changes)

    def scaled(self, factor: float) -> IWIPParams:
        """Return a copy with every inertia, length and mass multiplied by ``factor`` (``g`` kept)."""
        return replace(self, **{k: v * factor for k, v in asdict(self).items() if k != "g"})

    def as_dict(self) -> dict[str, float]:
        """Parameters as a plain ``{name: value}`` dict."""
        return asdict(self)


DEFAULT = IWIPParams()
