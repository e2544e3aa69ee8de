"""FMI 2.0 state-machine probes: misuse a co-simulation FMU through fmpy and judge its answer.

Each probe opens a fresh instance (:func:`iwip_fmu.host.session.open_slave`), brings it to the
state the misuse needs (``instantiated``, or ``step`` = after ``fmi2ExitInitializationMode``),
makes the one wrong call and expects, per FMI 2.0 section 2.1.3 / 4.2.4:

* the call answers **fmi2Error** (3): not fmi2OK (silently accepted), not fmi2Fatal;
* a log message with status fmi2Error names the **FMI call** (``fmi2SetReal``,
  ``fmi2DoStep``, ...) and the **variable** (its name; for an unknown value reference, the
  number; for a doStep argument, ``communicationStepSize`` / ``currentCommunicationPoint``);
* the instance stays usable: a getter of the outputs answers fmi2OK, ``fmi2Reset``
  answers fmi2OK and the instance initialises and steps again afterwards.

The probes (``PROBES``) are the misuse list of issue 11 item 4. ``reset_equals_first_run``
is not a misuse: 10 steps with a non-zero input, ``fmi2Reset``, the same 10 steps again must
give the same outputs bit for bit.

Probes are generic: the variables are taken from the modelDescription (the first fixed Real
parameter, the first Real output and input). ``start_values`` are set in Initialization Mode
before each use of step mode (e.g. a gateway's ``key_file`` and ``port``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmpy.fmi1 import FMICallException

from .session import Slave, close_slave, open_slave

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
STATUS = {
    OK: "fmi2OK",
    WARNING: "fmi2Warning",
    DISCARD: "fmi2Discard",
    ERROR: "fmi2Error",
    FATAL: "fmi2Fatal",
    5: "fmi2Pending",
}
#: steps of the reset probe
RESET_STEPS = 10


@dataclass(frozen=True)
class Target:
    """What the probes of one FMU work on (read from its modelDescription)."""

    path: Path
    h: float
    vr: dict[str, int]
    types: dict[str, str]
    fixed_real: str | None
    real_output: str | None
    real_input: str | None
    unknown_vr: int
    start_values: dict[str, Any]


class ProbeFailed(Exception):
    """A probe's precondition failed (e.g. the instance does not reach step mode)."""


def _call(fn: Callable, *args) -> int:
    """Call an fmpy FMU2Slave method; its status (fmpy raises for status > fmi2Warning)."""
    try:
        fn(*args)
    except FMICallException as e:
        return int(e.status)
    return OK


def _set(s: Slave, name: str, value: Any) -> int:
    vr, t = [s.vr[name]], s.types[name]
    f = {
        "Real": s.fmu.setReal,
        "Integer": s.fmu.setInteger,
        "Boolean": s.fmu.setBoolean,
        "String": s.fmu.setString,
    }[t]
    if t == "String":
        value = str(value)
    return _call(f, vr, [value])


def _to_step_mode(s: Slave, t: Target) -> None:
    for what, st in (
        ("fmi2SetupExperiment", _call(s.fmu.setupExperiment, None, 0.0)),
        ("fmi2EnterInitializationMode", _call(s.fmu.enterInitializationMode)),
    ):
        if st != OK:
            raise ProbeFailed(f"{what} answered {STATUS.get(st, st)}: {_errors_text(s)}")
    for name, value in t.start_values.items():
        st = _set(s, name, value)
        if st != OK:
            raise ProbeFailed(
                f"setting start value {name} = {value!r} answered {STATUS.get(st, st)}: {_errors_text(s)}"
            )
    st = _call(s.fmu.exitInitializationMode)
    if st != OK:
        raise ProbeFailed(
            f"fmi2ExitInitializationMode answered {STATUS.get(st, st)}: {_errors_text(s)}"
        )


def _errors_text(s: Slave, since: int = 0) -> str:
    msgs = [m for st, _, m in s.messages[since:] if st >= ERROR]
    return " | ".join(msgs)[-400:] if msgs else "(no error message logged)"


def _names(text: str, word: str) -> bool:
    return re.search(rf"(?<![\w.]){re.escape(word)}(?![\w])", text) is not None


@dataclass(frozen=True)
class Misuse:
    """One probe: reach ``state``, make the call, expect fmi2Error naming ``call`` and ``variable``."""

    name: str
    what: str
    state: str  # "instantiated" | "step"
    needs: str  # Target attribute that must be set, or ""
    act: Callable[[Slave, Target], list[tuple[str, int]]]  # -> [(call, status)] in order
    variable: Callable[[Target], str | None]


def _m(name, what, state, needs, act, variable=lambda t: None) -> Misuse:
    return Misuse(name, what, state, needs, act, variable)


PROBES: tuple[Misuse, ...] = (
    _m(
        "set_fixed_parameter_after_init",
        "fmi2SetReal of a fixed parameter after fmi2ExitInitializationMode",
        "step",
        "fixed_real",
        lambda s, t: [("fmi2SetReal", _set(s, t.fixed_real, 1.0))],
        lambda t: t.fixed_real,
    ),
    _m(
        "set_output",
        "fmi2SetReal of an output (step mode)",
        "step",
        "real_output",
        lambda s, t: [("fmi2SetReal", _set(s, t.real_output, 0.5))],
        lambda t: t.real_output,
    ),
    _m(
        "set_output_before_init",
        "fmi2SetReal of an output before initialisation",
        "instantiated",
        "real_output",
        lambda s, t: [("fmi2SetReal", _set(s, t.real_output, 0.5))],
        lambda t: t.real_output,
    ),
    _m(
        "get_unknown_vr",
        "fmi2GetReal of an unknown value reference",
        "step",
        "",
        lambda s, t: [("fmi2GetReal", _call(s.fmu.getReal, [t.unknown_vr]))],
        lambda t: str(t.unknown_vr),
    ),
    _m(
        "set_unknown_vr",
        "fmi2SetReal of an unknown value reference",
        "step",
        "",
        lambda s, t: [("fmi2SetReal", _call(s.fmu.setReal, [t.unknown_vr], [0.0]))],
        lambda t: str(t.unknown_vr),
    ),
    _m(
        "get_wrong_type",
        "fmi2GetInteger of a Real output",
        "step",
        "real_output",
        lambda s, t: [("fmi2GetInteger", _call(s.fmu.getInteger, [t.vr[t.real_output]]))],
        lambda t: t.real_output,
    ),
    _m(
        "do_step_before_init",
        "fmi2DoStep right after fmi2Instantiate",
        "instantiated",
        "",
        lambda s, t: [("fmi2DoStep", _call(s.fmu.doStep, 0.0, t.h))],
    ),
    _m(
        "do_step_zero",
        "fmi2DoStep with communicationStepSize = 0",
        "step",
        "",
        lambda s, t: [("fmi2DoStep", _call(s.fmu.doStep, 0.0, 0.0))],
        lambda t: "communicationStepSize",
    ),
    _m(
        "do_step_negative",
        "fmi2DoStep with a negative communicationStepSize",
        "step",
        "",
        lambda s, t: [("fmi2DoStep", _call(s.fmu.doStep, 0.0, -t.h))],
        lambda t: "communicationStepSize",
    ),
    _m(
        "do_step_nan",
        "fmi2DoStep with communicationStepSize = NaN",
        "step",
        "",
        lambda s, t: [("fmi2DoStep", _call(s.fmu.doStep, 0.0, math.nan))],
        lambda t: "communicationStepSize",
    ),
    _m(
        "do_step_wrong_point",
        "fmi2DoStep at a currentCommunicationPoint 10 steps ahead of the FMU's time",
        "step",
        "",
        lambda s, t: [("fmi2DoStep", _call(s.fmu.doStep, 10 * t.h, t.h))],
        lambda t: "currentCommunicationPoint",
    ),
    _m(
        "nan_input",
        "a NaN input, then fmi2DoStep",
        "step",
        "real_input",
        lambda s, t: _then_step(s, t, math.nan),
        lambda t: t.real_input,
    ),
    _m(
        "inf_input",
        "an infinite input, then fmi2DoStep",
        "step",
        "real_input",
        lambda s, t: _then_step(s, t, math.inf),
        lambda t: t.real_input,
    ),
)


def _then_step(s: Slave, t: Target, value: float) -> list[tuple[str, int]]:
    st = _set(s, t.real_input, value)
    if st != OK:
        return [("fmi2SetReal", st)]
    return [("fmi2SetReal", st), ("fmi2DoStep", _call(s.fmu.doStep, 0.0, t.h))]


def target_of(fmu: str | Path, start_values: dict[str, Any] | None = None) -> Target:
    """The :class:`Target` of ``fmu``: its step (DefaultExperiment, else 1 ms) and probe variables."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    mv = md.modelVariables

    def first(pred) -> str | None:
        return next((v.name for v in mv if pred(v)), None)

    de = md.defaultExperiment
    h = float(de.stepSize) if de is not None and de.stepSize else 1e-3
    return Target(
        Path(fmu),
        h,
        {v.name: v.valueReference for v in mv},
        {v.name: v.type for v in mv},
        first(
            lambda v: v.causality == "parameter" and v.variability == "fixed" and v.type == "Real"
        ),
        first(lambda v: v.causality == "output" and v.type == "Real"),
        first(lambda v: v.causality == "input" and v.type == "Real"),
        max(v.valueReference for v in mv) + 1000,
        dict(start_values or {}),
    )


def _usable_after_error(s: Slave, t: Target, fatal: bool) -> list[str]:
    """Getters answer fmi2OK, fmi2Reset answers fmi2OK, and the instance runs a step again."""
    if fatal:
        return []
    out = []
    outs = [s.vr[n] for n, ty in s.types.items() if ty == "Real" and n in _outputs(t)]
    if outs:
        st = _call(s.fmu.getReal, outs)
        if st != OK:
            out.append(
                f"fmi2GetReal of the outputs after the error answered {STATUS.get(st, st)} (getters must still work)"
            )
    st = _call(s.fmu.reset)
    if st != OK:
        return out + [f"fmi2Reset after the error answered {STATUS.get(st, st)}: {_errors_text(s)}"]
    try:
        _to_step_mode(s, t)
    except ProbeFailed as e:
        return out + [f"after fmi2Reset: {e}"]
    n = len(s.messages)
    st = _call(s.fmu.doStep, 0.0, t.h)
    if st != OK:
        out.append(
            f"fmi2DoStep after fmi2Reset answered {STATUS.get(st, st)}: {_errors_text(s, n)}"
        )
    else:
        _call(s.fmu.terminate)
    return out


_OUTPUTS: dict[Path, set[str]] = {}


def _outputs(t: Target) -> set[str]:
    if t.path not in _OUTPUTS:
        from fmpy import read_model_description

        _OUTPUTS[t.path] = {
            v.name
            for v in read_model_description(str(t.path)).modelVariables
            if v.causality == "output"
        }
    return _OUTPUTS[t.path]


def run_probe(p: Misuse, t: Target) -> list[str]:
    """Run one probe on a fresh instance; the problems found (empty: as FMI 2.0 requires)."""
    if p.needs and getattr(t, p.needs) is None:
        return []  # nothing of that kind to misuse (e.g. an FMU without Real inputs)
    s = open_slave(t.path, f"probe_{p.name}")
    try:
        if p.state == "step":
            try:
                _to_step_mode(s, t)
            except ProbeFailed as e:
                return [f"{p.name}: cannot reach step mode: {e}"]
        n = len(s.messages)
        calls = p.act(s, t)
        call, st = calls[-1]
        if st == OK:
            return [
                f"{p.name}: {p.what}: silently accepted (fmi2OK from every call), expected fmi2Error"
            ]
        problems = []
        if st != ERROR:
            problems.append(
                f"{p.name}: {p.what}: {call} answered {STATUS.get(st, st)}, expected fmi2Error"
            )
        errs = [m for stat, _, m in s.messages[n:] if stat >= ERROR]
        var = p.variable(t)
        if not any(_names(m, call) and (var is None or _names(m, var)) for m in errs):
            want = f"the call {call}" + (f" and {var!r}" if var else "")
            problems.append(f"{p.name}: no error message names {want}: {_errors_text(s, n)}")
        problems += [f"{p.name}: {x}" for x in _usable_after_error(s, t, fatal=(st == FATAL))]
        return problems
    finally:
        s.state = "failed"  # never fmi2Terminate a probed instance: only free it
        close_slave(s)


def reset_problems(t: Target) -> list[str]:
    """A run after ``fmi2Reset`` equals the first run (10 steps, the first Real input at 0.01)."""
    s = open_slave(t.path, "probe_reset")
    try:
        runs = []
        for i in range(2):
            if i:
                st = _call(s.fmu.reset)
                if st != OK:
                    return [
                        f"reset_equals_first_run: fmi2Reset answered {STATUS.get(st, st)}: {_errors_text(s)}"
                    ]
            try:
                _to_step_mode(s, t)
            except ProbeFailed as e:
                return [f"reset_equals_first_run: run {i + 1}: {e}"]
            outs = [s.vr[n] for n in sorted(_outputs(t)) if s.types[n] == "Real"]
            rows = []
            for k in range(RESET_STEPS):
                if t.real_input is not None and _set(s, t.real_input, 0.01) != OK:
                    return [
                        f"reset_equals_first_run: run {i + 1}: fmi2SetReal failed: {_errors_text(s)}"
                    ]
                st = _call(s.fmu.doStep, k * t.h, t.h)
                if st != OK:
                    return [
                        f"reset_equals_first_run: run {i + 1}: fmi2DoStep at step {k} answered "
                        f"{STATUS.get(st, st)}: {_errors_text(s)}"
                    ]
                rows.append(list(s.fmu.getReal(outs)) if outs else [])
            runs.append(rows)
        if runs[0] != runs[1]:
            k = next(i for i, (a, b) in enumerate(zip(*runs)) if a != b)
            return [
                f"reset_equals_first_run: after fmi2Reset step {k} gives {runs[1][k]}, the first run {runs[0][k]}"
            ]
        return []
    finally:
        s.state = "failed"
        close_slave(s)


def probe_problems(fmu: str | Path, start_values: dict[str, Any] | None = None) -> list[str]:
    """Every probe of ``PROBES`` and the reset probe on ``fmu``; one line per problem."""
    t = target_of(fmu, start_values)
    out: list[str] = []
    for p in PROBES:
        out += run_probe(p, t)
    return out + reset_problems(t)
