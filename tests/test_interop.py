"""Third-party FMI tools: native-host loading, ecos and libcosim against the fmpy master, FMI Cross-Check files.

ecos (ecospy) and libcosim (libcosimpy) are installed by CI (.ci/run); a test skips, with
the reason, only when its tool is not installed, and fails instead under CI=true.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import textwrap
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
GAIN = '''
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
'''


@pytest.fixture(scope="module")
def gain_fmu(tmp_path_factory) -> Path:
    """A one-input pythonfmu FMU (importing numpy), made native-loadable."""
    _cc_or_skip()
    from pythonfmu import FmuBuilder

    from iwip_fmu.build.loader import make_native_loadable

    d = tmp_path_factory.mktemp("gain")
    script = d / "xgain.py"
    script.write_text(GAIN)
    fmu = Path(FmuBuilder.build_FMU(script, dest=d))
    assert make_native_loadable(fmu) is True
    return fmu


def test_loader_patch_is_idempotent(gain_fmu, tmp_path):
    from iwip_fmu.build.loader import is_native_loadable, make_native_loadable

    before = gain_fmu.read_bytes()
    assert is_native_loadable(gain_fmu)
    assert make_native_loadable(gain_fmu) is False
    assert gain_fmu.read_bytes() == before
    with zipfile.ZipFile(gain_fmu) as zf:
        names = zf.namelist()
        assert "binaries/linux64/XGain.so" in names and "binaries/linux64/XGain_pythonfmu.so" in names
        # the loader needs no libpython of its own: it loads one only in a native host
        lib = tmp_path / "XGain.so"
        lib.write_bytes(zf.read("binaries/linux64/XGain.so"))
    dyn = subprocess.run(["readelf", "-d", str(lib)], capture_output=True, text=True).stdout if shutil.which("readelf") else ""
    assert "libpython" not in dyn


@pytest.mark.parametrize("preload", [False, True], ids=["plain", "with-old-LD_PRELOAD-workaround"])
def test_patched_fmu_runs_in_ecos_as_a_plain_process(gain_fmu, tmp_path, preload):
    """``ecos simulate --path X.fmu`` with no LD_PRELOAD and a minimal environment (the python3
    first on that PATH, if any, is not the build interpreter); also with libpython preloaded."""
    exe = _ecos_or_skip()
    from iwip_fmu.build.loader import python_runtime
    from iwip_fmu.orchestration.studies.interop.tools import read_ecos_csv

    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}  # nothing Python-specific
    if preload:
        rt = python_runtime()
        if not rt.libpython_path:
            pytest.skip("statically linked interpreter: no libpython to preload")
        env["LD_PRELOAD"] = rt.libpython_path
    proc = subprocess.run([str(exe), "simulate", "--path", str(gain_fmu), "--stepSize", "0.1", "--stopTime", "1.05",
                           "-l", "warn"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    t, data = read_ecos_csv(tmp_path / "XGain.csv")
    assert len(t) == 11
    # y = 2 u + t_k computed in the step starting at t_k: the numpy code ran
    np.testing.assert_allclose(data["instance.y"][1:], np.arange(10) * 0.1, atol=1e-6)


def test_loader_failure_is_reported_not_a_crash(gain_fmu, tmp_path):
    """No libpython to be found: a message naming what is missing (ecos itself ignores the NULL instance)."""
    exe = _ecos_or_skip()
    from iwip_fmu.build.loader import PythonRuntime, compile_loader, make_native_loadable

    bad = tmp_path / "Bad.fmu"
    with zipfile.ZipFile(gain_fmu) as zin, zipfile.ZipFile(bad, "w") as zout:
        for info in zin.infolist():
            if info.filename != "binaries/linux64/XGain.so":  # drop the loader, keep the real binary
                data = zin.read(info)
                if info.filename == "binaries/linux64/XGain_pythonfmu.so":
                    info.filename = "binaries/linux64/XGain.so"
                zout.writestr(info, data)
    lib = compile_loader(tmp_path / "bad.so", PythonRuntime("/nonexistent/libpython3.11.so.1.0", "libpython3.99.so.1.0",
                                                            "/nonexistent/python3", "3.99"))
    assert make_native_loadable(bad, loader=lib)
    proc = subprocess.run([str(exe), "simulate", "--path", str(bad), "--stepSize", "0.1", "--stopTime", "1.05", "-l", "warn"],
                          cwd=tmp_path, env={"PATH": "/usr/bin:/bin", "IWIP_FMU_LIBPYTHON": "/nonexistent/libpython3.99.so.1.0"},
                          capture_output=True, text=True, timeout=120)
    # a set IWIP_FMU_LIBPYTHON that cannot be loaded stops the search (tests/test_portability.py masks the rest)
    assert "found none it can use" in proc.stderr and "IWIP_FMU_LIBPYTHON: /nonexistent/libpython3.99.so.1.0" in proc.stderr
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
    from iwip_fmu.build.fmus import build_fmus
    from iwip_fmu.build.loader import is_native_loadable, make_all_native_loadable

    d = tmp_path_factory.mktemp("fmus")
    built = build_fmus(d)
    make_all_native_loadable(list(built.values()))
    assert all(is_native_loadable(p) for p in built.values())
    return d


def test_parameter_set_leaves_the_wiring_alone(tmp_path):
    from iwip_fmu.orchestration.ssp import SSD_PATH, read_ssd

    from iwip_fmu.orchestration.studies.interop.crosscheck import add_parameter_set

    text = add_parameter_set(SSD_PATH.read_text(), "t", {"plant": {"theta1_0": 0.05, "substeps": 2},
                                                         "controller": {"use_observer": True}})
    (tmp_path / "SystemStructure.ssd").write_text(text)
    a, b = read_ssd(SSD_PATH), read_ssd(tmp_path / "SystemStructure.ssd")
    assert a.connections == b.connections
    assert {k: (c.source, c.connectors) for k, c in a.components.items()} == \
           {k: (c.source, c.connectors) for k, c in b.components.items()}
    assert text.count('<ssv:ParameterSet ') == 2 and '<ssv:Boolean value="true"/>' in text
    assert '<ssv:Integer value="2"/>' in text and '<ssv:Real value="0.05"/>' in text


@pytest.fixture(scope="module")
def xc_report(project_fmus, tmp_path_factory):
    """The paper scenario (Jacobi) in the fmpy master and every installed third-party tool."""
    from iwip_fmu.orchestration.studies.interop.crosscheck import crosscheck
    from iwip_fmu.orchestration.studies.interop.tools import libcosim_available

    tools = []
    try:
        _ecos_or_skip()
        tools += ["ecos", "ecospy"]
    except pytest.skip.Exception:
        pass  # (in CI _ecos_or_skip fails instead)
    if libcosim_available():
        tools.append("libcosim")
    out = tmp_path_factory.mktemp("xc")
    return crosscheck("paper_dostw", out, project_fmus, tuple(tools))


def _assert_matches(rep, tool: str) -> None:
    from iwip_fmu.orchestration.studies.interop.crosscheck import SIGNALS, format_report

    if tool not in rep.tools:
        _missing(f"{tool} is not installed")
    r = rep.tools[tool]
    assert r.ok, f"{tool} run failed: {r.note}"
    over = {s: rep.diffs[tool][s]["max_abs"] for s in SIGNALS if not rep.diffs[tool][s]["max_abs"] <= rep.tol}
    assert not over, f"{tool} differs from the fmpy master (Jacobi):\n{format_report(rep)}"


def test_fmus_have_the_properties_the_match_needs(project_fmus):
    """Outputs valid in Initialization Mode, nominal step (docs/interop.md): no problem found."""
    from iwip_fmu.orchestration.studies.interop.crosscheck import fmu_shaping_problems

    assert fmu_shaping_problems(project_fmus) == []


def test_ecos_cli_on_the_ssp_matches_fmpy_jacobi(xc_report):
    """ecos run as a subprocess on the .ssp, no LD_PRELOAD; its CSV matches (as printed, 6 decimals)."""
    from iwip_fmu.build.loader import native_env

    assert "LD_PRELOAD" not in native_env()
    if "ecos" in xc_report.tools:
        cmd = xc_report.tools["ecos"].cmd
        assert cmd[1] == "simulate" and cmd[cmd.index("--path") + 1].endswith(".ssp")
    if "ecos" in xc_report.tools and "ecospy" in xc_report.tools and xc_report.tools["ecos"].ok:
        # the native process computes what the same engine computes in a Python host, to the
        # last printed digit
        from iwip_fmu.orchestration.studies.interop.crosscheck import SIGNALS, compare

        d = compare(xc_report.tools["ecospy"].data, xc_report.tools["ecos"].data, SIGNALS, printed=True)
        assert max(v["max_abs"] for v in d.values()) <= 1e-9, d
    _assert_matches(xc_report, "ecos")


def test_ecos_engine_full_precision_matches_fmpy_jacobi(xc_report):
    _assert_matches(xc_report, "ecospy")


def test_libcosim_matches_fmpy_jacobi(xc_report):
    _assert_matches(xc_report, "libcosim")


def test_crosscheck_cli(project_fmus, tmp_path, capsys):
    """``iwip-fmu crosscheck`` on a short variant of the paper scenario; exit code = signals over tolerance."""
    _libcosim_or_skip()
    from iwip_fmu.orchestration.scenario import SCENARIO_DIR

    from iwip_fmu.orchestration.cli import main

    src = (SCENARIO_DIR / "paper_dostw.toml").read_text()
    short = src.replace("stop_time = 30.0", "stop_time = 1.0").replace("start = 10.5", "start = 0.3").replace(
        "start = 21.0", "start = 0.6")
    assert short != src
    sc = tmp_path / "short.toml"
    sc.write_text(short)
    rc = main(["crosscheck", "--scenario", str(sc), "--out", str(tmp_path / "out"), "--fmu-dir", str(project_fmus),
               "--tools", "libcosim"])
    out = capsys.readouterr().out
    assert "max |tool - fmpy master|" in out and "controller.tau" in out
    from iwip_fmu.orchestration.studies.interop.crosscheck import SIGNALS

    flagged = [ln for ln in out.splitlines() if ln.split()[:1] and ln.split()[0] in SIGNALS and ln.rstrip().endswith("!")]
    assert rc == len(flagged)
    assert (tmp_path / "out" / "crosscheck.json").is_file()


# --------------------------------------------------------------------------- FMI Cross-Check files
def test_fmi_cross_check_files(project_fmus, tmp_path):
    from iwip_fmu.orchestration.studies.interop.fmi_xc import MAX_BYTES, check_cross_check_folder, read_xc_csv, write_cross_check_files

    written = write_cross_check_files(tmp_path, fmu_dir=project_fmus)
    folders = sorted({p.parent for p in written})
    assert [f.name for f in folders] == ["DisturbanceObserver", "IWIPPlant", "STWController"]
    for f in folders:
        m = f.name
        assert f.relative_to(tmp_path).parts[:5] == ("fmus", "2.0", "cs", "linux64", "iwip-fmu")
        for suffix in (".fmu", "_ref.csv", "_ref.opt", "_in.csv"):
            assert (f / f"{m}{suffix}").is_file(), f"{m}{suffix}"
        opt = dict(line.split(", ", 1) for line in (f / f"{m}_ref.opt").read_text().splitlines())
        assert {"StartTime", "StopTime", "StepSize", "RelTol"} <= set(opt)
        for csv_name in (f"{m}_ref.csv", f"{m}_in.csv"):
            p = f / csv_name
            assert p.stat().st_size <= MAX_BYTES
            head = p.read_text().splitlines()[0]
            assert head.startswith('"time",') and all(c.startswith('"') and c.endswith('"') for c in head.split(","))
        ref = read_xc_csv(f / f"{m}_ref.csv")
        assert ref["time"][0] == float(opt["StartTime"]) and ref["time"][-1] == pytest.approx(float(opt["StopTime"]))
        assert np.all(np.diff(ref["time"]) > 0)
        from fmpy import read_model_description

        md = read_model_description(str(f / f"{m}.fmu"))
        ins = [v.name for v in md.modelVariables if v.causality == "input"]
        assert list(read_xc_csv(f / f"{m}_in.csv"))[1:] == ins
        # an importer reproduces the reference from the _in.csv
        assert max(check_cross_check_folder(f).values()) <= 1e-12
    # the pendulum moves (the push is in the plant's inputs)
    plant = read_xc_csv(tmp_path / "fmus/2.0/cs/linux64/iwip-fmu" / folders[1].parent.name / "IWIPPlant" / "IWIPPlant_ref.csv")
    assert np.max(np.abs(plant["theta1"])) > 1e-3


def test_fmi_xc_csv_rules(tmp_path):
    from iwip_fmu.orchestration.studies.interop.fmi_xc import write_xc_csv

    p = write_xc_csv(tmp_path / "a.csv", {"time": np.array([0.0, 0.5]), "y": np.array([1.0, -2.5e-7])})
    assert p.read_text() == textwrap.dedent('''\
        "time","y"
        0.0,1.0
        0.5,-2.5e-07
        ''')
    with pytest.raises(ValueError):
        write_xc_csv(tmp_path / "b.csv", {"y": np.zeros(2), "time": np.zeros(2)})
    assert os.path.getsize(p) < 100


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
    assert any(n.endswith("IWIPPlant_pythonfmu.so") for n in names)  # nested FMUs stay native-loadable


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
    assert main(["build", "--out", str(tmp_path / "plain"), "--only", "IWIPPlant", "STWController",
                 "DisturbanceObserver", "--closed-loop"]) == 0
    from fmpy import simulate_fmu

    r = simulate_fmu(str(tmp_path / "plain" / "IWIPClosedLoop.fmu"), stop_time=0.1, step_size=1e-3,
                     output_interval=1e-3, validate=False, output=["theta1", "tau"])
    assert len(r) == 101 and np.all(r["theta1"] == 0.0)  # upright at rest stays there
    assert main(["build", "--out", str(tmp_path / "only"), "--only", "IWIPPlant", "--closed-loop"]) == 1
    assert "--closed-loop" in capsys.readouterr().err
