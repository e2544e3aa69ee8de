"""Third-party FMI tools: native-host loading in ecos, fmpy, libcosim; fmpy's container FMU of the loop.

The cross-check of the paper scenario is in tests/test_crosscheck.py, the FMI Cross-Check
files in tests/test_xc_reference.py, ``iwip-fmu validate`` in tests/test_validate.py.

ecos (ecospy) and libcosim (libcosimpy) are installed by CI (.ci/run); a test skips, with
the reason, only when its tool is not installed, and fails instead under CI=true.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.interop


def _missing(reason: str):
    """Skip when a third-party tool is missing, except in CI (CI=true), which installs them all:
    there a missing tool is a broken install step, not a reason to pass."""
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(f"in CI every interop tool must be installed: {reason}")
    pytest.skip(reason)


def _ecos_or_skip() -> Path:
    from iwip_fmu.orchestration.studies.interop.tools import ToolMissing, ecos_executable

    try:
        exe = ecos_executable()
    except ToolMissing as e:
        _missing(str(e))
    proc = subprocess.run([str(exe), "--version"], capture_output=True, text=True)
    if proc.returncode != 0:  # e.g. libtbb.so.12 missing
        _missing(f"ecos does not start: {proc.stderr.strip()[:200]} (apt-get install libtbb12)")
    return exe


def _libcosim_or_skip() -> None:
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        _missing("libcosimpy is not installed (pip install libcosimpy)")


def _cc_or_skip() -> None:
    if not (shutil.which("gcc") or shutil.which("cc")):
        _missing("no C compiler: the native-host loader is compiled at build time")


# --------------------------------------------------------------------------- a trivial FMU
GAIN = """
from pythonfmu import Fmi2Slave, Fmi2Causality, Real
import numpy as np  # an extension module: needs libpython in the global scope

class XGain(Fmi2Slave):
    def __init__(self, **kw):
        super().__init__(**kw)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, t, dt):
        self.y = float(np.float64(2.0) * self.u + t)
        return True
"""


@pytest.fixture(scope="module")
def gain_fmu(tmp_path_factory) -> Path:
    """A one-input pythonfmu FMU (importing numpy), made native-loadable."""
    _cc_or_skip()
    from pythonfmu import FmuBuilder

    from iwip_fmu.export.loader import make_native_loadable

    d = tmp_path_factory.mktemp("gain")
    script = d / "xgain.py"
    script.write_text(GAIN)
    fmu = Path(FmuBuilder.build_FMU(script, dest=d))
    assert make_native_loadable(fmu) is True
    return fmu


def test_loader_patch_is_idempotent(gain_fmu, tmp_path):
    from iwip_fmu.export.loader import is_native_loadable, make_native_loadable

    before = gain_fmu.read_bytes()
    assert is_native_loadable(gain_fmu)
    assert make_native_loadable(gain_fmu) is False
    assert gain_fmu.read_bytes() == before
    with zipfile.ZipFile(gain_fmu) as zf:
        names = zf.namelist()
        assert (
            "binaries/linux64/XGain.so" in names and "binaries/linux64/XGain_pythonfmu.so" in names
        )
        # the loader needs no libpython of its own: it loads one only in a native host
        lib = tmp_path / "XGain.so"
        lib.write_bytes(zf.read("binaries/linux64/XGain.so"))
    dyn = (
        subprocess.run(["readelf", "-d", str(lib)], capture_output=True, text=True).stdout
        if shutil.which("readelf")
        else ""
    )
    assert "libpython" not in dyn


@pytest.mark.parametrize("preload", [False, True], ids=["plain", "with-old-LD_PRELOAD-workaround"])
def test_patched_fmu_runs_in_ecos_as_a_plain_process(gain_fmu, tmp_path, preload):
    """``ecos simulate --path X.fmu`` with no LD_PRELOAD and a minimal environment (the python3
    first on that PATH, if any, is not the build interpreter); also with libpython preloaded."""
    exe = _ecos_or_skip()
    from iwip_fmu.export.loader import python_runtime
    from iwip_fmu.orchestration.studies.interop.tools import read_ecos_csv

    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}  # nothing Python-specific
    if preload:
        rt = python_runtime()
        if not rt.libpython_path:
            pytest.skip("statically linked interpreter: no libpython to preload")
        env["LD_PRELOAD"] = rt.libpython_path
    proc = subprocess.run(
        [
            str(exe),
            "simulate",
            "--path",
            str(gain_fmu),
            "--stepSize",
            "0.1",
            "--stopTime",
            "1.05",
            "-l",
            "warn",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    t, data = read_ecos_csv(tmp_path / "XGain.csv")
    assert len(t) == 11
    # y = 2 u + t_k computed in the step starting at t_k: the numpy code ran
    np.testing.assert_allclose(data["instance.y"][1:], np.arange(10) * 0.1, atol=1e-6)


def test_loader_failure_is_reported_not_a_crash(gain_fmu, tmp_path):
    """No libpython to be found: a message naming what is missing (ecos itself ignores the NULL instance)."""
    exe = _ecos_or_skip()
    from iwip_fmu.export.loader import PythonRuntime, compile_loader, make_native_loadable

    bad = tmp_path / "Bad.fmu"
    with zipfile.ZipFile(gain_fmu) as zin, zipfile.ZipFile(bad, "w") as zout:
        for info in zin.infolist():
            if (
                info.filename != "binaries/linux64/XGain.so"
            ):  # drop the loader, keep the real binary
                data = zin.read(info)
                if info.filename == "binaries/linux64/XGain_pythonfmu.so":
                    info.filename = "binaries/linux64/XGain.so"
                zout.writestr(info, data)
    lib = compile_loader(tmp_path / "bad.so")
    runtime = PythonRuntime(
        "/nonexistent/libpython3.11.so.1.0",
        "libpython3.99.so.1.0",
        "/nonexistent/python3",
        "3.99",
    )
    assert make_native_loadable(bad, loader=lib, runtime=runtime)
    proc = subprocess.run(
        [
            str(exe),
            "simulate",
            "--path",
            str(bad),
            "--stepSize",
            "0.1",
            "--stopTime",
            "1.05",
            "-l",
            "warn",
        ],
        cwd=tmp_path,
        env={"PATH": "/usr/bin:/bin", "IWIP_FMU_LIBPYTHON": "/nonexistent/libpython3.99.so.1.0"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    # a set IWIP_FMU_LIBPYTHON that cannot be loaded stops the search (tests/test_portability.py masks the rest)
    assert (
        "found none it can use" in proc.stderr
        and "IWIP_FMU_LIBPYTHON: /nonexistent/libpython3.99.so.1.0" in proc.stderr
    )
    assert proc.returncode != -11  # no segfault


def test_patched_fmu_runs_in_fmpy(gain_fmu):
    from fmpy import simulate_fmu

    r = simulate_fmu(str(gain_fmu), stop_time=1.0, output_interval=0.1, validate=False)
    np.testing.assert_allclose(r["y"][1:], np.arange(10) * 0.1, atol=1e-12)


def test_patched_fmu_runs_in_libcosim(gain_fmu):
    _libcosim_or_skip()
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(100_000_000)
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=str(gain_fmu), instance_name="g"))
    ref = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}["y"]
    obs = CosimObserver.create_time_series()
    ex.add_observer(obs)
    obs.start_time_series(idx, value_reference=ref, variable_type=CosimVariableType.REAL)
    assert ex.simulate_until(1_000_000_000)
    _, steps, vals = obs.time_series_real_samples(idx, ref, from_step=1, sample_count=9)
    np.testing.assert_allclose(vals, (np.asarray(steps) - 1) * 0.1, atol=1e-12)


# --------------------------------------------------------------------------- the project's FMUs
@pytest.fixture(scope="module")
def project_fmus(tmp_path_factory) -> Path:
    """The three FMUs, built and made native-loadable."""
    _cc_or_skip()
    from iwip_fmu.export.builder import build_fmus
    from iwip_fmu.export.loader import is_native_loadable, make_all_native_loadable

    d = tmp_path_factory.mktemp("fmus")
    built = build_fmus(d)
    make_all_native_loadable(list(built.values()))
    assert all(is_native_loadable(p) for p in built.values())
    return d


# --------------------------------------------------------------------------- the closed loop as one FMU
def test_closed_loop_container_fmu(project_fmus, tmp_path):
    """The three FMUs in fmpy's container FMU, run by fmpy.simulate_fmu, against the master (Jacobi).

    The container exchanges values inside Initialization Mode only, not after
    fmi2ExitInitializationMode (docs/interop.md); with the FMUs' outputs valid there and the
    observer starting with the torque before the start = 0 it computes the same loop bit for bit.
    """
    from iwip_fmu.orchestration.studies.interop.container import compare_closed_loop
    from iwip_fmu.orchestration.studies.interop.crosscheck import TOL

    d = compare_closed_loop(project_fmus, tmp_path)
    assert max(d.values()) <= TOL, d
    assert (tmp_path / "IWIPClosedLoop.fmu").is_file()
    with zipfile.ZipFile(tmp_path / "IWIPClosedLoop.fmu") as zf:
        names = zf.namelist()
    assert "binaries/linux64/container_fmu.so" in names and "Container.zip" not in names
    assert any(
        n.endswith("IWIPPlant_pythonfmu.so") for n in names
    )  # nested FMUs stay native-loadable


def test_build_closed_loop_cli(tmp_path, capsys):
    """``iwip-fmu build --closed-loop paper_dostw``: IWIPClosedLoop.fmu next to the FMUs, simulate_fmu matches the master."""
    _cc_or_skip()
    from iwip_fmu.orchestration.cli import main
    from iwip_fmu.orchestration.studies.interop.container import compare_closed_loop
    from iwip_fmu.orchestration.studies.interop.crosscheck import TOL

    assert main(["build", "--out", str(tmp_path), "--closed-loop", "paper_dostw"]) == 0
    fmu = tmp_path / "IWIPClosedLoop.fmu"
    assert f"IWIPClosedLoop: {fmu}" in capsys.readouterr().out
    d = compare_closed_loop(tmp_path, tmp_path / "cmp", fmu=fmu)
    assert max(d.values()) <= TOL, d
    # without a scenario: the FMUs' defaults and the Jacobi tau_lag; fmpy.simulate_fmu runs it
    assert (
        main(
            [
                "build",
                "--out",
                str(tmp_path / "plain"),
                "--only",
                "IWIPPlant",
                "STWController",
                "DisturbanceObserver",
                "--closed-loop",
            ]
        )
        == 0
    )
    from fmpy import simulate_fmu

    r = simulate_fmu(
        str(tmp_path / "plain" / "IWIPClosedLoop.fmu"),
        stop_time=0.1,
        step_size=1e-3,
        output_interval=1e-3,
        validate=False,
        output=["theta1", "tau"],
    )
    assert len(r) == 101 and np.all(r["theta1"] == 0.0)  # upright at rest stays there
    assert (
        main(["build", "--out", str(tmp_path / "only"), "--only", "IWIPPlant", "--closed-loop"])
        == 1
    )
    assert "--closed-loop" in capsys.readouterr().err
