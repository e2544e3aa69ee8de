"""The fmpy master against the monolithic reference; SSP handling; error paths; the CLI."""
from __future__ import annotations

import csv
import json
import math
import shutil
import tomllib
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from iwip_fmu.orchestration.cli import main
from iwip_fmu.orchestration import (CosimError, FmuLoadError, Master, Scenario, ScenarioError, SspError, load_scenario,
                           pack_ssp, run_scenario, write_ssp_folder)
from iwip_fmu.orchestration.reference_adapter import reference_results
from iwip_fmu.orchestration.scenario import SCENARIO_DIR
from iwip_fmu.orchestration.ssp import SSD_PATH

pytestmark = pytest.mark.integration

PAPER = ("paper_stw", "paper_dostw", "paper_stw_levant", "paper_dostw_levant")


@pytest.fixture(scope="module")
def master(fmu_dir) -> Master:
    return Master(fmu_dir=fmu_dir)


def raw(name: str) -> dict:
    with open(SCENARIO_DIR / f"{name}.toml", "rb") as f:
        return tomllib.load(f)


def short(name: str = "paper_dostw", stop: float = 0.2, **kw) -> Scenario:
    d = raw(name)
    d["simulation"]["stop_time"] = stop
    d["pulse"] = [p for p in d.get("pulse", []) if p["start"] <= stop]
    d.update(kw)
    return Scenario.from_dict(d, source=f"{name}-short")


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        r = csv.reader(f)
        header = next(r)
        rows = [[float(x) for x in row] for row in r]
    return header, np.array(rows)


# --- structure ------------------------------------------------------------------------

def test_gauss_seidel_order_from_declared_dependencies(master):
    assert master.order == ["plant", "observer", "controller"]


def test_columns(master):
    sc = load_scenario("paper_dostw")
    assert master.columns(sc) == [
        "time", "plant.theta1", "plant.dtheta1", "plant.theta2", "plant.dtheta2", "plant.d1", "plant.d2",
        "observer.d1_hat", "observer.d2_hat", "controller.tau", "controller.sigma", "controller.theta1d"]
    assert master.columns(replace(sc, extra_outputs=()))[1:4] == ["plant.theta1", "plant.dtheta1", "plant.dtheta2"]


# --- co-simulation == reference ----------------------------------------------------------

@pytest.mark.parametrize("scheme", ("gauss-seidel", "jacobi"))
@pytest.mark.parametrize("name", ("paper_stw", "paper_dostw"))
def test_cosimulation_matches_the_reference(master, name, scheme, tmp_path):
    sc = replace(load_scenario(name), scheme=scheme)
    res = master.run(sc, out_dir=tmp_path)
    ref = reference_results(sc)
    assert len(res.results["time"]) == len(ref["time"]) == sc.n_steps + 1
    d = {k: float(np.max(np.abs(res.results[k] - ref[k]))) for k in ref}
    print(f"{name} {scheme}: max |d theta1| = {d['plant.theta1']:.3e}; {res.us_per_step:.1f} us/step")
    assert d["plant.theta1"] <= 1e-9
    assert max(d.values()) <= 1e-9, d
    assert np.array_equal(res.results["time"], np.arange(sc.n_steps + 1) * sc.step)  # t = k*h


@pytest.mark.parametrize("name", PAPER)
def test_paper_scenarios_end_upright(master, name, tmp_path):
    res = master.run(load_scenario(name), out_dir=tmp_path)
    th = res.results["plant.theta1"]
    print(f"{name}: |theta1(30 s)| = {abs(th[-1]):.3e} rad, settling {res.metrics['settling_time']} s")
    assert abs(th[-1]) < 1e-3
    assert res.metrics["upright"] is True


@pytest.mark.parametrize("name", ("tilt_recovery", "mismatch", "encoder_noise"))
def test_other_scenarios_run_and_end_upright(master, name, tmp_path):
    sc = load_scenario(name)
    res = master.run(sc, out_dir=tmp_path)
    assert abs(res.results["plant.theta1"][-1]) < 1e-3
    if name != "encoder_noise":  # no changes: the reference is the same run
        assert np.max(np.abs(res.results["plant.theta1"] - reference_results(sc)["plant.theta1"])) <= 1e-9


def test_encoder_noise_matches_reference(master):
    sc = load_scenario("encoder_noise")
    sc = replace(sc, stop_time=2.0)
    res = master.run(sc)
    ref = reference_results(sc)
    assert np.max(np.abs(res.results["plant.theta1"] - ref["plant.theta1"])) <= 1e-9
    q = 2 * math.pi / 4096
    assert np.allclose(np.round(res.results["plant.theta1"] / q) * q, res.results["plant.theta1"], atol=1e-15)


# --- output files -------------------------------------------------------------------------

@pytest.mark.parametrize("writer", ("inline", "process"))
def test_results_csv_metrics_and_figure(master, tmp_path, monkeypatch, writer):
    monkeypatch.setenv("IWIP_CSV_WRITER", writer)
    sc = short("paper_dostw", stop=2.5)
    res = master.run(sc, out_dir=tmp_path)
    text = (tmp_path / "results.csv").read_text()
    first = text.splitlines()[0]
    assert first.startswith('"time",') and first == ",".join(f'"{c}"' for c in master.columns(sc))
    header, rows = read_csv(tmp_path / "results.csv")
    assert header == list(res.results)
    assert rows.shape == (sc.n_steps + 1, len(header))
    for i, c in enumerate(header):
        assert np.array_equal(rows[:, i], res.results[c]), c  # repr round-trips exactly
    m = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("peak_abs_theta1_after_event", "settling_time", "ise_theta1", "tau_rms", "tau_peak_abs",
                "tau_total_variation", "dtau_std", "final_dtheta2", "peak_abs_dtheta2"):
        assert key in m
    assert m["status"] == "ok"
    assert (tmp_path / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_pulses_and_changes_on_the_grid(master):
    d = raw("paper_dostw")
    d["simulation"]["stop_time"] = 0.3
    d["pulse"] = [{"target": "plant.d1", "start": 0.1, "duration": 0.05, "magnitude": 0.5},
                  {"target": "plant.d1", "start": 0.12, "duration": 0.01, "magnitude": 0.25}]
    d["change"] = [{"time": 0.2, "target": "plant.d2", "value": 0.01}]
    res = master.run(Scenario.from_dict(d, source="events"))
    t, d1, d2 = res.results["time"], res.results["plant.d1"], res.results["plant.d2"]
    k = np.arange(len(t))
    assert np.array_equal(d1, np.where((k >= 100) & (k < 150), 0.5, 0.0) + np.where((k >= 120) & (k < 130), 0.25, 0.0))
    assert np.array_equal(d2, np.where(k >= 200, 0.01, 0.0))


def test_reuse_and_determinism(master):
    sc = short("encoder_noise", stop=0.3)
    a, b = master.run(sc), master.run(sc)
    for c in a.results:
        assert np.array_equal(a.results[c], b.results[c])


def test_run_scenario_api(fmu_dir, tmp_path):
    res = run_scenario(short("paper_stw", stop=0.1), out_dir=tmp_path, fmu_dir=fmu_dir)
    assert res.out_dir == tmp_path and res.metrics["n_samples"] == 101 and "plant.theta1" in res.results


# --- the SSP -----------------------------------------------------------------------------

def test_packed_ssp_is_read_by_fmpy_and_runs(fmu_dir, tmp_path):
    from fmpy.ssp.ssd import read_ssd as fmpy_read_ssd

    ssp = pack_ssp(fmu_dir, tmp_path / "iwip.ssp")
    with zipfile.ZipFile(ssp) as zf:
        assert set(zf.namelist()) == {"SystemStructure.ssd", "resources/IWIPPlant.fmu", "resources/STWController.fmu",
                                      "resources/DisturbanceObserver.fmu"}
    ssd = fmpy_read_ssd(str(ssp))
    assert sorted(c.name for c in ssd.system.elements) == ["controller", "observer", "plant"]
    assert len(ssd.system.connections) == 10
    sc = short("paper_dostw", stop=0.2)
    a = Master(ssd=ssp).run(sc)  # FMUs from the zip's resources/
    b = Master(ssd=write_ssp_folder(fmu_dir, tmp_path / "folder")).run(sc)  # the unpacked form
    ref = reference_results(sc)
    for r in (a, b):
        assert np.max(np.abs(r.results["plant.theta1"] - ref["plant.theta1"])) <= 1e-9


def test_swapping_the_plant_is_one_line(fmu_dir, tmp_path):
    other = tmp_path / "fmus"
    shutil.copytree(fmu_dir, other)
    shutil.copyfile(other / "IWIPPlant.fmu", other / "OtherPlant.fmu")
    text = SSD_PATH.read_text()
    swapped = text.replace('source="resources/IWIPPlant.fmu"', 'source="resources/OtherPlant.fmu"')
    diff = [(a, b) for a, b in zip(text.splitlines(), swapped.splitlines()) if a != b]
    assert len(diff) == 1
    ssd = tmp_path / "SystemStructure.ssd"
    ssd.write_text(swapped)
    m = Master(ssd=ssd, fmu_dir=other)
    assert m.fmus["plant"].path.name == "OtherPlant.fmu"
    sc = short("paper_stw", stop=0.1)
    assert np.array_equal(m.run(sc).results["plant.theta1"], reference_results(sc)["plant.theta1"])


def _ssd_with(tmp_path: Path, old: str, new: str) -> Path:
    text = SSD_PATH.read_text()
    assert old in text
    p = tmp_path / "SystemStructure.ssd"
    p.write_text(text.replace(old, new))
    return p


def test_ssp_with_a_wrong_variable(fmu_dir, tmp_path):
    # connector and connection renamed consistently: only the FMU knows the name is wrong
    ssd = _ssd_with(tmp_path, "theta1d", "theta1_desired")
    with pytest.raises(SspError, match=r"component 'controller' \(STWController.fmu\) has no variable 'theta1_desired'|"
                                       r"connector 'theta1_desired' is not a variable of STWController.fmu"):
        Master(ssd=ssd, fmu_dir=fmu_dir)
    text = SSD_PATH.read_text().replace('startConnector="d1_hat" endElement="controller" endConnector="d1_hat"',
                                        'startConnector="d1_hat" endElement="controller" endConnector="d1_hat"/>'
                                        '<ssd:Connection startElement="plant" startConnector="d3" endElement="observer" endConnector="tau"')
    # d3 is declared nowhere: caught while reading the SSD
    p = tmp_path / "b" / "SystemStructure.ssd"
    p.parent.mkdir()
    p.write_text(text)
    with pytest.raises(SspError, match=r"connection plant.d3 -> observer.tau: component 'plant' declares no connector 'd3'"):
        Master(ssd=p, fmu_dir=fmu_dir)


def test_ssp_causality_mismatch(fmu_dir, tmp_path):
    ssd = _ssd_with(tmp_path, 'startElement="observer" startConnector="d1_hat" endElement="controller" endConnector="d1_hat"',
                    'startElement="controller" startConnector="d1_hat" endElement="observer" endConnector="d1_hat"')
    with pytest.raises(SspError, match=r"controller.d1_hat in STWController.fmu has causality 'input', expected 'output'"):
        Master(ssd=ssd, fmu_dir=fmu_dir)


def test_missing_and_corrupt_fmus(fmu_dir, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FmuLoadError, match=r"plant: .*IWIPPlant.fmu: FMU not found"):
        Master(fmu_dir=empty)
    bad = tmp_path / "bad"
    shutil.copytree(fmu_dir, bad)
    (bad / "STWController.fmu").write_bytes(b"PK\x03\x04 this is not an FMU")
    with pytest.raises(FmuLoadError, match=r"controller: .*STWController.fmu: not a readable FMU"):
        Master(fmu_dir=bad)


# --- failures during the run -----------------------------------------------------------------

def nan_scenario(tmp_path: Path) -> Path:
    text = (SCENARIO_DIR / "paper_dostw.toml").read_text()
    text += '\n[[change]]\ntime = 1.0\ntarget = "plant.d2"\nvalue = nan\n'
    p = tmp_path / "nan_at_1s.toml"
    p.write_text(text)
    return p


def test_fmu_failing_mid_run_leaves_partial_results(master, tmp_path):
    sc = load_scenario(nan_scenario(tmp_path))
    out = tmp_path / "out"
    with pytest.raises(CosimError) as e:
        master.run(sc, out_dir=out)
    msg = str(e.value)
    assert msg.startswith("plant: fmi2DoStep failed at t = 1.000 s: ")
    assert "input 'd2' must be finite" in msg
    header, rows = read_csv(out / "results.csv")
    assert rows[-1, 0] == 1.0 and rows.shape[0] == 1001  # every step before the failing one, and t = 1 s
    assert math.isnan(rows[-1, header.index("plant.d2")])
    ref = reference_results(replace(load_scenario("paper_dostw"), stop_time=1.0))
    assert np.max(np.abs(rows[:, header.index("plant.theta1")] - ref["plant.theta1"])) <= 1e-9
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "failed" and m["error"] == msg
    # the master is still usable afterwards
    assert master.run(short("paper_stw", stop=0.05)).metrics["n_samples"] == 51


def test_cli_run(fmu_dir, tmp_path, capsys):
    rc = main(["run", "paper_stw", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "o")])
    assert rc == 0
    assert "upright" in capsys.readouterr().out
    assert {"results.csv", "metrics.json", "figure.png"} <= {p.name for p in (tmp_path / "o").iterdir()}


def test_cli_fmu_failure_is_one_line_and_non_zero(fmu_dir, tmp_path, capsys):
    rc = main(["run", str(nan_scenario(tmp_path)), "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "o"), "--no-figure"])
    err = capsys.readouterr().err
    assert rc != 0
    assert err.count("\n") == 1
    assert err.startswith("iwip-fmu run: error: plant: fmi2DoStep failed at t = 1.000 s: ") and "'d2'" in err
    assert (tmp_path / "o" / "results.csv").read_text().count("\n") == 1002


def test_cli_typo_in_scenario(fmu_dir, tmp_path, capsys):
    p = tmp_path / "typo.toml"
    p.write_text((SCENARIO_DIR / "paper_stw.toml").read_text().replace("stop_time", "stop_tim"))
    rc = main(["run", str(p), "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 1
    assert err == f"iwip-fmu run: error: {p}: [simulation]: unknown key 'stop_tim' (did you mean 'stop_time'?); expected one of: stop_time, step, scheme, system\n"
    assert not (tmp_path / "o").exists()


def test_cli_wrong_variable_in_ssp_fails_before_any_step(fmu_dir, tmp_path, capsys):
    ssd = _ssd_with(tmp_path, "theta1d", "theta1_desired")
    rc = main(["run", "paper_stw", "--fmu-dir", str(fmu_dir), "--ssd", str(ssd), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 1 and "theta1_desired" in err and str(ssd) in err and err.count("\n") == 1
    assert not (tmp_path / "o" / "results.csv").exists()


def test_scenario_checked_against_the_fmus(master):
    with pytest.raises(ScenarioError, match=r"\[\[change\]\] target 'controller.theta1': this input is connected from plant.theta1"):
        master.run(Scenario.from_dict({"change": [{"time": 0.1, "target": "controller.theta1", "value": 0.0}]}, source="c"))


@pytest.mark.slow
def test_many_consecutive_runs_do_not_grow_memory(master):
    """1 000 runs in one process: no crash, bounded RSS (prints the figures)."""
    import resource

    def rss_mb() -> float:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    sc = short("paper_dostw", stop=0.02)
    for _ in range(50):
        master.run(sc)
    r0 = rss_mb()
    marks = []
    for i in range(1000):
        master.run(sc)
        if (i + 1) % 250 == 0:
            marks.append(rss_mb())
    print(f"RSS after warm-up {r0:.1f} MB; after 250/500/750/1000 more runs: " + ", ".join(f"{x:.1f}" for x in marks))
    assert marks[-1] - r0 < 20.0
    assert marks[-1] - marks[0] < 10.0


def test_csv_writer_process_option(master, tmp_path, monkeypatch):
    """IWIP_CSV_WRITER=process: same file; a failing run still leaves its rows; a dead child is survived."""
    from iwip_fmu.orchestration.master import _WriterProcess

    monkeypatch.setenv("IWIP_CSV_WRITER", "process")
    monkeypatch.setattr(_WriterProcess, "_failed", False)
    sc = short("paper_dostw", stop=2.5)
    res = master.run(sc, out_dir=tmp_path / "a", figure=False)
    assert _WriterProcess._proc is not None and _WriterProcess._proc.poll() is None
    header, rows = read_csv(tmp_path / "a" / "results.csv")
    assert header == list(res.results) and rows.shape[0] == sc.n_steps + 1
    assert all(np.array_equal(rows[:, i], res.results[c]) for i, c in enumerate(header))
    with pytest.raises(CosimError):
        master.run(load_scenario(nan_scenario(tmp_path)), out_dir=tmp_path / "b", figure=False)
    assert read_csv(tmp_path / "b" / "results.csv")[1].shape[0] == 1001
    _WriterProcess._proc.kill()
    _WriterProcess._proc.wait()
    res = master.run(sc, out_dir=tmp_path / "c", figure=False)  # a new child is started
    assert read_csv(tmp_path / "c" / "results.csv")[1].shape[0] == sc.n_steps + 1
    _WriterProcess.shutdown()


def test_cli_builds_missing_fmus(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text((SCENARIO_DIR / "tilt_recovery.toml").read_text().replace("stop_time = 10.0", "stop_time = 0.1"))
    fmus = tmp_path / "new_fmus"
    rc = main(["run", str(p), "--fmu-dir", str(fmus), "--out", str(tmp_path / "o"), "--no-figure", "-q"])
    assert rc == 0
    assert "building the FMUs" in capsys.readouterr().err
    assert {q.name for q in fmus.glob("*.fmu")} >= {"IWIPPlant.fmu", "STWController.fmu", "DisturbanceObserver.fmu"}


def test_generated_step_checks_status_and_finiteness():
    """The unrolled step: a non-finite output or a failing status stops with the instance, call and time."""
    import ctypes

    from iwip_fmu.orchestration.master import _compile_step, _Instance, _Run

    sig = (ctypes.c_double * 4)(0.0, 1.0, 2.0, 0.0)
    calls = []

    def unit(name, gather, out_off, n_out, do_status=0, out_value=1.5):
        u = _Instance()
        u.name, u.component, u.n_in, u.n_out = name, 1, len(gather), n_out
        u.in_vr, u.in_buf = (ctypes.c_uint * 2)(0, 1), (ctypes.c_double * 2)()
        u.out_vr = (ctypes.c_uint * 1)(0)
        u.out_view = (ctypes.c_double * n_out).from_buffer(sig, 8 * out_off)
        u.out_names = [f"y{j}" for j in range(n_out)]
        u.gather = tuple(enumerate(gather))
        u.setReal = lambda c, vr, n, buf: calls.append((name, "set", list(buf)[:n])) or 0
        u.doStep = lambda c, t, h, flag: calls.append((name, "step", t)) or do_status

        def get(c, vr, n, view):
            view[0] = out_value
            return 0
        u.getReal = get
        u.log = []
        return u

    run = _Run.__new__(_Run)
    a = unit("a", [3], 1, 1)            # a reads sig[3] (written by b), writes sig[1]
    b = unit("b", [1], 3, 1, out_value=7.0)  # b reads sig[1], writes sig[3]
    step = _compile_step([a, b], True, sig, 1e-3, run._raise, run._check_finite)
    step(0.0)
    assert calls == [("a", "set", [0.0]), ("a", "step", 0.0), ("b", "set", [1.5]), ("b", "step", 0.0)]  # Gauss-Seidel
    calls.clear()
    sig[1], sig[3] = 5.0, 6.0
    _compile_step([a, b], False, sig, 1e-3, run._raise, run._check_finite)(0.001)
    assert calls == [("a", "set", [6.0]), ("a", "step", 0.001), ("b", "set", [5.0]), ("b", "step", 0.001)]  # Jacobi
    bad = unit("ctrl", [1], 2, 1, out_value=float("nan"))
    with pytest.raises(CosimError, match=r"^ctrl: fmi2DoStep at t = 0.012 s returned a non-finite output: y0 = nan$"):
        _compile_step([bad], True, sig, 1e-3, run._raise, run._check_finite)(0.012)
    failing = unit("obs", [1], 2, 1, do_status=3)
    failing.log = [(3, "obs: something broke\ntraceback...")]
    failing.fatal = failing.failed = False
    with pytest.raises(CosimError, match=r"^obs: fmi2DoStep failed at t = 12.345 s: obs: something broke \(status fmi2Error\)$"):
        _compile_step([failing], True, sig, 1e-3, run._raise, run._check_finite)(12.345)
    assert failing.failed and not failing.fatal


def test_interrupted_run_keeps_rows_and_frees_instances(master, tmp_path, monkeypatch, capsys):
    import iwip_fmu.orchestration.master as mm

    real = mm.pulse_value

    def interrupt(table, target, k):
        if k == 1500:
            raise KeyboardInterrupt
        return real(table, target, k)

    monkeypatch.setattr(mm, "pulse_value", interrupt)
    d = raw("paper_dostw")
    d["simulation"]["stop_time"] = 3.0
    d["pulse"] = [{"target": "plant.d1", "start": 1.5, "duration": 0.05, "magnitude": 0.5}]
    p = tmp_path / "int.toml"
    import json as _json
    p.write_text("\n".join([
        f'description = {_json.dumps(d["description"])}',
        "[simulation]", "stop_time = 3.0", "step = 1e-3",
        "[plant]", "theta1_0 = 0.05",
        "[controller]", 'preset = "paper-torque"', "use_observer = true",
        "[[pulse]]", 'target = "plant.d1"', "start = 1.5", "duration = 0.05", "magnitude = 0.5"]) + "\n")
    rc = main(["run", str(p), "--fmu-dir", str(master.fmu_dir), "--out", str(tmp_path / "o"), "--no-figure"])
    assert rc == 130 and "interrupted" in capsys.readouterr().err
    header, rows = read_csv(tmp_path / "o" / "results.csv")
    assert rows.shape[0] == 1500 and rows[-1, 0] == 1.499
    monkeypatch.setattr(mm, "pulse_value", real)
    with pytest.raises(KeyboardInterrupt):
        monkeypatch.setattr(mm, "pulse_value", interrupt)
        master.run(Scenario.from_dict(d, source="int"))
    assert master._pool == {}  # interrupted instances are not reused
    monkeypatch.setattr(mm, "pulse_value", real)
    assert master.run(short("paper_stw", stop=0.05)).metrics["n_samples"] == 51


def test_forked_child_does_not_share_the_writer(master, tmp_path, monkeypatch):
    import os

    from iwip_fmu.orchestration.master import _WriterProcess

    monkeypatch.setenv("IWIP_CSV_WRITER", "process")
    monkeypatch.setattr(_WriterProcess, "_failed", False)
    sc = short("paper_stw", stop=0.5)
    master.run(sc, out_dir=tmp_path / "parent", figure=False)
    parent_writer = _WriterProcess._proc
    assert parent_writer is not None
    pid = os.fork()
    if pid == 0:  # child: its own writer (or inline), the parent's untouched
        code = 1
        try:
            code = 0 if _WriterProcess._proc is None else 2
            master.run(sc, out_dir=tmp_path / "child", figure=False)
        except BaseException:
            code = 3
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    assert _WriterProcess._proc is parent_writer and parent_writer.poll() is None
    a = (tmp_path / "parent" / "results.csv").read_text()
    assert (tmp_path / "child" / "results.csv").read_text() == a
    master.run(sc, out_dir=tmp_path / "again", figure=False)
    assert (tmp_path / "again" / "results.csv").read_text() == a


def test_realtime_paced_run_takes_wall_time_and_reports_stats(master, tmp_path):
    """A 1 s run paced at RTF 1 (iwip_fmu.orchestration.pacing.Pacer): >= 1 s of wall time, stats in metrics.json."""
    import time

    from iwip_fmu.orchestration.pacing import Pacer

    sc = short("paper_dostw", stop=1.0)
    pacer = Pacer(sc.step, rtf=1.0)
    t0 = time.perf_counter()
    res = master.run(sc, out_dir=tmp_path, figure=False, pacer=pacer)
    wall = time.perf_counter() - t0
    assert wall >= 1.0 and res.wall_time >= (sc.n_steps - 1) * sc.step
    st = json.loads((tmp_path / "metrics.json").read_text())["pacing"]
    assert st == res.pacing == res.metrics["pacing"]
    assert st["steps"] == sc.n_steps == 1000 and st["rtf"] == 1.0
    assert 0.0 <= st["mean_s"] <= st["p99_s"] <= st["max_s"] and 0 <= st["missed"] <= st["steps"]
    print(f"paced 1 s: wall {wall:.3f} s, lateness mean {st['mean_s'] * 1e6:.1f} us, p99 {st['p99_s'] * 1e6:.1f} us, "
          f"max {st['max_s'] * 1e6:.1f} us, missed {st['missed']}")
    # pacing does not change the results
    free = master.run(sc, figure=False)
    for c in free.results:
        np.testing.assert_array_equal(res.results[c], free.results[c], err_msg=c)


def test_cli_realtime_flag(fmu_dir, tmp_path, capsys):
    sc = tmp_path / "s.toml"
    sc.write_text("\n".join([
        'description = "paced"', "[simulation]", "stop_time = 0.3", "step = 1e-3",
        "[plant]", "theta1_0 = 0.05", "[controller]", 'preset = "paper-torque"']) + "\n")
    assert main(["run", str(sc), "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "o"), "--no-figure",
                 "--realtime", "2"]) == 0
    out = capsys.readouterr().out
    assert "pacing at RTF 2" in out and "deadlines" in out
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["pacing"]["steps"] == 300 and m["pacing"]["rtf"] == 2.0


def test_native_and_python_loops_agree(master, tmp_path, monkeypatch):
    """The native step loop (C) and the generated Python step give the same bits, both schemes."""
    from iwip_fmu.orchestration.master import _Native

    if _Native.get() is None:
        pytest.skip("no native stepper on this machine")
    for scheme in ("gauss-seidel", "jacobi"):
        sc = replace(short("paper_dostw", stop=1.0), scheme=scheme)
        a = master.run(sc, out_dir=tmp_path / "c", figure=False)
        monkeypatch.setenv("IWIP_MASTER_NATIVE", "0")
        b = master.run(sc, out_dir=tmp_path / "py", figure=False)
        monkeypatch.delenv("IWIP_MASTER_NATIVE")
        for c in a.results:
            np.testing.assert_array_equal(a.results[c], b.results[c], err_msg=f"{scheme} {c}")
        assert (tmp_path / "c" / "results.csv").read_bytes() == (tmp_path / "py" / "results.csv").read_bytes()


def test_native_csv_formatting_is_repr():
    from iwip_fmu.orchestration.master import _format_rows

    rng = np.random.default_rng(1)
    data = np.concatenate([rng.standard_normal((200, 6)) * 10.0 ** rng.integers(-320, 300, (200, 6)),
                           np.array([[0.0, -0.0, 0.1, float("inf"), float("-inf"), float("nan")]] * 2)])
    want = "".join(",".join(repr(float(x)) for x in row) + "\n" for row in data)
    assert _format_rows(data, 0, len(data)) == want
    assert _format_rows(data, 5, 9) == "".join(want.splitlines(True)[5:9])


def test_native_step_order_status_and_finiteness():
    """iwip_run (C) on fake FMI functions (ctypes callbacks): order, failing status, non-finite output."""
    import ctypes

    from iwip_fmu.orchestration.master import _Instance, _Native

    lib = _Native.get()
    if lib is None:
        pytest.skip("no native stepper on this machine")
    SR = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint), ctypes.c_size_t,
                          ctypes.POINTER(ctypes.c_double))
    DS = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
    sig = (ctypes.c_double * 4)(0.0, 1.0, 2.0, 0.0)
    data = np.zeros((5, 4))
    calls, keep = [], []

    def unit(name, gather, out_off, do_status=0, out_value=1.5, fail_at=None):
        u = _Instance()
        u.name, u.component, u.n_in, u.n_out = name, 1, len(gather), 1
        u.in_vr, u.in_buf = (ctypes.c_uint * 2)(0, 1), (ctypes.c_double * 2)()
        u.out_vr = (ctypes.c_uint * 1)(0)
        u.out_view = (ctypes.c_double * 1).from_buffer(sig, 8 * out_off)
        u.out_names, u.gather, u.log = ["y0"], tuple(enumerate(gather)), []
        u.setReal = SR(lambda c, vr, n, buf: calls.append((name, "set", buf[0])) or 0)
        u.doStep = DS(lambda c, t, h, f: calls.append((name, "step", round(t, 9))) or
                      (do_status if fail_at is None or round(t / h) == fail_at else 0))

        def get(c, vr, n, view):
            view[0] = out_value
            return 0
        u.getReal = SR(get)
        keep.extend([u.setReal, u.doStep, u.getReal])
        return u

    def run(units, gs, k0, k1):
        arr, _k = _Native.units(units)
        fail = (ctypes.c_int * 3)()
        r = lib.iwip_run(arr, len(units), int(gs), ctypes.addressof(sig), 4, data.ctypes.data, k0, k1, 1e-3, fail)
        return r, list(fail)

    a, b = unit("a", [3], 1), unit("b", [1], 3, out_value=7.0)
    assert run([a, b], True, 0, 1) == (1, [0, 0, 0])
    assert calls == [("a", "set", 0.0), ("a", "step", 0.0), ("b", "set", 1.5), ("b", "step", 0.0)]  # Gauss-Seidel
    assert list(data[0]) == [0.0, 1.0, 2.0, 0.0]  # row k recorded before the step
    calls.clear()
    sig[1], sig[3] = 5.0, 6.0
    assert run([a, b], False, 1, 2)[0] == 2
    assert calls == [("a", "set", 6.0), ("a", "step", 0.001), ("b", "set", 5.0), ("b", "step", 0.001)]  # Jacobi
    assert data[1, 0] == 1e-3 and list(sig) == [1e-3, 1.5, 2.0, 7.0]
    assert run([unit("c", [1], 2, out_value=float("nan"))], True, 2, 5) == (2, [0, 3, 0])  # non-finite at k = 2
    assert run([unit("d", [1], 2, do_status=3, fail_at=3)], True, 2, 5) == (3, [0, 1, 3])  # doStep Error at k = 3
    assert run([unit("e", [1], 2, do_status=1)], True, 0, 5)[0] == 5  # Warning is not a failure
