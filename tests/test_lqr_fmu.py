"""The LQR baseline (issue 27): a plain-C controller FMU, FMI 2.0 and 3.0, built from source.

Gains derived and documented, modelDescription valid (fmpy, fmutool, the probes), every FMI 2.0
misuse of the call x state matrix answers fmi2Error with a logged message naming the call and the
variable, ASan/UBSan clean over a run, the law and its tau_max clamp, the master's interface check
(names, causality, units) and the loop in the fmpy master.
"""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from lqr_helpers import VR, Opened, status_of

from iwip_fmu.export import lqr
from iwip_fmu.export.validate import fmutool_problems
from iwip_fmu.host.probes import probe_problems
from iwip_fmu.orchestration import Master, load_scenario
from iwip_fmu.orchestration.ssp import SspError

pytestmark = pytest.mark.fmu

SSD_LQR = Path(lqr.__file__).resolve().parents[3] / "orchestration" / "SystemStructure_lqr.ssd"


@pytest.fixture(scope="module")
def lqr_fmus(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("lqr")
    return {v: lqr.build_lqr(out / f"fmi{v}", v) for v in ("2", "3")}


@pytest.fixture(scope="module")
def loop_dir(fmu_dir, lqr_fmus, tmp_path_factory) -> Path:
    """The session's loop FMUs and the LQR in one folder."""
    d = tmp_path_factory.mktemp("lqr_loop")
    for f in Path(fmu_dir).glob("*.fmu"):
        shutil.copyfile(f, d / f.name)
    shutil.copyfile(lqr_fmus["2"], d / "LQRController.fmu")
    return d


# --- gains -----------------------------------------------------------------------------------


def test_gains_are_the_lqr_of_table_i_rounded():
    k = lqr.lqr_gains()
    for got, want in zip(lqr.DEFAULT_GAINS, k):
        assert got == float(f"{want:.6g}")
    assert all(p.real < 0 for p in lqr.closed_loop_poles())
    for h in (0.5e-3, 1e-3, 2e-3):  # the sample times of the comparison
        assert lqr.discrete_spectral_radius(h) < 1.0


def test_gains_satisfy_the_riccati_equation():
    """K = R^-1 B^T P with A^T P + P A - P B R^-1 B^T P + Q = 0 (residual to rounding)."""
    from scipy.linalg import solve_continuous_are

    A, B = lqr.linearised_plant()
    Q = np.diag([1 / x**2 for x in lqr.BRYSON[:3]])
    R = np.array([[1 / lqr.BRYSON[3] ** 2]])
    P = solve_continuous_are(A, B, Q, R)
    res = A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + Q
    assert np.abs(res).max() < 1e-8 * np.abs(Q).max()
    assert np.allclose(-np.linalg.solve(R, B.T @ P).ravel(), lqr.lqr_gains(), rtol=1e-12)


def test_linearisation_matches_the_plant_derivative():
    """A, B against finite differences of eq. (12) at the upright."""
    from iwip_fmu.model.params import DEFAULT as p

    inertia = p.m * p.l**2 + p.M * p.L**2 + p.i1
    m0 = p.m * p.l + p.M * p.L

    def f(x, tau):  # (12): [[I+i2, i2], [i2, i2]] [dd1, dd2] = [m0 g sin th1, tau]
        M = np.array([[inertia + p.i2, p.i2], [p.i2, p.i2]])
        dd = np.linalg.solve(M, [m0 * p.g * math.sin(x[0]), tau])
        return np.array([x[1], dd[0], dd[1]])

    A, B = lqr.linearised_plant()
    e = 1e-7
    for j in range(3):
        dx = np.zeros(3)
        dx[j] = e
        assert np.allclose((f(dx, 0.0) - f(-dx, 0.0)) / (2 * e), A[:, j], rtol=1e-6, atol=1e-9)
    assert np.allclose((f(np.zeros(3), e) - f(np.zeros(3), -e)) / (2 * e), B[:, 0], rtol=1e-6)


# --- modelDescription, validation ------------------------------------------------------------


@pytest.mark.parametrize("v", ["2", "3"])
def test_model_description_is_valid(lqr_fmus, v):
    assert validate_fmu(str(lqr_fmus[v])) == []
    assert fmutool_problems(lqr_fmus[v]) == []


def test_probes_find_no_problem(lqr_fmus):
    assert probe_problems(lqr_fmus["2"]) == []


def test_c_defaults_equal_the_model_description(lqr_fmus):
    s = Opened(lqr_fmus["2"])
    try:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        got = s.fmu.getReal(list(range(len(lqr.VARIABLES))))
        for v, g in zip(lqr.VARIABLES, got):
            if v.start is not None:
                assert g == v.start, v.name
    finally:
        s.close()


def test_no_python_inside(lqr_fmus):
    import zipfile

    for f in lqr_fmus.values():
        names = zipfile.ZipFile(f).namelist()
        assert not any(n.endswith(".py") or "python" in n.lower() for n in names), names
        so = [n for n in names if n.startswith("binaries/") and n.endswith(".so")]
        assert len(so) == 1
        d = Path(f).parent / "x"
        zipfile.ZipFile(f).extract(so[0], d)
        ldd = subprocess.run(["ldd", str(d / so[0])], capture_output=True, text=True).stdout
        assert "python" not in ldd.lower()


# --- the law -------------------------------------------------------------------------------


def test_law_and_tau_max_clamp(lqr_fmus):
    s = Opened(lqr_fmus["2"])
    try:
        s.init(tau_max=0.1)
        x = (0.02, -0.1, 5.0)
        s.fmu.setReal([VR["theta1"], VR["dtheta1"], VR["dtheta2"]], list(x))
        s.fmu.doStep(0.0, 1e-3)
        tau, tau_lin = s.fmu.getReal([VR["tau"], VR["tau_lin"]])
        k = lqr.DEFAULT_GAINS
        want = k[0] * x[0] + k[1] * x[1] + k[2] * x[2]
        assert tau_lin == want
        assert abs(want) > 0.1 and tau == math.copysign(0.1, want)
        s.fmu.setReal([VR["theta1"], VR["dtheta1"], VR["dtheta2"]], [1e-4, 0.0, 0.0])
        s.fmu.doStep(1e-3, 1e-3)
        assert s.fmu.getReal([VR["tau"]])[0] == k[0] * 1e-4  # inside the clamp
        assert s.errors() == []
    finally:
        s.close()


# --- the FMI 2.0 call x state matrix -------------------------------------------------------


def _reach(s: Opened, state: str) -> None:
    if state == "instantiated":
        return
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    if state == "init":
        return
    s.fmu.exitInitializationMode()
    if state == "terminated":
        s.fmu.terminate()


T, TH, K1 = VR["tau"], VR["theta1"], VR["k_theta1"]
NAN = float("nan")

#: (state, what, call, the message after "LQRController 'm': ")
MATRIX = [
    ("instantiated", "getReal", lambda f: f.getReal([T]), "fmi2GetReal in instantiated"),
    (
        "instantiated",
        "doStep",
        lambda f: f.doStep(0.0, 1e-3),
        "fmi2DoStep at t=0.0 s in instantiated",
    ),
    (
        "instantiated",
        "exit init",
        lambda f: f.exitInitializationMode(),
        "fmi2ExitInitializationMode in instantiated",
    ),
    ("instantiated", "terminate", lambda f: f.terminate(), "fmi2Terminate in instantiated"),
    (
        "instantiated",
        "set output",
        lambda f: f.setReal([T], [1.0]),
        "fmi2SetReal: variable 'tau' is an output",
    ),
    (
        "init",
        "setup again",
        lambda f: f.setupExperiment(startTime=0.0),
        "fmi2SetupExperiment in initialization mode",
    ),
    (
        "init",
        "enter init again",
        lambda f: f.enterInitializationMode(),
        "fmi2EnterInitializationMode in initialization mode",
    ),
    (
        "init",
        "doStep",
        lambda f: f.doStep(0.0, 1e-3),
        "fmi2DoStep at t=0.0 s in initialization mode",
    ),
    ("init", "terminate", lambda f: f.terminate(), "fmi2Terminate in initialization mode"),
    (
        "init",
        "set output",
        lambda f: f.setReal([T], [1.0]),
        "fmi2SetReal: variable 'tau' is an output",
    ),
    (
        "init",
        "unknown vr",
        lambda f: f.setReal([10_000], [0.0]),
        "fmi2SetReal: unknown value reference 10000",
    ),
    (
        "init",
        "setBoolean of a Real",
        lambda f: f.setBoolean([K1], [True]),
        "fmi2SetBoolean: variable 'k_theta1' (value reference 8) is Real, not Boolean",
    ),
    (
        "init",
        "NaN gain",
        lambda f: (f.setReal([K1], [NAN]), f.exitInitializationMode()),
        "fmi2ExitInitializationMode: parameter 'k_theta1' must be finite, got nan",
    ),
    (
        "init",
        "negative tau_max",
        lambda f: (f.setReal([VR["tau_max"]], [-1.0]), f.exitInitializationMode()),
        "fmi2ExitInitializationMode: parameter 'tau_max' must be finite and >= 0, got -1.0",
    ),
    (
        "init",
        "NaN input at exit",
        lambda f: (f.setReal([TH], [NAN]), f.exitInitializationMode()),
        "fmi2ExitInitializationMode: input 'theta1' must be finite, got nan at t=0.0 s",
    ),
    (
        "step",
        "setup",
        lambda f: f.setupExperiment(startTime=0.0),
        "fmi2SetupExperiment in step mode",
    ),
    (
        "step",
        "enter init",
        lambda f: f.enterInitializationMode(),
        "fmi2EnterInitializationMode in step mode",
    ),
    (
        "step",
        "exit init twice",
        lambda f: f.exitInitializationMode(),
        "fmi2ExitInitializationMode in step mode",
    ),
    (
        "step",
        "fixed parameter",
        lambda f: f.setReal([K1], [1.0]),
        "fmi2SetReal: parameter 'k_theta1' is fixed; it can be set only before fmi2ExitInitializationMode",
    ),
    (
        "step",
        "set output",
        lambda f: f.setReal([T], [1.0]),
        "fmi2SetReal: variable 'tau' is an output",
    ),
    (
        "step",
        "get unknown",
        lambda f: f.getReal([10_000]),
        "fmi2GetReal: unknown value reference 10000",
    ),
    (
        "step",
        "getInteger of a Real",
        lambda f: f.getInteger([TH]),
        "fmi2GetInteger: variable 'theta1' (value reference 0) is Real, not Integer",
    ),
    (
        "step",
        "setString of a Real",
        lambda f: f.setString([TH], ["x"]),
        "fmi2SetString: variable 'theta1' (value reference 0) is Real, not String",
    ),
    (
        "step",
        "zero step",
        lambda f: f.doStep(0.0, 0.0),
        "fmi2DoStep: communicationStepSize must be finite and > 0, got 0.0 at t=0.0 s",
    ),
    (
        "step",
        "negative step",
        lambda f: f.doStep(0.0, -1e-3),
        "fmi2DoStep: communicationStepSize must be finite and > 0, got -0.001",
    ),
    (
        "step",
        "NaN step",
        lambda f: f.doStep(0.0, NAN),
        "fmi2DoStep: communicationStepSize must be finite and > 0, got nan",
    ),
    (
        "step",
        "inf step",
        lambda f: f.doStep(0.0, float("inf")),
        "fmi2DoStep: communicationStepSize must be finite and > 0, got inf",
    ),
    (
        "step",
        "wrong point",
        lambda f: f.doStep(0.5, 1e-3),
        "fmi2DoStep: currentCommunicationPoint 0.5 s differs from the FMU's time 0.0 s",
    ),
    (
        "step",
        "NaN input",
        lambda f: (f.setReal([VR["dtheta2"]], [NAN]), f.doStep(0.0, 1e-3)),
        "fmi2DoStep: input 'dtheta2' must be finite, got nan at t=0.0 s",
    ),
    (
        "step",
        "inf input",
        lambda f: (f.setReal([TH], [float("inf")]), f.doStep(0.0, 1e-3)),
        "fmi2DoStep: input 'theta1' must be finite, got inf at t=0.0 s",
    ),
    (
        "step",
        "huge inputs",
        lambda f: (f.setReal([TH, VR["dtheta1"]], [1e308, 1e308]), f.doStep(0.0, 1e-3)),
        "fmi2DoStep: output 'tau' would become inf",
    ),
    ("step", "FMU state", lambda f: f.getFMUState(), "fmi2GetFMUstate: not supported"),
    (
        "step",
        "directional derivative",
        lambda f: f.getDirectionalDerivative([T], [TH], [1.0]),
        "fmi2GetDirectionalDerivative: not supported",
    ),
    ("step", "cancel", lambda f: f.cancelStep(), "fmi2CancelStep: not supported"),
    ("terminated", "doStep", lambda f: f.doStep(0.0, 1e-3), "fmi2DoStep at t=0.0 s in terminated"),
    ("terminated", "terminate twice", lambda f: f.terminate(), "fmi2Terminate in terminated"),
    (
        "terminated",
        "set input",
        lambda f: f.setReal([TH], [0.0]),
        "fmi2SetReal: variable 'theta1' cannot be set after fmi2Terminate",
    ),
    (
        "terminated",
        "setup",
        lambda f: f.setupExperiment(startTime=0.0),
        "fmi2SetupExperiment in terminated",
    ),
    (
        "error",
        "doStep after an error",
        lambda f: f.doStep(0.0, 1e-3),
        "fmi2DoStep at t=0.0 s in error state",
    ),
    (
        "error",
        "setReal after an error",
        lambda f: f.setReal([TH], [0.0]),
        "fmi2SetReal in error state",
    ),
]


@pytest.mark.parametrize("state, what, call, text", MATRIX, ids=[f"{m[0]}: {m[1]}" for m in MATRIX])
def test_misuse_answers_fmi2error_with_a_message(lqr_fmus, state, what, call, text):
    s = Opened(lqr_fmus["2"])
    try:
        if state == "error":
            _reach(s, "step")
            assert status_of(lambda: s.fmu.doStep(0.0, 0.0)) == 3  # into the error state
        else:
            _reach(s, state)
        n = len(s.messages)
        assert status_of(lambda: call(s.fmu)) == 3, what
        new = [m for st, m in s.messages[n:] if st == 3]
        assert len(new) == 1 and new[0].startswith(f"LQRController 'm': {text}"), new
        # still usable: getters (outside instantiated), fmi2Reset, a fresh run
        if state != "instantiated":
            assert status_of(lambda: s.fmu.getReal([T])) == 0
        assert status_of(s.fmu.reset) == 0
        s.init(theta1=0.01)
        s.fmu.doStep(0.0, 1e-3)
        assert s.fmu.getReal([T])[0] == lqr.DEFAULT_GAINS[0] * 0.01
    finally:
        s.close()


def test_the_matrix_covers_every_state():
    states = {m[0] for m in MATRIX}
    assert states == {"instantiated", "init", "step", "terminated", "error"}
    assert len(MATRIX) >= 35


def test_wrong_guid_is_refused(lqr_fmus):
    """fmi2Instantiate with another guid returns NULL after one logged message naming it.

    Own callbacks, not fmpy's defaults: fmpy's logger proxy is one process-global pointer that
    another host's callbacks (iwip_fmu.host) may have left dangling."""
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave
    from lqr_helpers import callbacks

    d = extract(str(lqr_fmus["2"]))
    msgs: list[str] = []
    try:
        s = FMU2Slave(guid="{bad}", unzipDirectory=d, modelIdentifier="LQRController")
        with pytest.raises(Exception, match="nstantiate"):
            s.instantiate(callbacks=callbacks(msgs))
        assert msgs == [
            "LQRController 'LQRController': fmi2Instantiate: fmuGUID differs from the "
            "modelDescription's guid"
        ]
    finally:
        shutil.rmtree(d, ignore_errors=True)


# --- FMI 3.0 ---------------------------------------------------------------------------------


def test_fmi3_runs_the_same_law_and_refuses_misuse(lqr_fmus):
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(lqr_fmus["3"]))
    d = extract(str(lqr_fmus["3"]))
    msgs: list[str] = []
    s = FMU3Slave(
        guid=md.guid,
        unzipDirectory=d,
        modelIdentifier="LQRController",
        instanceName="m",
    )
    try:
        s.instantiate(logMessage=lambda env, st, cat, msg: msgs.append(msg.decode()))
        s.enterInitializationMode(startTime=0.0)
        s.setFloat64([TH], [0.01])
        s.exitInitializationMode()
        assert s.getFloat64([T])[0] == lqr.DEFAULT_GAINS[0] * 0.01
        s.doStep(0.0, 1e-3)
        assert s.getFloat64([len(lqr.VARIABLES)])[0] == 1e-3  # time
        with pytest.raises(FMICallException):
            s.setFloat64([K1], [1.0])
        assert msgs[-1] == (
            "LQRController 'm': fmi3SetFloat64: parameter 'k_theta1' is fixed; it can be set "
            "only before fmi3ExitInitializationMode"
        )
        s.reset()
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        with pytest.raises(FMICallException):
            s.getInt32([TH])
        assert msgs[-1].endswith(
            "fmi3GetInt32: variable 'theta1' (value reference 0) is Float64, not Int32"
        )
        s.reset()
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        with pytest.raises(FMICallException):
            s.doStep(0.0, -1.0)
        assert "fmi3DoStep: communicationStepSize must be finite and > 0" in msgs[-1]
        s.reset()
    finally:
        s.freeInstance()
        shutil.rmtree(d, ignore_errors=True)


# --- sanitizers ------------------------------------------------------------------------------

HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"
static int n_err = 0;
static void logger(fmi2ComponentEnvironment e, fmi2String inst, fmi2Status st, fmi2String cat,
                   fmi2String msg, ...) {
    (void)e; (void)inst; (void)cat;
    if (st == fmi2Error) n_err++;
    if (strlen(msg) == 0) abort();
}
int main(void) {
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    for (int rep = 0; rep < 3; rep++) {
        fmi2Component c = fmi2Instantiate("san", fmi2CoSimulation, GUID, "", &cb, 0, 0);
        if (!c) return 2;
        fmi2ValueReference in[3] = {0, 1, 2}, out[2] = {6, 7}, tm = 11;
        double x[3] = {0.05, 0, 0}, y[2], tmax = 0.3;
        fmi2SetupExperiment(c, 0, 0, 0.0, 0, 0);
        fmi2EnterInitializationMode(c);
        fmi2SetReal(c, &tm, 1, &tmax);
        fmi2SetReal(c, in, 3, x);
        fmi2GetReal(c, out, 2, y);
        if (fmi2ExitInitializationMode(c) != fmi2OK) return 3;
        double th = 0.05, w = 0, w2 = 0, h = 1e-3;
        for (int k = 0; k < 30000; k++) {
            x[0] = th; x[1] = w; x[2] = w2;
            if (fmi2SetReal(c, in, 3, x) != fmi2OK) return 4;
            if (fmi2DoStep(c, k * h, h, fmi2True) != fmi2OK) return 5;
            if (fmi2GetReal(c, out, 2, y) != fmi2OK) return 6;
            /* a crude linear plant, enough to exercise the law */
            double a = 7.1224101 * 7.1224101 * th - y[0] / 0.0447619;
            w += h * a; th += h * w; w2 += h * (y[0] / 0.0004176 - a);
        }
        /* misuse: every refused call logs and returns fmi2Error */
        fmi2ValueReference bad = 99999; double v = 1.0; fmi2Integer iv = 0;
        fmi2GetReal(c, &bad, 1, &v);
        fmi2Reset(c);
        fmi2GetInteger(c, in, 1, &iv);
        fmi2DoStep(c, 0.0, NAN, fmi2True);
        fmi2Reset(c);
        fmi2SetupExperiment(c, 0, 0, 0.0, 0, 0);
        fmi2EnterInitializationMode(c);
        fmi2SetReal(c, out, 1, &v);
        fmi2Terminate(c);
        fmi2FreeInstance(c);
    }
    printf("errors %d\n", n_err);
    return n_err == 3 * 5 ? 0 : 7;
}
"""


def test_asan_ubsan_clean_over_a_run(tmp_path):
    cc = shutil.which("gcc") or shutil.which("cc")
    assert cc, "a C compiler is needed"
    (tmp_path / "harness.c").write_text(HARNESS)
    exe = tmp_path / "harness"
    cmd = [
        cc, "-std=c99", "-g", "-O1", "-fno-omit-frame-pointer",
        "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
        f"-DGUID=\"{lqr.TOKEN}\"", f"-I{lqr.fmi_headers()}", f"-I{lqr.SOURCE_DIR}",
        str(tmp_path / "harness.c"),
        *(str(lqr.SOURCE_DIR / s) for s in lqr.SOURCES["2"]),
        "-o", str(exe), "-lm",
    ]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    env = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=1", "UBSAN_OPTIONS": "halt_on_error=1"}
    r = subprocess.run([str(exe)], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "errors 15" in r.stdout
    assert "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr


def test_sanitizer_build_of_the_fmu_links(tmp_path):
    """The sanitizer variant of the packed library builds through the same function."""
    f = lqr.build_lqr(tmp_path, "2", cflags=("-fsanitize=address,undefined", "-g"), name="san.fmu")
    assert f.is_file() and not list(tmp_path.glob(".lqr_*"))


# --- in the loop -----------------------------------------------------------------------------


@pytest.mark.integration
def test_paper_scenario_in_the_master_follows_the_law(loop_dir, tmp_path):
    sc = load_scenario("paper_lqr")
    m = Master(SSD_LQR, fmu_dir=loop_dir)
    r = m.run(sc, out_dir=tmp_path, figure=False)
    y = r.results
    k = lqr.DEFAULT_GAINS
    want = k[0] * y["plant.theta1"] + k[1] * y["plant.dtheta1"] + k[2] * y["plant.dtheta2"]
    assert np.array_equal(y["controller.tau_lin"], want)  # tau from the plant's newest outputs
    assert np.array_equal(y["controller.tau"], want)  # no clamp (tau_max = 0)
    assert abs(y["plant.theta1"][-1]) < 1e-6  # upright after both pushes
    assert np.abs(y["plant.theta1"]).max() < 0.1


def _ssd_variant(tmp_path: Path, old: str, new: str) -> Path:
    text = SSD_LQR.read_text()
    assert old in text
    p = tmp_path / "SystemStructure.ssd"
    p.write_text(text.replace(old, new))
    return p


@pytest.mark.parametrize(
    "old, new, words",
    [
        (
            '<ssd:Connector name="tau" kind="output"><ssc:Real unit="N.m"/>',
            '<ssd:Connector name="tau" kind="output"><ssc:Real unit="N"/>',
            ["'controller'", "LQRController.fmu", "'tau'", "'N'", "'N.m'"],
        ),
        (
            '<ssd:Connector name="tau_lin" kind="output">',
            '<ssd:Connector name="sigma" kind="output">',
            ["'controller'", "'sigma'", "LQRController.fmu"],
        ),
        (
            'startElement="controller" startConnector="tau" endElement="plant"',
            'startElement="controller" startConnector="d1_hat" endElement="plant"',
            ["controller.d1_hat", "causality 'input'", "'output'"],
        ),
    ],
    ids=["unit", "name", "causality"],
)
def test_foreign_interface_mismatch_is_one_line(loop_dir, tmp_path, old, new, words):
    ssd = _ssd_variant(tmp_path, old, new)
    with pytest.raises(SspError) as e:
        Master(ssd, fmu_dir=loop_dir)
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg
