"""The master side of the FMI host (iwip_fmu.host.loading, .instance, .fmi2, .fmi3, .cosim): the
loaded-FMU cache, one instance API for FMI 2.0 and 3.0 with their log, reset/terminate/free and
the sys.path bookkeeping."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from fmi3_helpers import fmi3_fmus

from iwip_fmu.fmi_names import NAMES, Call, call_name, setter_call
from iwip_fmu.host.cosim import (
    FmuLoadError,
    Instance,
    VarInfo,
    free_instance,
    instantiate,
    interface_of_fmus,
    load_fmu,
    reset_instance,
    terminate_instance,
)
from iwip_fmu.host.fmi2 import Fmi2Instance
from iwip_fmu.host.fmi3 import Fmi3Instance
from iwip_fmu.host.loading import ERROR, OK, WARNING

pytestmark = pytest.mark.fmu


def _resources_on_path(unzip_dir) -> int:
    res = str(Path(unzip_dir, "resources"))
    return sum(1 for p in sys.path if p.rstrip("/") == res.rstrip("/"))


def test_load_fmu_is_cached_until_the_file_changes(built_fmus, tmp_path):
    p = tmp_path / "IWIPPlant.fmu"
    shutil.copyfile(built_fmus["IWIPPlant"], p)
    a = load_fmu(p, "plant")
    assert load_fmu(p, "plant") is a and a.is_current()
    assert a.interface()["theta1"] == VarInfo("output", "continuous", "Real")
    assert (
        a.feedthrough()["theta1"] is not None
    )  # declared dependencies (none for the plant's states)
    p.write_bytes(p.read_bytes())  # same content, new mtime
    assert not a.is_current()
    b = load_fmu(p, "plant")
    assert b is not a and b.is_current()


def test_load_errors_name_the_component_and_file(tmp_path):
    with pytest.raises(FmuLoadError, match=r"^plant: .*nothing.fmu: FMU not found"):
        load_fmu(tmp_path / "nothing.fmu", "plant")
    bad = tmp_path / "bad.fmu"
    bad.write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(FmuLoadError, match=r"^ctrl: .*bad.fmu: not a readable FMU"):
        load_fmu(bad, "ctrl")


def test_interface_of_fmus(built_fmus):
    itf = interface_of_fmus(
        {"plant": built_fmus["IWIPPlant"], "observer": built_fmus["DisturbanceObserver"]}
    )
    assert set(itf) == {"plant", "observer"}
    assert itf["observer"]["tau_lag"] == VarInfo("parameter", "fixed", "Integer")


def test_instance_lifecycle_and_sys_path(built_fmus):
    f = load_fmu(built_fmus["DisturbanceObserver"], "observer")
    before = _resources_on_path(f.unzip_dir)
    a, b = instantiate(f, "obs_a"), instantiate(f, "obs_b")
    assert a.component and b.component and a.env != b.env
    assert _resources_on_path(f.unzip_dir) >= 1
    # initialise a, then terminate and reset it for reuse
    assert a.call("fmi2SetupExperiment", 0, 0.0, 0.0, 1, 1.0) == OK
    assert a.call("fmi2EnterInitializationMode") == OK
    a.initialized = True
    assert a.call("fmi2ExitInitializationMode") == OK
    assert terminate_instance(a) and not a.initialized
    assert reset_instance(a) and not (a.failed or a.fatal)
    free_instance(a)
    assert a.component is None
    free_instance(a)  # idempotent
    free_instance(b)
    # each freed instance takes its own entry off sys.path, no other (issue 22: 90 == 92)
    assert _resources_on_path(f.unzip_dir) == before


def test_an_fmu_error_is_logged_for_the_instance(built_fmus):
    f = load_fmu(built_fmus["STWController"], "controller")
    inst = instantiate(f, "ctrl_bad")
    try:
        inst.call("fmi2SetupExperiment", 0, 0.0, 0.0, 1, 1.0)
        inst.call("fmi2EnterInitializationMode")
        inst.initialized = True
        v = f.variables["h"]
        st = inst.set_value("h", -1.0)
        st = inst.call("fmi2ExitInitializationMode") if st in (OK, WARNING) else st
        assert st == ERROR
        assert "'h'" in inst.last_log() and "\n" not in inst.last_log()
        assert inst.name_of(setter_call(v.type)) == "fmi2SetReal"
    finally:
        inst.failed = True
        free_instance(inst)


@pytest.mark.core
def test_last_log_prefers_the_error_line():
    inst = Instance("x")
    inst.log.extend(
        [
            (0, "ok"),
            (1, "a warning"),
            (3, "x: parameter 'k1' must be > 0\nmore"),
            (4, "Fatal py exception"),
        ]
    )
    assert inst.last_log() == "x: parameter 'k1' must be > 0"
    assert Instance("y").last_log() == ""


@pytest.mark.core
def test_both_adapters_have_the_same_methods_and_name_every_call():
    api = ("setup", "enter_init", "exit_init", "set_reals", "get_reals", "do_step", "set_value")
    api += ("terminate", "reset", "free", "name_of", "status_name")
    for cls in (Fmi2Instance, Fmi3Instance):
        assert all(callable(getattr(cls, m)) for m in api), cls
    assert set(NAMES[2]) == set(NAMES[3]) == set(Call)
    assert Fmi3Instance("p").name_of(Call.SET_REAL) == "fmi3SetFloat64"
    assert Fmi2Instance("p").status_name(ERROR) == "fmi2Error"
    assert call_name(Call.SETUP, 3) == "fmi3EnterInitializationMode"


def test_fmi2_and_fmi3_instances_step_alike_through_one_api(built_fmus):
    """The same method calls on the FMI 2.0 and the FMI 3.0 plant give the same outputs."""
    outs = {}
    for path in (built_fmus["IWIPPlant"], fmi3_fmus()["IWIPPlant"]):
        f = load_fmu(path, "plant")
        inst = instantiate(f, f"plant{f.fmi_major}")
        assert inst.fmi_major == f.fmi_major and type(inst).fmi_major == f.fmi_major
        try:
            vr = (ctypes.c_uint * 1)(f.variables["theta1"].valueReference)
            u_vr = (ctypes.c_uint * 1)(f.variables["tau"].valueReference)
            y, u = (ctypes.c_double * 1)(), (ctypes.c_double * 1)(0.01)
            assert inst.set_value("h", 1e-3) == OK
            assert inst.setup(0.0, 1.0) == OK and inst.enter_init() == OK
            inst.initialized = True
            assert inst.exit_init() == OK
            trace = []
            for k in range(20):
                assert inst.set_reals(u_vr, 1, u) == OK
                assert inst.do_step(k * 1e-3, 1e-3) == OK
                assert inst.get_reals(vr, 1, y) == OK
                trace.append(y[0])
            outs[f.fmi_major] = trace
            assert terminate_instance(inst) and reset_instance(inst)
        finally:
            free_instance(inst)
    assert outs[2] == outs[3] and len(set(outs[2])) > 1


_AFTER_A_CLOSED_SLAVE = """
import gc, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from iwip_fmu.host.session import close_slave, open_slave
fmu = sys.argv[1]
for _ in range(3):
    s = open_slave(fmu)
    close_slave(s)
    del s
gc.collect()
md = read_model_description(fmu)
f = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu),
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="default-callbacks")
f.instantiate()  # fmpy's default callbacks: their logger is fmpy's native proxy
vr = {v.name: v.valueReference for v in md.modelVariables}
f.setupExperiment(startTime=0.0)
f.enterInitializationMode()
try:
    f.setReal([vr["m"]], [float("nan")])
    f.exitInitializationMode()  # refused: logs an error through the default callbacks
except Exception as e:
    print("refused:", type(e).__name__, e)
print("alive")
"""


def test_a_closed_slave_leaves_no_logger_behind(built_fmus):
    """``open_slave`` must not hand its logger to fmpy's process-wide logger proxy: after the slave
    is gone, an FMU on fmpy's default callbacks that logs a message crashed the process (SIGSEGV)."""
    r = subprocess.run(
        [sys.executable, "-c", _AFTER_A_CLOSED_SLAVE, str(built_fmus["IWIPPlant"])],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0 and "alive" in r.stdout and "refused: FMICallException" in r.stdout, (
        r.returncode,
        r.stdout[-1000:],
        r.stderr[-2000:],
    )
