"""The three FMUs through ``fmpy.fmi2.FMU2Slave``, against the FMI-free core."""

from __future__ import annotations

import math
import subprocess
import sys
import types
import zipfile

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

from iwip_fmu.export.builder import CORE_PREFIX
from iwip_fmu.export.validate import validate_fmus
from iwip_fmu.host.fmu import close_slave, open_slave, opened
from iwip_fmu.model.controller import PRESETS, ControllerConfig, STWController, STWGains
from iwip_fmu.model.observer import DisturbanceObserver, ObserverConfig
from iwip_fmu.model.params import DEFAULT
from iwip_fmu.model.plant import Plant, PlantConfig
from iwip_fmu.model.variables import SPECS

pytestmark = pytest.mark.fmu

NAMES = ("IWIPPlant", "STWController", "DisturbanceObserver")
Y = ("theta1", "dtheta1", "theta2", "dtheta2")
H = 1e-3


def tau_sequence(n: int = 2000, h: float = H):
    """Prescribed torque and disturbance inputs: a sinusoid plus a d1 pulse and a d2 step."""
    for k in range(n):
        t = k * h
        yield (
            0.02 * math.sin(2 * math.pi * 1.5 * t),
            (0.05 if 0.5 <= t < 0.6 else 0.0),
            (0.01 if t >= 1.2 else 0.0),
        )


# --- structure ------------------------------------------------------------------------


def test_validation_gives_zero_problems(built_fmus, fmu_dir):
    results = validate_fmus(fmu_dir)
    for name in NAMES:
        assert results[f"{name}.fmu"] == [], name


@pytest.mark.parametrize("name", NAMES)
def test_model_structure(built_fmus, name):
    md = read_model_description(str(built_fmus[name]))
    assert md.coSimulation.modelIdentifier == name
    assert md.coSimulation.needsExecutionTool is False
    deps = {o: sorted(d) for o, d in SPECS[name].output_dependencies.items()}
    outs = {u.variable.name: sorted(v.name for v in u.dependencies) for u in md.outputs}
    assert outs == deps
    # the loop's dependency graph stays acyclic: the observer's outputs do not depend on its tau input,
    # the plant's on no input
    assert "tau" not in deps.get("d1_hat", ()) and all(d == [] for o, d in deps.items() if o in Y)
    assert {u.variable.name for u in md.initialUnknowns} == set(deps)
    for v in md.modelVariables:
        assert v.description and not v.description.startswith("["), (
            f"{name}.{v.name}: bracket prefix left"
        )
        if v.type == "Real":
            assert v.unit, f"{name}.{v.name} has no unit"
    with zipfile.ZipFile(built_fmus[name]) as z:
        raw = z.read("modelDescription.xml").decode()
    assert 'needsExecutionTool="false"' in raw


def test_initial_unknown_dependencies(built_fmus):
    md = read_model_description(str(built_fmus["DisturbanceObserver"]))
    assert all(u.dependencies == [] for u in md.initialUnknowns)
    md = read_model_description(str(built_fmus["IWIPPlant"]))
    for u in md.initialUnknowns:
        if u.variable.name not in Y:
            continue
        names = {v.name for v in u.dependencies}
        assert {"theta1_0", "dtheta1_0", "theta2_0", "dtheta2_0"} <= names
        assert not names & {"tau", "d1", "d2"}


def test_zip_bundles_vendored_core(built_fmus):
    seen = set()
    for name in NAMES:
        with zipfile.ZipFile(built_fmus[name]) as z:
            files = z.namelist()
            module = z.read("resources/slavemodule.txt").decode().strip()
            script = z.read(f"resources/{module}.py").decode()
        assert f"binaries/linux64/{name}.so" in files
        cores = {f.split("/")[1] for f in files if f.startswith(f"resources/{CORE_PREFIX}")}
        assert len(cores) == 1
        (core,) = cores
        assert (
            f"resources/{core}/model/plant.py" in files
            and f"resources/{core}/slave/fmi2.py" in files
        )
        assert f"resources/{core}/gateway/protocol.py" in files  # the gateway FMU imports it
        vendored = {f.split("/", 2)[2] for f in files if f.startswith(f"resources/{core}/")}
        # the allowlist only: no CLI, build, host (fmpy), reference loop, bench or native sources
        assert not any(
            v.startswith(("build/", "host/", "native/", "orchestration/")) for v in vendored
        ), vendored
        assert not {"gateway/bench.py", "gateway/benchproc.py", "model/reference.py"} & vendored
        assert (
            f"binaries/linux64/{name}_pythonfmu.so" in files
        )  # the native loader took the binary's name
        assert f'CORE = "{core}"' in script
        assert module != module.split("_")[0] and module.rsplit("_", 1)[1].isalnum()
        assert not any("__pycache__" in f for f in files)
        seen.add(core)
    assert len(seen) == len(NAMES)  # one vendored core name per FMU


# --- numerics against the core ----------------------------------------------------------


def test_plant_reproduces_core(built_fmus):
    opts = dict(substeps=2, b_visc=1e-4, tau_coulomb=2e-4, tau_max=0.5)
    x0 = (0.05, -0.1, 0.3, 2.0)
    core = Plant(PlantConfig(**opts), x0)
    with opened(built_fmus["IWIPPlant"], "plant") as s:
        s.initialize(**opts, theta1_0=x0[0], dtheta1_0=x0[1], theta2_0=x0[2], dtheta2_0=x0[3])
        assert s.get(*Y) == list(core.measurement())
        err = 0.0
        for k, (tau, d1, d2) in enumerate(tau_sequence()):
            s.set(tau=tau, d1=d1, d2=d2)
            s.do_step(k * H, H)
            y = core.step(tau, d1, d2, H)
            err = max(err, max(abs(a - b) for a, b in zip(s.get(*Y), y)))
        assert err <= 1e-12
        assert abs(core.x[0]) > 1e-3  # the run went somewhere


def test_plant_sensor_options_reproduce_core(built_fmus):
    opts = dict(encoder_cpr=4096, noise_std=1e-3, seed=7, delay_steps=3)
    core = Plant(PlantConfig(**opts), (0.02, 0.0, 0.0, 0.0))
    with opened(built_fmus["IWIPPlant"], "plant") as s:
        s.initialize(**opts, theta1_0=0.02)
        assert s.get(*Y) == list(core.measurement())
        for k, (tau, d1, d2) in enumerate(tau_sequence(300)):
            s.set(tau=tau, d1=d1, d2=d2)
            s.do_step(k * H, H)
            assert s.get(*Y) == list(core.step(tau, d1, d2, H))


def _inputs(n: int):
    for k in range(n):
        t = k * H
        yield (
            0.05 * math.cos(3 * t),
            -0.1 * math.sin(5 * t),
            20 * math.sin(t),
            0.01 * math.sin(7 * t),
            -0.002 * t,
        )


@pytest.mark.parametrize(
    "preset, use_observer, tau_max",
    [("paper-torque", False, 0.0), ("paper-torque", True, 0.0), ("levant-acceleration", True, 0.3)],
)
def test_controller_reproduces_core(built_fmus, preset, use_observer, tau_max):
    g = PRESETS[preset]
    core = STWController(ControllerConfig(g, DEFAULT, use_observer, tau_max))
    names = ("theta1", "dtheta1", "dtheta2", "d1_hat", "d2_hat")
    seq = list(_inputs(500))
    with opened(built_fmus["STWController"], "ctrl") as s:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set(
            k1=g.k1,
            k2=g.k2,
            alpha1=g.alpha1,
            reading=("torque", "acceleration").index(g.reading),
            use_observer=use_observer,
            tau_max=tau_max,
            h=H,
            **dict(zip(names, seq[0])),
        )
        s.fmu.exitInitializationMode()
        s.state = "initialized"
        tau0 = core.step(*seq[0], H)
        assert s.get("tau", "sigma", "theta1d") == [tau0, core.sigma, core.theta1d]
        for k, u in enumerate(seq[1:]):
            s.set(**dict(zip(names, u)))
            s.do_step(k * H, H)
            tau = core.step(*u, H)
            assert s.get("tau", "sigma", "theta1d") == [tau, core.sigma, core.theta1d]


def test_controller_defaults_are_paper_torque(built_fmus):
    md = read_model_description(str(built_fmus["STWController"]))
    start = {v.name: v.start for v in md.modelVariables}
    g = PRESETS["paper-torque"]
    assert (float(start["k1"]), float(start["k2"]), float(start["alpha1"])) == (
        g.k1,
        g.k2,
        g.alpha1,
    )
    assert int(start["reading"]) == 0 and start["use_observer"] in ("false", False)
    assert float(start["h"]) == 1e-3


@pytest.mark.parametrize("tau_lag", [0, 1])
def test_observer_reproduces_core(built_fmus, tau_lag):
    core = DisturbanceObserver(ObserverConfig(phi=7.0, tau_lag=tau_lag))
    seq = [(a, b, c, d) for a, b, c, d, _ in _inputs(400)]
    names = ("theta1", "dtheta1", "dtheta2", "tau")
    with opened(built_fmus["DisturbanceObserver"], "obs") as s:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set(phi=7.0, tau_lag=tau_lag, **dict(zip(names, seq[0])))
        s.fmu.exitInitializationMode()
        s.state = "initialized"
        core.reset(
            seq[0][1], seq[0][2]
        )  # the torque before the start is 0 (the tau input is not read)
        assert s.get("d1_hat", "d2_hat") == [0.0, 0.0]
        for k, u in enumerate(seq[1:]):
            s.set(**dict(zip(names, u)))
            s.do_step(k * H, H)
            assert s.get("d1_hat", "d2_hat") == list(core.step(*u, H))


def test_model_parameter_copies_are_independent(built_fmus):
    """The controller's own model copy (mismatch studies) changes its output."""
    u = (0.05, 0.0, 0.0, 0.0, 0.0)
    out = []
    for i2 in (DEFAULT.i2, 2 * DEFAULT.i2):
        with opened(built_fmus["STWController"], "ctrl") as s:
            s.initialize(
                i2=i2, **dict(zip(("theta1", "dtheta1", "dtheta2", "d1_hat", "d2_hat"), u))
            )
            out.append(s.get("tau")[0])
    core = STWController(ControllerConfig(STWGains(), DEFAULT.with_(i2=2 * DEFAULT.i2)))
    assert out[0] != out[1] and out[1] == core.step(*u, H)


# --- bad input ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, param, value, text",
    [
        ("IWIPPlant", "i2", -1.0, "parameter 'i2' must be finite and > 0, got -1.0"),
        ("IWIPPlant", "m", float("nan"), "parameter 'm' must be finite and > 0, got nan"),
        ("IWIPPlant", "L", float("inf"), "parameter 'L' must be finite and > 0, got inf"),
        ("IWIPPlant", "substeps", 0, "parameter 'substeps' must be an integer >= 1, got 0"),
        (
            "IWIPPlant",
            "max_step",
            1e-9,
            "parameter 'max_step' must be 0 (no limit) or in [1e-06, 1] s, got 1e-09",
        ),
        ("IWIPPlant", "tau_max", -0.5, "parameter 'tau_max' must be finite and >= 0, got -0.5"),
        ("IWIPPlant", "theta1_0", float("nan"), "parameter 'theta1_0' must be finite, got nan"),
        ("IWIPPlant", "encoder_cpr", -4, "parameter 'encoder_cpr' must be an integer >= 0, got -4"),
        ("STWController", "i1", 0.0, "parameter 'i1' must be finite and > 0, got 0.0"),
        ("STWController", "k1", float("inf"), "parameter 'k1' must be finite and > 0, got inf"),
        ("STWController", "tau_max", -1.0, "parameter 'tau_max' must be finite and >= 0, got -1.0"),
        ("STWController", "h", 0.0, "parameter 'h' must be finite and > 0, got 0.0"),
        (
            "STWController",
            "reading",
            2,
            "parameter 'reading' must be 0 (torque) or 1 (acceleration), got 2",
        ),
        ("DisturbanceObserver", "phi", -5.0, "parameter 'phi' must be finite and > 0, got -5.0"),
        (
            "DisturbanceObserver",
            "g",
            float("nan"),
            "parameter 'g' must be finite and >= 0, got nan",
        ),
        ("DisturbanceObserver", "tau_lag", 2, "parameter 'tau_lag' must be 0 or 1, got 2"),
    ],
)
def test_bad_parameter_fails_initialisation(built_fmus, name, param, value, text):
    s = open_slave(built_fmus[name], "bad")
    try:
        with pytest.raises(FMICallException) as exc:
            s.initialize(**{param: value})
        assert exc.value.function == "fmi2ExitInitializationMode"
        assert exc.value.status == 3  # fmi2Error (the native loader, see iwip_fmu.slave.fmi2)
        assert (
            3,
            "logStatusError",
            f"{name} 'bad': fmi2ExitInitializationMode: {text}",
        ) in s.messages
        assert s.state == "failed"
    finally:
        close_slave(s)


@pytest.mark.parametrize(
    "name, inputs, bad, text",
    [
        (
            "IWIPPlant",
            {"tau": 0.0, "d1": 0.0, "d2": 0.0},
            {"d1": float("nan")},
            "input 'd1' must be finite, got nan",
        ),
        (
            "IWIPPlant",
            {"tau": 0.0, "d1": 0.0, "d2": 0.0},
            {"tau": float("inf")},
            "input 'tau' must be finite, got inf",
        ),
        (
            "STWController",
            {"theta1": 0.01},
            {"d2_hat": float("-inf")},
            "input 'd2_hat' must be finite, got -inf",
        ),
        (
            "DisturbanceObserver",
            {"theta1": 0.01},
            {"dtheta1": float("nan")},
            "input 'dtheta1' must be finite, got nan",
        ),
    ],
)
def test_non_finite_input_fails_step(built_fmus, name, inputs, bad, text):
    s = open_slave(built_fmus[name], "x")
    try:
        s.initialize(**inputs)
        for k in range(5):
            s.do_step(k * H, H)
        s.set(**bad)
        with pytest.raises(FMICallException) as exc:
            s.do_step(5 * H, H)
        assert exc.value.function == "fmi2DoStep" and exc.value.status == 3
        assert (
            3,
            "logStatusError",
            f"{name} 'x': fmi2DoStep: {text} at t={5 * H!r} s",
        ) in s.messages
    finally:
        close_slave(s)


def test_non_finite_input_at_initialisation(built_fmus):
    with opened(built_fmus["STWController"], "c") as s:
        with pytest.raises(FMICallException):
            s.initialize(theta1=float("nan"))
        assert any(
            "fmi2ExitInitializationMode: input 'theta1' must be finite, got nan at t=0.0 s" in m
            for m in s.errors()
        )


def test_message_reaches_plain_fmpy_logger(built_fmus):
    """Without the helpers: FMU2Slave + instantiate(loggingOn=True) + a ctypes logger callback."""
    path = str(built_fmus["IWIPPlant"])
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    got = []
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(
        lambda c, inst, status, cat, msg: got.append((status, cat, msg))
    )
    cb.allocateMemory, cb.freeMemory = defaultCallbacks.allocateMemory, defaultCallbacks.freeMemory
    fmu = FMU2Slave(
        guid=md.guid, unzipDirectory=extract(path), modelIdentifier="IWIPPlant", instanceName="raw"
    )
    fmu.instantiate(callbacks=cb, loggingOn=True)
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([vr["i2"]], [-1.0])
        with pytest.raises(
            FMICallException, match=r"fmi2ExitInitializationMode failed with status 3 \(error\)"
        ):
            fmu.exitInitializationMode()
    finally:
        fmu.freeInstance()
    assert (
        3,
        b"logStatusError",
        b"IWIPPlant 'raw': fmi2ExitInitializationMode: parameter 'i2' must be finite and > 0, got -1.0",
    ) in got


def test_error_state_refuses_further_calls_until_reset(built_fmus):
    """After fmi2Error only getters, fmi2Reset and fmi2FreeInstance; doStep says why it is refused."""
    s = open_slave(built_fmus["IWIPPlant"], "e")
    try:
        with pytest.raises(FMICallException) as exc:
            s.initialize(substeps=0)
        assert exc.value.status == 3
        first = "IWIPPlant 'e': fmi2ExitInitializationMode: parameter 'substeps' must be an integer >= 1, got 0"
        for call in (
            lambda: s.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=H),
            lambda: s.fmu.setReal([s.vr["tau"]], [0.1]),
            lambda: s.fmu.terminate(),
        ):
            with pytest.raises(FMICallException) as exc:
                call()
            assert exc.value.status == 3
        assert s.messages[-1] == (
            3,
            "logStatusError",
            f"fmi2Terminate: instance is in error state after: {first}",
        )
        assert (
            3,
            "logStatusError",
            f"fmi2DoStep: instance is in error state after: {first}",
        ) in s.messages
        assert s.fmu.getReal([s.vr["theta1"]]) == [0.0]  # getters still work
        s.fmu.reset()  # a fresh Python instance, out of the error state
        s.state = "instantiated"
        s.initialize(theta1_0=0.05)
        s.do_step(0.0, H)
        assert s.get("theta1")[0] > 0.05
    finally:
        close_slave(s)


def _adapter_class(fmu_path, name):
    """The ``AdapterSlave`` base of the FMU's slave class as imported by pythonfmu in this process."""
    with zipfile.ZipFile(fmu_path) as z:
        module = z.read("resources/slavemodule.txt").decode().strip()
    mro = getattr(sys.modules[module], name).__mro__
    return next(c for c in mro if c.__name__ == "AdapterSlave")


def test_unexpected_exception_stays_fatal(built_fmus, monkeypatch):
    """A Python exception that is not a reported error (here a slave method made to raise) is
    fmi2Fatal, and after it nothing reaches pythonfmu any more."""
    s = open_slave(built_fmus["IWIPPlant"], "f")
    try:
        s.initialize()

        def boom(self, *args):
            raise ZeroDivisionError("unexpected")

        monkeypatch.setattr(_adapter_class(built_fmus["IWIPPlant"], "IWIPPlant"), "get_real", boom)
        with pytest.raises(FMICallException) as exc:
            s.fmu.getReal([s.vr["theta2"]])
        monkeypatch.undo()
        assert exc.value.status == 4
        assert any(st == 4 and "Fatal py exception encountered" in m for st, _, m in s.messages)
        with pytest.raises(FMICallException) as exc:  # nothing reaches pythonfmu any more
            s.fmu.getReal([s.vr["theta1"]])
        assert exc.value.status == 4
    finally:
        close_slave(s)  # does not free the dead instance a second time


def test_garbage_fmu_state_is_an_error(built_fmus):
    """A garbage buffer in fmi2DeSerializeFMUstate is fmi2Error, and the instance stays usable
    (the call does not change it: the loader's PURE kind)."""
    s = open_slave(built_fmus["IWIPPlant"], "g")
    try:
        s.initialize()
        with pytest.raises(FMICallException) as exc:
            s.fmu.deSerializeFMUstate(b"not a state")
        assert exc.value.status == 3
        s.do_step(0.0, H)  # not in the error state
    finally:
        close_slave(s)


def test_errors_are_logged_without_logging_on(built_fmus):
    """loggingOn = false: the error message still reaches the host; info messages do not."""
    s = open_slave(built_fmus["STWController"], "q", logging_on=False)
    try:
        with pytest.raises(FMICallException) as exc:
            s.initialize(k2=-1.0)
        assert exc.value.status == 3
        assert s.messages == [
            (
                3,
                "logStatusError",
                "STWController 'q': fmi2ExitInitializationMode: parameter 'k2' must be finite and > 0, got -1.0",
            )
        ]
    finally:
        close_slave(s)


def test_percent_in_a_message_arrives_verbatim(built_fmus):
    """The FMI logger's message is a printf format: '%' in a slave message is neither lost nor expanded."""
    s = open_slave(built_fmus["IWIPPlant"], "100%s %d")
    try:
        with pytest.raises(FMICallException):
            s.initialize(i1=float("nan"))
        assert (
            3,
            "logStatusError",
            "IWIPPlant '100%s %d': fmi2ExitInitializationMode: parameter 'i1' must be finite and > 0, got nan",
        ) in s.messages
    finally:
        close_slave(s)


@pytest.mark.parametrize("name", ["IWIPPlant", "DisturbanceObserver", "STWController"])
def test_jitter_snaps_to_h_and_another_step_is_taken_as_given(built_fmus, name):
    """libcosim's 1 ms steps as integer-ns differences: the same outputs as 1 ms exactly; a step
    off by 1e-3 relative is not snapped (it gives other outputs), and no step is refused."""
    inputs = {
        "IWIPPlant": {"tau": 0.3},
        "DisturbanceObserver": {"theta1": 0.05, "dtheta1": 0.1, "tau": 0.3},
        "STWController": {"theta1": 0.05, "dtheta1": 0.1},
    }[name]
    params = {"IWIPPlant": {"theta1_0": 0.05}}.get(name, {})
    outs = []
    for h in (H, 0.0009999999999994458, 0.001000000000000334, 1.001e-3):
        with opened(built_fmus[name], "j") as s:
            s.initialize(h=H, **params)
            s.set(**inputs)
            s.do_step(0.0, h)
            s.set(**{k: 2 * v for k, v in inputs.items()})
            s.do_step(h, h)
            outs.append(
                s.get(
                    *[v.name for v in s.model_description.modelVariables if v.causality == "output"]
                )
            )
            assert not s.errors()
    assert outs[0] == outs[1] == outs[2]
    assert outs[3] != outs[0]


def test_plant_outputs_in_initialization_mode(built_fmus):
    """Read before fmi2ExitInitializationMode, the outputs are the initial measurement (encoder, delay, noise)."""
    opts = dict(encoder_cpr=4096, noise_std=1e-3, seed=7, delay_steps=3)
    x0 = dict(theta1_0=0.0123, dtheta1_0=-0.2, theta2_0=1.0, dtheta2_0=3.0)
    core = Plant(PlantConfig(**opts), tuple(x0.values()))
    with opened(built_fmus["IWIPPlant"], "p") as s:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        assert s.get(*Y) == [0.0, 0.0, 0.0, 0.0]
        s.set(**opts, **x0)
        assert s.get(*Y) == list(core.measurement())
        s.fmu.exitInitializationMode()
        s.state = "initialized"
        assert s.get(*Y) == list(core.measurement())
        s.do_step(0.0, H)
        assert s.get(*Y) == list(core.step(0.0, 0.0, 0.0, H))


def test_controller_and_observer_outputs_in_initialization_mode(built_fmus):
    """The controller gives the provisional first sample without advancing; the observer 0."""
    g = PRESETS["paper-torque"]
    u = dict(theta1=0.05, dtheta1=0.01, dtheta2=0.3, d1_hat=0.001, d2_hat=-0.002)
    core = STWController(ControllerConfig(g, DEFAULT, True, 0.0))
    with opened(built_fmus["STWController"], "c") as s:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set(use_observer=True, **u)
        tau0 = core.step(*u.values(), H)
        for _ in range(3):  # reading does not advance the integral
            assert s.get("tau", "sigma", "theta1d") == [tau0, core.sigma, core.theta1d]
        s.fmu.exitInitializationMode()
        s.state = "initialized"
        assert s.get("tau", "sigma", "theta1d") == [tau0, core.sigma, core.theta1d]
        s.do_step(0.0, H)
        assert s.get("tau")[0] == core.step(*u.values(), H)
    with opened(built_fmus["DisturbanceObserver"], "o") as s:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set(theta1=0.05, dtheta1=0.1, tau=0.4)
        assert s.get("d1_hat", "d2_hat") == [0.0, 0.0]


# --- isolation and teardown -----------------------------------------------------------


def _plant_run(path, n=200):
    with opened(path, "iso") as s:
        s.initialize(theta1_0=0.05)
        out = []
        for k, (tau, d1, d2) in enumerate(tau_sequence(n)):
            s.set(tau=tau, d1=d1, d2=d2)
            s.do_step(k * H, H)
            out.append(tuple(s.get(*Y)))
    return out


def test_fmu_ignores_a_different_host_iwip_fmu(built_fmus, monkeypatch):
    ref = _plant_run(built_fmus["IWIPPlant"])
    fake = types.ModuleType("iwip_fmu")
    fake.__path__ = []
    fake_plant = types.ModuleType("iwip_fmu.model.plant")

    class Plant:  # would give zeros
        def __init__(self, *a, **k):
            raise AssertionError("the FMU used the host's iwip_fmu")

    fake_plant.Plant = Plant
    for name, mod in (
        ("iwip_fmu", fake),
        ("iwip_fmu.model.plant", fake_plant),
        ("iwip_fmu.model.params", fake),
        ("iwip_fmu.slave.fmi2", fake),
    ):
        monkeypatch.setitem(sys.modules, name, mod)
    assert _plant_run(built_fmus["IWIPPlant"]) == ref
    assert not any(m.startswith(CORE_PREFIX) for m in sys.modules if sys.modules[m] is fake)


def test_no_build_leftovers_in_host(built_fmus):
    with zipfile.ZipFile(built_fmus["IWIPPlant"]) as z:
        module = z.read("resources/slavemodule.txt").decode().strip()
    # the builder imported the slave module; build_fmus removed it so FMUs import their own copy
    mod = sys.modules.get(module)
    assert mod is None or "/resources/" in (mod.__file__ or "")
    assert not any("iwip_fmu_build_" in p for p in sys.path)


def test_many_instantiate_free_cycles(built_fmus):
    n_path = len(sys.path)
    for i in range(50):
        for name in NAMES:
            with opened(built_fmus[name], f"{name}{i}") as s:
                s.initialize()
                s.do_step(0.0, H)
    for i in range(10):  # failed instances are freed safely too
        s = open_slave(built_fmus["IWIPPlant"], f"bad{i}")
        with pytest.raises(FMICallException):
            s.initialize(substeps=0)
        close_slave(s)
    assert len(sys.path) == n_path


def test_freeing_one_instance_keeps_another_instances_path(built_fmus):
    """Freeing an instance takes only its own ``sys.path`` entry: another live instance of the same
    unzip folder keeps its entry, also one opened outside the counted host API (raw fmpy, as a
    third-party host in the same process does). Failed on a fresh clone: 90 == 92 after the cycles."""
    from iwip_fmu.host.fmu import shared_unzip_dir

    path = built_fmus["IWIPPlant"]
    unzip = shared_unzip_dir(path)
    md = read_model_description(str(path))
    raw = FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzip,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="raw",
    )
    raw.instantiate()
    try:
        res = [p for p in sys.path if "resources" in p and p.startswith(str(unzip))]
        assert len(res) >= 1
        n_path = len(sys.path)
        for i in range(3):
            with opened(path, f"counted{i}") as s:
                s.initialize()
        assert len(sys.path) == n_path
        assert [p for p in sys.path if "resources" in p and p.startswith(str(unzip))] == res
    finally:
        raw.freeInstance()


CYCLES = r"""
import sys
from iwip_fmu.host.fmu import opened, open_slave, close_slave
paths = sys.argv[1:]
for i in range(50):
    for p in paths:
        with opened(p, "c%d" % i) as s:
            s.initialize()
            for k in range(3):
                s.do_step(k * 1e-3, 1e-3)
import gc
for i in range(30):  # failed instances (fmi2Error)
    for p in paths:
        s = open_slave(p, "bad%d" % i)
        try:
            s.initialize(i1=-1.0)
        except Exception:
            pass
        close_slave(s)
        gc.collect()
import zipfile
def boom(self, *args):
    raise ZeroDivisionError("unexpected")
for i in range(10):  # unexpected exceptions (fmi2Fatal): a slave method made to raise
    for p in paths:
        s = open_slave(p, "fatal%d" % i)
        s.initialize()
        module = zipfile.ZipFile(p).read("resources/slavemodule.txt").decode().strip()
        name = s.fmu.modelIdentifier
        adapter = next(c for c in getattr(sys.modules[module], name).__mro__ if c.__name__ == "AdapterSlave")
        saved = adapter.get_real
        adapter.get_real = boom
        try:
            s.fmu.getReal([0])
            raise SystemExit("no fmi2Fatal")
        except SystemExit:
            raise
        except Exception as e:
            assert e.status == 4, e
        finally:
            adapter.get_real = saved
        close_slave(s)
        gc.collect()
print("ok")
"""


def test_many_cycles_and_interpreter_exit_in_subprocess(built_fmus):
    """50 cycles of each FMU, 30 failed and 10 fatal instances of each, then interpreter exit: exit code 0.

    Failed instances (fmi2Error) are freed by pythonfmu's fmi2FreeInstance as usual; without the
    atexit finalisation in ``iwip_fmu.host.fmu`` the exit reads freed memory (PythonFMU #229).
    """
    r = subprocess.run(
        [sys.executable, "-c", CYCLES, *(str(built_fmus[n]) for n in NAMES)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().endswith("ok")
    assert "corrupted" not in r.stderr and "Segmentation" not in r.stderr


ISOLATION = r"""
import sys, types, math
from iwip_fmu.host.fmu import opened
path, expected = sys.argv[1], float(sys.argv[2])
# a different `iwip_fmu` in the host, before any FMU is instantiated
for name in ("iwip_fmu", "iwip_fmu.model.plant", "iwip_fmu.model.params", "iwip_fmu.slave.fmi2", "iwip_fmu.model.controller"):
    sys.modules[name] = types.ModuleType(name)
with opened(path, "iso") as s:
    s.initialize(theta1_0=0.05)
    for k in range(200):
        s.set(tau=0.02 * math.sin(k * 1e-3))
        s.do_step(k * 1e-3, 1e-3)
    got = s.get("theta1")[0]
print(repr(got))
assert got == expected, (got, expected)
"""


def test_fmu_ignores_a_different_host_iwip_fmu_before_first_load(built_fmus):
    core = Plant(PlantConfig(), (0.05, 0.0, 0.0, 0.0))
    for k in range(200):
        y = core.step(0.02 * math.sin(k * 1e-3), 0.0, 0.0, 1e-3)
    r = subprocess.run(
        [sys.executable, "-c", ISOLATION, str(built_fmus["IWIPPlant"]), repr(y[0])],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]


def test_cli_build_and_validate(built_fmus, fmu_dir, tmp_path, capsys):
    from iwip_fmu.orchestration.cli import main

    assert main(["validate", str(fmu_dir)]) == 0
    assert "IWIPPlant.fmu: 0 problem(s)" in capsys.readouterr().out
    assert main(["build", "--out", str(tmp_path), "--only", "DisturbanceObserver"]) == 0
    assert (tmp_path / "DisturbanceObserver.fmu").is_file()
    assert f"DisturbanceObserver: {tmp_path / 'DisturbanceObserver.fmu'}" in capsys.readouterr().out


SIMULATE = r"""
import sys, fmpy
plant, ctrl, obs = sys.argv[1:4]
# fmpy.simulate_fmu extracts to a temporary folder and deletes it after freeing the instance
r1 = fmpy.simulate_fmu(plant, stop_time=0.05, output_interval=1e-3, start_values={"theta1_0": 0.05})
r2 = fmpy.simulate_fmu(ctrl, stop_time=0.05, output_interval=1e-3, start_values={"theta1": 0.05})
r3 = fmpy.simulate_fmu(obs, stop_time=0.05, output_interval=1e-3)
r4 = fmpy.simulate_fmu(plant, stop_time=0.05, output_interval=1e-3, start_values={"theta1_0": 0.05})
assert list(r1[-1]) == list(r4[-1]) and r1[-1][1] > 0.05
print("ok")
"""


def test_fmpy_simulate_fmu_one_after_another(built_fmus):
    """Each FMU still runs after another FMU's unzip folder was deleted (per-FMU core names)."""
    r = subprocess.run(
        [sys.executable, "-c", SIMULATE, *(str(built_fmus[n]) for n in NAMES)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]


def test_two_builds_with_different_cores_in_one_process(built_fmus, tmp_path, monkeypatch):
    """Each FMU runs the core it was built with, side by side in one process."""
    import shutil

    import iwip_fmu.export.builder as build

    core = tmp_path / "iwip_fmu"
    shutil.copytree(build.CORE_DIR, core, ignore=shutil.ignore_patterns("__pycache__"))
    params = core / "model" / "params.py"
    text = params.read_text()
    assert "g: float = 9.8\n" in text
    params.write_text(text.replace("g: float = 9.8\n", "g: float = 9.81\n"))
    monkeypatch.setattr(build, "CORE_DIR", core)
    other = build.build_fmus(tmp_path / "other", ["IWIPPlant"])["IWIPPlant"]
    monkeypatch.undo()

    def expected(g, n=200):
        p = Plant(PlantConfig(params=DEFAULT.with_(g=g)), (0.05, 0.0, 0.0, 0.0))
        return [p.step(tau, d1, d2, H) for tau, d1, d2 in tau_sequence(n)]

    with opened(built_fmus["IWIPPlant"], "a") as a, opened(other, "b") as b:
        a.initialize(theta1_0=0.05)
        b.initialize(theta1_0=0.05)
        ya, yb = [], []
        for k, (tau, d1, d2) in enumerate(tau_sequence(200)):
            for s, out in ((a, ya), (b, yb)):
                s.set(tau=tau, d1=d1, d2=d2)
                s.do_step(k * H, H)
                out.append(tuple(s.get(*Y)))
    assert ya == expected(9.8) and yb == expected(9.81) and ya != yb


@pytest.mark.parametrize("name", ["IWIPPlant", "STWController", "DisturbanceObserver"])
def test_start_values_equal_the_core_defaults_exactly(built_fmus, name):
    """pythonfmu writes 17 digits (9.8 -> 9.800000000000001); the build rewrites them."""
    from fmpy import read_model_description

    from iwip_fmu.model.params import DEFAULT

    starts = {v.name: v.start for v in read_model_description(str(built_fmus[name])).modelVariables}
    for p, value in DEFAULT.as_dict().items():
        assert float(starts[p]) == value and starts[p] == repr(value)


def test_fast_real_access_keeps_type_checks_and_provisional_outputs(built_fmus):
    """The adapter's cached get_real/set_real: a non-Real reference still fails; outputs in
    Initialization Mode are still the provisional ones; values after a step as before."""
    from iwip_fmu.host.fmu import close_slave, open_slave
    from iwip_fmu.model.plant import Plant, PlantConfig

    s = open_slave(built_fmus["IWIPPlant"], "fastpath")
    try:
        fmu, vr = s.fmu, s.vr
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([vr["theta1_0"]], [0.07])
        assert fmu.getReal([vr["theta1"], vr["dtheta1"]]) == [0.07, 0.0]  # provisional, before exit
        fmu.exitInitializationMode()
        assert fmu.getReal([vr["theta1"]]) == [0.07]
        fmu.setReal([vr["tau"], vr["d1"]], [0.01, 0.02])
        assert fmu.getReal([vr["d1"], vr["tau"]]) == [0.02, 0.01]
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
        expect = Plant(PlantConfig(), (0.07, 0.0, 0.0, 0.0)).step(0.01, 0.02, 0.0, 1e-3)
        assert fmu.getReal([vr["theta1"], vr["dtheta1"], vr["theta2"], vr["dtheta2"]]) == list(
            expect
        )
        with pytest.raises(Exception):  # noqa: B017
            fmu.getReal([vr["substeps"]])  # an Integer
    finally:
        close_slave(s)
