"""FMI 2.0 conformance of the built FMUs (issue 11 items 1-4): modelDescription = table, any
step, DefaultExperiment, the call x state misuse matrix through ``fmpy.fmi2.FMU2Slave``."""

from __future__ import annotations

import math
import random
import subprocess
import sys

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

from iwip_fmu.host.fmu import close_slave, open_slave, opened
from iwip_fmu.model.controller import PRESETS, ControllerConfig
from iwip_fmu.model.observer import ObserverConfig
from iwip_fmu.model.params import DEFAULT
from iwip_fmu.model.plant import Plant, PlantConfig, derivatives, joint_torque
from iwip_fmu.model.variables import SPECS, UNITS
from iwip_fmu.reference import LoopConfig, simulate

pytestmark = pytest.mark.fmu

LOOP = ("IWIPPlant", "STWController", "DisturbanceObserver")
Y = ("theta1", "dtheta1", "theta2", "dtheta2")


# --- the modelDescription is the declaration table ---------------------------------------


def _fmt(v, type_):
    if type_ == "Boolean":
        return v in (True, "true", "1")
    return {"Real": float, "Integer": int, "String": str}[type_](v)


@pytest.mark.parametrize("name", sorted(SPECS))
def test_model_description_equals_the_table(built_fmus, name):
    spec = SPECS[name]
    md = read_model_description(str(built_fmus[name]), validate=True)
    assert md.modelName == name and md.coSimulation.modelIdentifier == name
    assert md.coSimulation.canHandleVariableCommunicationStepSize is True
    assert md.coSimulation.needsExecutionTool is False
    de = md.defaultExperiment
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == (
        0.0,
        spec.stop_time,
        1e-3,
    )
    assert [v.name for v in md.modelVariables] == list(spec.names())
    for v, t in zip(md.modelVariables, spec.variables):
        where = f"{name}.{t.name}"
        assert (v.causality, v.variability, v.type, v.description) == (
            t.causality,
            t.variability,
            t.type,
            t.description,
        ), where
        assert not v.description.startswith("["), where
        if t.start is None:
            assert v.start is None and v.initial == "calculated", where
        else:
            assert _fmt(v.start, t.type) == t.start, where
            if t.type == "Real":
                assert v.start == repr(float(t.start)), f"{where}: start not in shortest repr"
        if t.type == "Real":
            assert v.unit == t.unit and v.unit, where
        for key in ("min", "max"):
            want = getattr(t, key)
            got = getattr(v, key)
            assert (got is None) if want is None else (float(got) == want), f"{where}.{key}"
    units = {u.name: u for u in md.unitDefinitions}
    assert set(units) == set(spec.units())
    for uname, u in units.items():
        exps = UNITS[uname]
        if exps is None:
            assert u.baseUnit is None, uname
        else:
            got = {
                k: getattr(u.baseUnit, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
            }
            assert {k: e for k, e in got.items() if e} == exps, uname
    outs = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert outs == {o: sorted(spec.output_dependencies[o]) for o in spec.names("output")}
    init = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.initialUnknowns}
    assert init == {o: sorted(spec.initial_dependencies[o]) for o in spec.names("output")}


def test_plant_and_gateway_share_their_plant_rows():
    """The encoder_cpr drift (1/rev vs -) cannot come back: one row, in both FMUs."""
    plant, gw = SPECS["IWIPPlant"], SPECS["HardwareGateway"]
    for v in gw.variables:
        if v.name in plant.names() and v.causality == "parameter":
            p = plant.var(v.name)
            assert (v.type, v.start, v.unit, v.min, v.max) == (
                p.type,
                p.start,
                p.unit,
                p.min,
                p.max,
            ), v.name
            assert v.description.startswith(p.description), v.name
    assert gw.var("encoder_cpr").unit == plant.var("encoder_cpr").unit == "1/rev"
    assert set(plant.names("input")) == set(gw.names("input"))
    assert set(Y) <= set(
        gw.names("output")
    )  # the measurement (the plant's motor outputs have no bench source)


def test_validate_fmu_gives_no_problem(built_fmus):
    from fmpy.validation import validate_fmu

    for name, path in built_fmus.items():
        assert validate_fmu(str(path)) == [], name


# --- fmpy.simulate_fmu with no options -----------------------------------------------------


@pytest.mark.parametrize("name", LOOP)
def test_simulate_fmu_with_no_options(built_fmus, name):
    """``fmpy.simulate_fmu(X.fmu)``: its DefaultExperiment (0..1 s, 1 ms) and any step it picks work."""
    import fmpy

    r = fmpy.simulate_fmu(str(built_fmus[name]))
    assert r["time"][0] == 0.0 and abs(r["time"][-1] - 1.0) < 1e-12 and len(r) == 1001
    r = fmpy.simulate_fmu(
        str(built_fmus[name]), step_size=7e-3, output_interval=7e-3, stop_time=0.7
    )
    assert len(r) == 101 and abs(r["time"][-1] - 0.7) < 1e-9


def test_gateway_without_a_bench_fails_with_one_clear_error(built_fmus):
    s = open_slave(built_fmus["HardwareGateway"], "gw")
    try:
        with pytest.raises(FMICallException) as exc:
            s.initialize()
        assert exc.value.function == "fmi2ExitInitializationMode" and exc.value.status == 3
        assert s.errors() == [
            "HardwareGateway 'gw': fmi2ExitInitializationMode: parameter 'key_file' is empty: set it "
            "to the path of the key file shared with the bench"
        ]
    finally:
        close_slave(s)


# --- any communication step ------------------------------------------------------------------


def _fine(x, tau, d1, d2, h, cfg, dt_max=2e-5):
    """Reference integrator: textbook RK4 on eq. (12) with sub-steps <= dt_max over the held inputs."""

    def f(s):
        return derivatives(
            s, joint_torque(tau, s[3], cfg.tau_max, cfg.b_visc, cfg.tau_coulomb), d1, d2, cfg.params
        )

    n = max(1, math.ceil(h / dt_max))
    dt = h / n
    for _ in range(n):
        k1 = f(x)
        k2 = f(tuple(a + 0.5 * dt * b for a, b in zip(x, k1)))
        k3 = f(tuple(a + 0.5 * dt * b for a, b in zip(x, k2)))
        k4 = f(tuple(a + dt * b for a, b in zip(x, k3)))
        x = tuple(a + dt / 6 * (p + 2 * q + 2 * r + s) for a, p, q, r, s in zip(x, k1, k2, k3, k4))
    return x


def _plant_run(path, steps, x0=(0.1, -0.3, 0.0, 5.0), opts=None):
    """The FMU (h left at 1 ms) over ``steps``; returns (fmu outputs, fine reference, core) per step."""
    opts = opts or {}
    cfg = PlantConfig(max_step=1e-3, **opts)
    core = Plant(cfg, x0)
    x = x0
    errs, exact = [], True
    with opened(path, "steps") as s:
        s.initialize(**opts, **dict(zip(("theta1_0", "dtheta1_0", "theta2_0", "dtheta2_0"), x0)))
        t = 0.0
        for k, dt in enumerate(steps):  # noqa: B007
            tau, d1 = 0.05 * math.sin(7 * t), (0.2 if 0.1 <= t < 0.15 else 0.0)
            s.set(tau=tau, d1=d1, d2=0.0)
            s.do_step(t, dt)
            y = s.get(*Y)
            exact &= y == list(core.step(tau, d1, 0.0, dt))
            x = _fine(x, tau, d1, 0.0, dt, cfg)
            errs.append(max(abs(a - b) for a, b in zip(y, x)))
            t += dt
        assert not s.errors()
    return max(errs), exact, t


@pytest.mark.parametrize("dt", [2.5e-4, 1e-3, 2e-3, 5e-3, 1e-2, 3.3e-2])
def test_plant_at_fixed_steps_against_the_reference_integrator(built_fmus, dt):
    n = round(0.5 / dt)
    err, exact, t = _plant_run(built_fmus["IWIPPlant"], [dt] * n)
    assert exact  # the FMU is the core's Plant with max_step = 1 ms
    assert err < 2e-9, f"dt={dt}: max error {err:.3e} against the fine RK4"
    assert abs(t - n * dt) < 1e-9


def test_plant_at_random_variable_steps_against_the_reference_integrator(built_fmus):
    rng = random.Random(11)
    steps = (
        [rng.uniform(1e-4, 8e-3) for _ in range(150)]
        + [1e-3] * 50
        + [rng.choice([3e-4, 4e-3]) for _ in range(100)]
    )
    err, exact, _ = _plant_run(built_fmus["IWIPPlant"], steps, opts=dict(b_visc=1e-4, tau_max=0.04))
    assert exact
    assert err < 2e-9, f"max error {err:.3e} against the fine RK4"


def _closed_loop(built_fmus, step, n, h_param, theta1_0=0.05, use_observer=True):
    """Gauss-Seidel loop over the three FMUs through FMU2Slave; FMU parameter h = h_param."""
    rows = []
    with (
        opened(built_fmus["IWIPPlant"], "p") as p,
        opened(built_fmus["DisturbanceObserver"], "o") as o,
        opened(built_fmus["STWController"], "c") as c,
    ):
        p.initialize(theta1_0=theta1_0, h=h_param)
        y = p.get(*Y)
        o.initialize(theta1=y[0], dtheta1=y[1], dtheta2=y[3], tau=0.0, h=h_param, tau_lag=0)
        dh = o.get("d1_hat", "d2_hat")
        c.initialize(
            theta1=y[0],
            dtheta1=y[1],
            dtheta2=y[3],
            d1_hat=dh[0],
            d2_hat=dh[1],
            h=h_param,
            use_observer=use_observer,
        )
        tau = c.get("tau")[0]
        for k in range(n + 1):
            t = k * step
            d1 = 0.3 if 0.5 <= t < 0.55 else 0.0
            rows.append((t, *y, tau, *dh))
            if k == n:
                break
            p.set(tau=tau, d1=d1, d2=0.0)
            p.do_step(t, step)
            y = p.get(*Y)
            o.set(theta1=y[0], dtheta1=y[1], dtheta2=y[3], tau=tau)
            o.do_step(t, step)
            dh = o.get("d1_hat", "d2_hat")
            c.set(theta1=y[0], dtheta1=y[1], dtheta2=y[3], d1_hat=dh[0], d2_hat=dh[1])
            c.do_step(t, step)
            tau = c.get("tau")[0]
    return np.array(rows)


@pytest.mark.parametrize("step", [5e-4, 2e-3, 5e-3])
def test_closed_loop_at_other_steps_against_the_monolithic_reference(built_fmus, step):
    """At 0.5, 2 and 5 ms, with the FMUs' h = the step (as the master sets it) and with h left at
    1 ms (the variable-step path): the reference loop at the same step, bit for bit."""
    from iwip_fmu.model.events import Pulse

    n = round(1.5 / step)
    cfg = LoopConfig(
        plant=PlantConfig(max_step=1e-3),
        controller=ControllerConfig(use_observer=True),
        observer=ObserverConfig(),
        x0=(0.05, 0.0, 0.0, 0.0),
        stop_time=n * step,
        step=step,
        pulses=(Pulse("plant.d1", 0.5, 0.05, 0.3),),
    )
    ref = simulate(cfg)
    want = np.column_stack(
        [
            ref[c]
            for c in ("time", "theta1", "dtheta1", "theta2", "dtheta2", "tau", "d1_hat", "d2_hat")
        ]
    )
    for h_param in (step, 1e-3):
        got = _closed_loop(built_fmus, step, n, h_param)
        assert got.shape == want.shape
        err = np.max(np.abs(got[:, 1:] - want[:, 1:]), axis=0)
        assert np.array_equal(got, want), (
            f"step {step}, h {h_param}: max errors {err}"
        )  # same formulas: bit for bit
    assert np.max(np.abs(want[:, 1])) > 0.01  # the loop did something


def test_controller_variable_steps_equal_forward_euler(built_fmus):
    """Sampled at uneven intervals, the STW integral is forward Euler with the actual intervals."""
    from iwip_fmu.model.controller import controller_update, sign

    g = PRESETS["paper-torque"]
    cfg = ControllerConfig(g, DEFAULT, False, 0.0)
    rng = random.Random(3)
    steps = [rng.uniform(2e-4, 6e-3) for _ in range(200)]
    with opened(built_fmus["STWController"], "c") as s:
        y = (0.05, -0.1, 3.0)
        s.initialize(theta1=y[0], dtheta1=y[1], dtheta2=y[2])
        w, t = 0.0, 0.0
        _, _, sigma, _ = controller_update(w, y, (0.0, 0.0), cfg, 0.0)
        for k, dt in enumerate(steps):
            y = (0.05 * math.cos(t), -0.1 * math.sin(3 * t), 3.0 + t)
            s.set(theta1=y[0], dtheta1=y[1], dtheta2=y[2])
            s.do_step(t, dt)
            w = w - dt * g.k2 * sign(sigma)
            _, tau, sigma, th1d = controller_update(w, y, (0.0, 0.0), cfg, 0.0)
            assert s.get("tau", "sigma", "theta1d") == [tau, sigma, th1d], k
            t += dt


# --- the FMI 2.0 state machine: call x state --------------------------------------------------

#: one fixed parameter, one output, one input (Real) of each FMU
ROLES = {
    "IWIPPlant": ("m", "theta1", "tau"),
    "STWController": ("k1", "tau", "theta1"),
    "DisturbanceObserver": ("phi", "d1_hat", "theta1"),
    "HardwareGateway": ("m", "theta1", "tau"),
}


def _initialized(s, name):
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    s.fmu.exitInitializationMode()
    s.state = "initialized"


def _misuse_cases(name):
    param, out, inp = ROLES[name]
    return {
        "set fixed parameter after exitInitializationMode": (
            "step",
            lambda s: s.fmu.setReal([s.vr[param]], [1.0]),
            f"fmi2SetReal: parameter '{param}' is fixed; it can be set only before fmi2ExitInitializationMode",
        ),
        "set an output (initialization mode)": (
            "init",
            lambda s: s.fmu.setReal([s.vr[out]], [1.0]),
            f"fmi2SetReal: variable '{out}' is an output; outputs cannot be set",
        ),
        "set an output (step mode)": (
            "step",
            lambda s: s.fmu.setReal([s.vr[out]], [1.0]),
            f"fmi2SetReal: variable '{out}' is an output; outputs cannot be set",
        ),
        "getReal of an unknown value reference": (
            "step",
            lambda s: s.fmu.getReal([10_000]),
            "fmi2GetReal: unknown value reference 10000",
        ),
        "setReal of an unknown value reference": (
            "init",
            lambda s: s.fmu.setReal([10_000], [0.0]),
            "fmi2SetReal: unknown value reference 10000",
        ),
        "getInteger of a Real": (
            "step",
            lambda s: s.fmu.getInteger([s.vr[inp]]),
            f"fmi2GetInteger: variable '{inp}' (value reference {{vr}}) is Real, not Integer",
        ),
        "setBoolean of a Real": (
            "init",
            lambda s: s.fmu.setBoolean([s.vr[param]], [True]),
            f"fmi2SetBoolean: variable '{param}' (value reference {{vr}}) is Real, not Boolean",
        ),
        "doStep before initialization": (
            "instantiated",
            lambda s: s.fmu.doStep(0.0, 1e-3),
            "fmi2DoStep at t=0.0 s in instantiated (allowed only between fmi2ExitInitializationMode and fmi2Terminate)",
        ),
        "doStep in initialization mode": (
            "init",
            lambda s: s.fmu.doStep(0.0, 1e-3),
            "fmi2DoStep at t=0.0 s in initialization mode (allowed only between fmi2ExitInitializationMode and "
            "fmi2Terminate)",
        ),
        "doStep with a zero step": (
            "step",
            lambda s: s.fmu.doStep(0.0, 0.0),
            "fmi2DoStep: communicationStepSize must be finite and > 0, got 0.0 at t=0.0 s",
        ),
        "doStep with a negative step": (
            "step",
            lambda s: s.fmu.doStep(0.0, -1e-3),
            "fmi2DoStep: communicationStepSize must be finite and > 0, got -0.001 at t=0.0 s",
        ),
        "doStep with a NaN step": (
            "step",
            lambda s: s.fmu.doStep(0.0, float("nan")),
            "fmi2DoStep: communicationStepSize must be finite and > 0, got nan at t=0.0 s",
        ),
        "doStep with an infinite step": (
            "step",
            lambda s: s.fmu.doStep(0.0, float("inf")),
            "fmi2DoStep: communicationStepSize must be finite and > 0, got inf at t=0.0 s",
        ),
        "doStep at a wrong currentCommunicationPoint": (
            "step",
            lambda s: s.fmu.doStep(0.5, 1e-3),
            "fmi2DoStep: currentCommunicationPoint 0.5 s differs from the FMU's time 0.0 s (the end of the last step)",
        ),
        "doStep after terminate": (
            "terminated",
            lambda s: s.fmu.doStep(0.0, 1e-3),
            "fmi2DoStep at t=0.0 s in terminated (allowed only between fmi2ExitInitializationMode and fmi2Terminate)",
        ),
        "set an input after terminate": (
            "terminated",
            lambda s: s.fmu.setReal([s.vr[inp]], [0.0]),
            f"fmi2SetReal: variable '{inp}' cannot be set after fmi2Terminate",
        ),
        "exitInitializationMode twice": (
            "step",
            lambda s: s.fmu.exitInitializationMode(),
            "fmi2ExitInitializationMode in step mode (allowed only in initialization mode)",
        ),
        "non-finite input at doStep": (
            "step",
            lambda s: (s.fmu.setReal([s.vr[inp]], [float("nan")]), s.fmu.doStep(0.0, 1e-3)),
            f"fmi2DoStep: input '{inp}' must be finite, got nan at t=0.0 s",
        ),
    }


#: every case for the loop FMUs; for the gateway those before a bench session (after the
#: handshake it refuses the same way: the checks are the adapter's, tests/test_gateway_master.py)
CASES = [
    (name, case)
    for name in ("IWIPPlant", "STWController", "DisturbanceObserver", "HardwareGateway")
    for case, (state, _, _) in _misuse_cases(name).items()
    if name != "HardwareGateway" or state in ("instantiated", "init")
]


@pytest.mark.parametrize("name, case", CASES)
def test_misuse_answers_fmi2error_naming_call_and_variable(built_fmus, name, case):
    state, call, text = _misuse_cases(name)[case]
    s = open_slave(built_fmus[name], "m")
    try:
        text = text.replace(
            "{vr}", str(s.vr[ROLES[name][2] if "Integer" in text else ROLES[name][0]])
        )
        if state != "instantiated":
            s.fmu.setupExperiment(startTime=0.0)
            s.fmu.enterInitializationMode()
        if state in ("step", "terminated"):
            s.fmu.exitInitializationMode()
        if state == "terminated":
            s.fmu.terminate()
        before = s.fmu.getReal([s.vr[ROLES[name][1]]])
        with pytest.raises(FMICallException) as exc:
            call(s)
        assert exc.value.status == 3, f"{case}: status {exc.value.status}, not fmi2Error"
        assert s.errors()[-1] == f"{name} 'm': {text}", s.errors()
        # still usable for getters, reset and free
        assert s.fmu.getReal([s.vr[ROLES[name][1]]]) == before
        s.fmu.reset()
        s.state = "instantiated"
        if name != "HardwareGateway":
            s.initialize()
            s.do_step(0.0, 1e-3)
            assert s.errors()[-1] == f"{name} 'm': {text}"  # no new error
    finally:
        close_slave(s)


def test_misuse_matrix_has_no_silent_ok(built_fmus):
    """Every case of the matrix is refused (counted), for every loop FMU."""
    n = sum(1 for name, _ in CASES if name in LOOP)
    assert n == 3 * len(_misuse_cases("IWIPPlant")) >= 3 * 18


@pytest.mark.parametrize("name", LOOP)
def test_allowed_calls_stay_ok(built_fmus, name):
    """The legal side of the matrix: parameters before exit, inputs in every mode, getters anywhere."""
    param, out, inp = ROLES[name]
    with opened(built_fmus[name], "ok") as s:
        s.fmu.setReal([s.vr[inp]], [0.01])  # instantiated
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.setReal([s.vr[param]], [s.fmu.getReal([s.vr[param]])[0]])
        s.fmu.enterInitializationMode()
        s.fmu.setReal([s.vr[param]], [s.fmu.getReal([s.vr[param]])[0]])
        s.fmu.getReal([s.vr[out]])
        s.fmu.exitInitializationMode()
        s.state = "initialized"
        for k in range(3):
            s.fmu.setReal([s.vr[inp]], [0.01 * k])
            s.fmu.doStep(k * 1e-3, 1e-3)
        s.fmu.doStep(3e-3 + 1e-12, 2e-3)  # within the tolerance of the FMU's time
        assert s.errors() == []


@pytest.mark.parametrize("name", LOOP)
def test_reset_gives_a_fresh_instance_run(built_fmus, name):
    inputs = {
        "IWIPPlant": {"tau": 0.02},
        "STWController": {"theta1": 0.03, "dtheta1": 0.1},
        "DisturbanceObserver": {"theta1": 0.03, "dtheta1": 0.1, "tau": 0.02},
    }[name]
    params = {
        "IWIPPlant": {"theta1_0": 0.04, "max_step": 5e-4},
        "STWController": {"k1": 1.5},
        "DisturbanceObserver": {"phi": 8.0},
    }[name]
    outs = [
        v.name
        for v in read_model_description(str(built_fmus[name])).modelVariables
        if v.causality == "output"
    ]

    def run(s):
        s.initialize(**params)
        rows = []
        for k in range(50):
            s.set(**{n: v * (1 + 0.01 * k) for n, v in inputs.items()})
            s.do_step(k * 2e-3, 2e-3)
            rows.append(s.get(*outs))
        return rows

    with opened(built_fmus[name], "r") as s:
        first = run(s)
        s.fmu.terminate()
        s.fmu.reset()
        s.state = "instantiated"
        assert s.get(*outs) != first[-1] or all(v == 0.0 for v in first[-1])
        second = run(s)
    with opened(built_fmus[name], "fresh") as s:
        fresh = run(s)
    assert first == second == fresh


CONTAINER = r"""
import sys, fmpy
from fmpy.validation import validate_fmu
from iwip_fmu.orchestration.studies.interop.container import build_closed_loop
p = build_closed_loop(sys.argv[1], sys.argv[2])
problems = validate_fmu(str(p))
assert problems == [], problems
r = fmpy.simulate_fmu(str(p))
assert len(r) > 100 and r["time"][-1] > 29.9, (len(r), r["time"][-1])
print("ok")
"""


def test_closed_loop_container_validates_and_simulates_with_no_options(
    built_fmus, fmu_dir, tmp_path
):
    """The container carries the components' units (UnitDefinitions) and its InitialUnknowns."""
    r = subprocess.run(
        [sys.executable, "-c", CONTAINER, str(fmu_dir), str(tmp_path / "IWIPClosedLoop.fmu")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), (
        r.stdout[-2000:] + r.stderr[-2000:]
    )


GATEWAY_SESSION_CASES = [
    case
    for case, (state, _, _) in _misuse_cases("HardwareGateway").items()
    if state in ("step", "terminated")
]


@pytest.mark.network
def test_gateway_misuse_in_a_bench_session_answers_fmi2error(built_fmus, tmp_path):
    """The gateway's step-mode and terminated cases of the matrix, against a virtual bench on 127.0.0.1."""
    from iwip_fmu.gateway import protocol as P
    from iwip_fmu.gateway.benchproc import BenchProcess

    key = P.write_key(tmp_path / "bench.key")
    cases = _misuse_cases("HardwareGateway")
    with BenchProcess(key) as bench:
        for case in GATEWAY_SESSION_CASES:
            state, call, text = cases[case]
            s = open_slave(built_fmus["HardwareGateway"], "m")
            try:
                text = text.replace("{vr}", str(s.vr["tau" if "Integer" in text else "m"]))
                s.fmu.setupExperiment(startTime=0.0)
                s.fmu.enterInitializationMode()
                s.fmu.setString([s.vr["key_file"]], [str(key)])
                s.set(port=bench.port)
                s.fmu.exitInitializationMode()
                if state == "terminated":
                    s.fmu.terminate()
                with pytest.raises(FMICallException) as exc:
                    call(s)
                assert exc.value.status == 3, case
                assert s.errors()[-1] == f"HardwareGateway 'm': {text}", (case, s.errors())
                s.get("theta1")  # getters still work
                s.fmu.reset()
            finally:
                close_slave(s)
    assert len(GATEWAY_SESSION_CASES) >= 12
