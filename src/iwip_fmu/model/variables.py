"""One declaration table per FMU: every variable's name, causality, type, start, unit, bounds.

The analogue of a Reference-FMUs ``config.h``: the slave scripts (``fmus/*.py``), the
modelDescription (``iwip_fmu.slave.fmi2.AdapterSlave.to_xml``), the I/O tables of
``fmus/README.md``, the interface scenarios are checked against when no FMU is built, the
gateway's plant-shaped interface, the reference adapter and the container outputs all read
these tables. Pure and stdlib only.

:data:`UNITS` gives each unit used here its SI base-unit exponents (FMI 2.0 section 2.2.2,
``<BaseUnit kg= m= s= A= K= mol= cd= rad=>``); a unit whose exponents are not integers
(``N.m/(rad/s)^0.5``) has none (``None``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .controller import PRESETS, READINGS
from .params import DEFAULT, FLOORS, GAIN_MIN, PARAM_INFO, STEP_MIN
from .plant import (
    DELAY_STEPS_MAX,
    MAX_STEP_MIN,
    MOTOR_KT_MAX,
    MOTOR_OPTIONS,
    STATE_BOUND,
    STEP_BOUND,
    SUBSTEPS_MAX,
)

CAUSALITIES = ("parameter", "input", "output")
#: The smallest positive double: the declared ``min`` of a parameter that takes any value > 0.
ANY_POSITIVE = 5e-324
TYPES = ("Real", "Integer", "Boolean", "String")

#: unit -> SI base-unit exponents (None: not expressible with integer exponents)
UNITS: dict[str, dict[str, int] | None] = {
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/s": {"kg": 1, "m": 2, "s": -3},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "N.m/(rad/s)^0.5": None,
    "kg.m2": {"kg": 1, "m": 2},
    "kg": {"kg": 1},
    "m": {"m": 1},
    "m/s2": {"m": 1, "s": -2},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "A": {"A": 1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "N.m/A": {"kg": 1, "m": 2, "s": -2, "A": -1},
}


@dataclass(frozen=True)
class Var:
    """One variable of an FMU.

    ``variability`` defaults to ``fixed`` for parameters, ``continuous`` for Real inputs
    and outputs, ``discrete`` otherwise. ``unit`` is written as the ``unit`` attribute of a
    Real (FMI 2.0 has none on Integer; there it is documentation only). ``min``/``max``
    are the accepted range (inclusive, as FMI's): the model accepts every bound and refuses
    the value just outside it (``tests/test_ranges.py``; docs/model.md "Declared ranges").
    """

    name: str
    causality: str
    type: str
    start: object = None
    unit: str = ""
    description: str = ""
    min: float | None = None
    max: float | None = None
    variability: str = ""

    def __post_init__(self):
        if self.causality not in CAUSALITIES:
            raise ValueError(f"{self.name}: causality {self.causality!r} not in {CAUSALITIES}")
        if self.type not in TYPES:
            raise ValueError(f"{self.name}: type {self.type!r} not in {TYPES}")
        if self.type == "Real" and self.unit not in UNITS:
            raise ValueError(f"{self.name}: unit {self.unit!r} has no entry in UNITS")
        if not self.variability:
            v = (
                "fixed"
                if self.causality == "parameter"
                else "continuous"
                if self.type == "Real"
                else "discrete"
            )
            object.__setattr__(self, "variability", v)
        if (self.start is None) != (self.causality == "output"):
            raise ValueError(f"{self.name}: inputs and parameters have a start, outputs none")


@dataclass(frozen=True)
class FmuSpec:
    """The declaration of one FMU.

    Attributes
    ----------
    name : str
        Model name (= model identifier, slave class name).
    description : str
        The modelDescription's ``description``.
    variables : tuple of Var
        In value-reference order.
    output_dependencies : dict
        Output -> the inputs it depends on directly (``ModelStructure/Outputs``).
    initial_dependencies : dict
        Output -> the inputs and parameters its value in Initialization Mode depends on
        (``ModelStructure/InitialUnknowns``).
    stop_time, step : float
        ``DefaultExperiment`` [s].
    handles_state : bool
        Whether the FMU saves, restores and serializes its state (``canGetAndSetFMUstate``,
        ``canSerializeFMUstate``; :mod:`iwip_fmu.slave.state`).
    no_state_reason : str
        Why not, when ``handles_state`` is false (in the messages of the refused calls).
    """

    name: str
    description: str
    variables: tuple[Var, ...]
    output_dependencies: dict[str, tuple[str, ...]] = field(default_factory=dict)
    initial_dependencies: dict[str, tuple[str, ...]] = field(default_factory=dict)
    stop_time: float = 1.0
    step: float = 1e-3
    handles_state: bool = True
    no_state_reason: str = ""

    def __post_init__(self):
        names = [v.name for v in self.variables]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.name}: duplicate variable names")
        for deps in (self.output_dependencies, self.initial_dependencies):
            for out, ins in deps.items():
                if out not in self.names("output") or not set(ins) <= set(names):
                    raise ValueError(
                        f"{self.name}: dependency {out} <- {ins} names an unknown variable"
                    )

    def names(self, causality: str | None = None) -> tuple[str, ...]:
        """Variable names (of one causality), in declaration order."""
        return tuple(
            v.name for v in self.variables if causality is None or v.causality == causality
        )

    def var(self, name: str) -> Var:
        """The variable called ``name`` (``KeyError`` if none)."""
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(f"{self.name} has no variable {name!r}")

    def units(self) -> tuple[str, ...]:
        """The units of the Real variables, sorted (the FMU's ``UnitDefinitions``)."""
        return tuple(sorted({v.unit for v in self.variables if v.unit and v.type == "Real"}))


def _par(name, type_, start, unit, text, lo=None, hi=None) -> Var:
    return Var(name, "parameter", type_, start, unit, text, lo, hi)


def _in(name, unit, text) -> Var:
    return Var(name, "input", "Real", 0.0, unit, text)


def _out(name, unit, text, type_="Real") -> Var:
    return Var(name, "output", type_, None, unit, text)


#: The model parameters of Table I (every FMU carries its own copy).
MODEL: tuple[Var, ...] = tuple(
    _par(name, "Real", getattr(DEFAULT, name), unit, f"{text} (Table I)", FLOORS[name])
    for name, (unit, text) in PARAM_INFO.items()
)
MODEL_NAMES = tuple(v.name for v in MODEL)

#: Initial plant state (eq. (12)'s x at the start time).
X0: tuple[Var, ...] = tuple(
    _par(name, "Real", 0.0, unit, text, -STATE_BOUND, STATE_BOUND)
    for name, unit, text in (
        ("theta1_0", "rad", "initial pendulum angle from the upright vertical"),
        ("dtheta1_0", "rad/s", "initial pendulum rate"),
        ("theta2_0", "rad", "initial wheel angle relative to the body"),
        ("dtheta2_0", "rad/s", "initial wheel rate relative to the body"),
    )
)
X0_NAMES = tuple(v.name for v in X0)

#: Plant options (fields of ``PlantConfig`` other than ``params``), in declaration order.
PLANT_OPTION_VARS: tuple[Var, ...] = (
    _par(
        "substeps",
        "Integer",
        1,
        "",
        "least number of RK4 sub-steps per communication step",
        1,
        SUBSTEPS_MAX,
    ),
    _par(
        "max_step",
        "Real",
        1e-3,
        "s",
        "longest RK4 sub-step: a communication step dt takes "
        f"max(substeps, ceil(dt/max_step)) equal sub-steps; 0 = no limit; else >= {MAX_STEP_MIN:g} s",
        0.0,
        STEP_BOUND,
    ),
    _par("tau_max", "Real", 0.0, "N.m", "motor torque saturation; 0 = none", 0.0),
    _par("b_visc", "Real", 0.0, "N.m.s/rad", "wheel viscous friction", 0.0),
    _par("tau_coulomb", "Real", 0.0, "N.m", "wheel Coulomb friction", 0.0),
    _par(
        "encoder_cpr",
        "Integer",
        0,
        "1/rev",
        "encoder counts per revolution for both angles; 0 = ideal",
        0,
    ),
    _par(
        "noise_std",
        "Real",
        0.0,
        "rad/s",
        "standard deviation of the additive velocity noise; 0 = none",
        0.0,
    ),
    _par("seed", "Integer", 0, "", "seed of the velocity noise"),
    _par(
        "delay_steps",
        "Integer",
        0,
        "",
        "measurement delay in communication steps; 0 = none",
        0,
        DELAY_STEPS_MAX,
    ),
)
#: The current-controlled DC motor of the plant (``PlantConfig.motor_*``, docs/actuator.md);
#: declared after the plant's outputs so that the older variables keep their value references.
MOTOR_VARS: tuple[Var, ...] = (
    _par(
        "motor_kt",
        "Real",
        0.0,
        "N.m/A",
        "motor torque constant = back-EMF constant [V.s/rad]; "
        "0 = ideal actuator (delivers the command at any wheel speed)",
        0.0,
        MOTOR_KT_MAX,
    ),
    _par("motor_R", "Real", 0.0, "Ohm", "motor winding resistance (> 0 when motor_V_max > 0)", 0.0),
    _par("motor_V_max", "Real", 0.0, "V", "supply voltage limit of the drive; 0 = none", 0.0),
    _par("motor_I_max", "Real", 0.0, "A", "current limit of the drive; 0 = none", 0.0),
)
assert tuple(v.name for v in MOTOR_VARS) == MOTOR_OPTIONS
#: plant option -> Python type (``PlantConfig`` keyword arguments)
PLANT_OPTIONS: dict[str, type] = {
    v.name: {"Real": float, "Integer": int}[v.type] for v in PLANT_OPTION_VARS + MOTOR_VARS
}

_Y = ("theta1", "dtheta1", "theta2", "dtheta2")


def _nominal_step(what: str) -> Var:
    return _par(
        "h",
        "Real",
        1e-3,
        "s",
        f"nominal communication step: a step within 1e-6 relative of h is taken as "
        f"exactly h (masters' rounding); any other positive step is {what}",
        STEP_MIN,
    )


PLANT = FmuSpec(
    "IWIPPlant",
    "Inertia wheel inverted pendulum, eq. (12) with input disturbances (29), RK4",
    MODEL
    + X0
    + PLANT_OPTION_VARS
    + (_nominal_step("integrated as given"),)
    + (
        _in(
            "tau",
            "N.m",
            "motor torque on the wheel (commanded; saturated at tau_max), held over the step",
        ),
        _in("d1", "N.m", "external disturbance torque on the pendulum body, held over the step"),
        _in("d2", "N.m", "external disturbance torque on the wheel, held over the step"),
        _out("theta1", "rad", "measured pendulum angle from the upright vertical"),
        _out("dtheta1", "rad/s", "measured pendulum rate"),
        _out("theta2", "rad", "measured wheel angle relative to the body"),
        _out("dtheta2", "rad/s", "measured wheel rate relative to the body"),
    )
    + MOTOR_VARS
    + (
        _out(
            "tau_m",
            "N.m",
            "delivered motor torque at the end of the step (final state, held command; "
            "ideal actuator: the command after tau_max)",
        ),
        _out(
            "i_m",
            "A",
            "motor current at the end of the step (tau_m = motor_kt i_m; 0 with the ideal actuator)",
        ),
    ),
    output_dependencies={y: () for y in _Y + ("tau_m", "i_m")},
    initial_dependencies={
        **{y: X0_NAMES + ("encoder_cpr", "noise_std", "seed") for y in _Y},
        **{y: ("dtheta2_0",) + MOTOR_OPTIONS for y in ("tau_m", "i_m")},
    },
    stop_time=1.0,
)

_PRESET = PRESETS["paper-torque"]
_CTRL_IN = ("theta1", "dtheta1", "dtheta2", "d1_hat", "d2_hat")
_CTRL_PARAMS: tuple[Var, ...] = (
    _par(
        "k1",
        "Real",
        _PRESET.k1,
        "N.m/(rad/s)^0.5",
        "STW gain K1 of (26); the unit is the torque reading's (reading 1: rad/s2/(rad/s)^0.5)",
        GAIN_MIN,
    ),
    _par(
        "k2",
        "Real",
        _PRESET.k2,
        "N.m/s",
        "STW integral gain K2 of (27); the unit is the torque reading's (reading 1: rad/s3)",
        GAIN_MIN,
    ),
    _par(
        "alpha1",
        "Real",
        _PRESET.alpha1,
        "1/s",
        "weight of the angle error in the sliding variable (28)",
        GAIN_MIN,
    ),
    _par(
        "reading",
        "Integer",
        READINGS.index(_PRESET.reading),
        "",
        "gain reading: 0 = torque (tau = v + beta), 1 = acceleration (tau = alpha v + beta)",
        0,
        1,
    ),
    _par(
        "use_observer",
        "Boolean",
        False,
        "",
        "use the disturbance estimates d1_hat, d2_hat (else taken as 0)",
    ),
    _par("tau_max", "Real", 0.0, "N.m", "output torque limit; 0 = none", 0.0),
    _nominal_step("the sample interval used as given"),
)
CONTROLLER = FmuSpec(
    "STWController",
    "Super-twisting controller on the strict-feedback form of the IWIP",
    _CTRL_PARAMS
    + MODEL
    + (
        _in("theta1", "rad", "measured pendulum angle"),
        _in("dtheta1", "rad/s", "measured pendulum rate"),
        _in("dtheta2", "rad/s", "measured wheel rate relative to the body"),
        _in("d1_hat", "N.m", "estimated disturbance torque on the pendulum body"),
        _in("d2_hat", "N.m", "estimated disturbance torque on the wheel"),
        _out("tau", "N.m", "torque command for the wheel motor, held until the next sample"),
        _out("sigma", "rad/s", "sliding variable (28) at the last sample"),
        _out("theta1d", "rad", "desired pendulum angle (21) at the last sample"),
        # after the older variables (their value references stay); docs/actuator.md
        _par(
            "anti_windup",
            "Boolean",
            False,
            "",
            "conditional integration: hold the integral of (27) while the "
            "delivered torque tau_m falls short of the command in the integral's direction",
        ),
        _in(
            "tau_m",
            "N.m",
            "torque the actuator delivered over the last interval (plant.tau_m); "
            "used only with anti_windup",
        ),
    ),
    output_dependencies={o: _CTRL_IN + ("tau_m",) for o in ("tau", "sigma", "theta1d")},
    initial_dependencies={
        o: _CTRL_IN + tuple(v.name for v in _CTRL_PARAMS + MODEL)
        for o in ("tau", "sigma", "theta1d")
    },
    stop_time=1.0,
)

OBSERVER = FmuSpec(
    "DisturbanceObserver",
    "Disturbance observer (31) of the IWIP",
    (
        _par("phi", "Real", 5.0, "1/s", "observer gain, L1 = diag(phi, phi)", GAIN_MIN),
        _par(
            "tau_lag",
            "Integer",
            0,
            "",
            "0: tau is the torque over the last step; 1: it is one sample newer (Jacobi)",
            0,
            1,
        ),
        _nominal_step("the sample interval used as given"),
    )
    + MODEL
    + (
        _in("theta1", "rad", "measured pendulum angle"),
        _in("dtheta1", "rad/s", "measured pendulum rate"),
        _in("dtheta2", "rad/s", "measured wheel rate relative to the body"),
        _in("tau", "N.m", "motor torque applied over the last step"),
        _out("d1_hat", "N.m", "estimated disturbance torque on the pendulum body"),
        _out("d2_hat", "N.m", "estimated disturbance torque on the wheel"),
    ),
    output_dependencies={o: ("theta1", "dtheta1", "dtheta2") for o in ("d1_hat", "d2_hat")},
    initial_dependencies={"d1_hat": (), "d2_hat": ()},
    stop_time=1.0,
)

#: The plant options a HELLO carries (docs/gateway-protocol.md): all but ``max_step``, which
#: the bench does not take (it sub-steps each commanded step with its own configuration).
#: Nor the motor (``MOTOR_OPTIONS``): IWGP/2's HELLO has no field for it; the virtual bench's motor is its own
#: (``iwip-fmu bench --motor-kt ...``; ideal unless configured, docs/actuator.md).
GATEWAY_PLANT_OPTIONS: dict[str, type] = {
    k: t for k, t in PLANT_OPTIONS.items() if k != "max_step" and k not in MOTOR_OPTIONS
}


#: why the gateway has no FMU state (issue 23 item 3)
_BENCH_STATE = (
    "the bench is a physical system (or a process standing for one) whose state moves on in "
    "real time and cannot be set back"
)


def _sent(v: Var) -> Var:
    return Var(
        v.name,
        v.causality,
        v.type,
        v.start,
        v.unit,
        f"{v.description} (sent to the bench)",
        v.min,
        v.max,
    )


GATEWAY = FmuSpec(
    "HardwareGateway",
    "Hardware gateway with the IWIPPlant interface: each step sends tau (d1, d2) to a test bench over IWGP/2 "
    "(UDP, HMAC-SHA256) and returns its measurements. It cannot save or restore its state "
    "(canGetAndSetFMUstate=false): " + _BENCH_STATE,
    MODEL
    + tuple(
        _sent(v)
        for v in X0 + PLANT_OPTION_VARS
        if v.name not in PLANT_OPTIONS or v.name in GATEWAY_PLANT_OPTIONS
    )
    + (
        _par("port", "Integer", 47800, "", "UDP port of the bench", 1, 65535),
        _par(
            "mode",
            "Integer",
            0,
            "",
            "0 lockstep (bench steps once per command), 1 real time (bench clock)",
            0,
            1,
        ),
        _par(
            "step_timeout",
            "Real",
            1.0,
            "s",
            "lockstep: budget of one step incl. retries; real time: link-loss timeout",
            ANY_POSITIVE,
        ),
        _par(
            "retries",
            "Integer",
            5,
            "",
            "lockstep: resends of a command (same sequence number) within step_timeout",
            0,
            1000,
        ),
        _par(
            "stale_after",
            "Real",
            0.002,
            "s",
            "real time: longest wait for a reply; older data is flagged stale",
            ANY_POSITIVE,
        ),
        _par("send_config", "Boolean", True, "", "send the plant parameters to the bench in HELLO"),
        _in("tau", "N.m", "motor torque command, sent to the bench"),
        _in(
            "d1",
            "N.m",
            "external torque on the body (applied by the virtual bench, ignored by a real one)",
        ),
        _in(
            "d2",
            "N.m",
            "external torque on the wheel (applied by the virtual bench, ignored by a real one)",
        ),
        _out("theta1", "rad", "pendulum angle from the upright vertical, measured by the bench"),
        _out("dtheta1", "rad/s", "pendulum angular rate, measured by the bench"),
        _out("theta2", "rad", "wheel angle relative to the body, measured by the bench"),
        _out("dtheta2", "rad/s", "wheel angular rate relative to the body, measured by the bench"),
        _out("data_age", "s", "real time: age of the measurement (0 in lockstep)"),
        _par("host", "String", "127.0.0.1", "", "bench address"),
        _par(
            "key_file",
            "String",
            "",
            "",
            "path of the shared key file (read at initialisation, never stored)",
        ),
        _out(
            "status",
            "",
            "status bits: 1 watchdog, 2 torque clamped, 4 fault, 8 stale, 16 stopped",
            "Integer",
        ),
    ),
    output_dependencies={o: () for o in _Y + ("data_age", "status")},
    initial_dependencies={
        **{y: X0_NAMES + ("encoder_cpr", "noise_std", "seed") for y in _Y},
        "data_age": (),
        "status": (),
    },
    stop_time=1.0,
    handles_state=False,
    no_state_reason=_BENCH_STATE,
)

#: model name -> declaration
SPECS: dict[str, FmuSpec] = {s.name: s for s in (PLANT, CONTROLLER, OBSERVER, GATEWAY)}
