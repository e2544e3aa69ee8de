"""Runs of the master (orchestration.master.run): the co-simulation against the monolithic
reference, output files, events, instance reuse, failures with partial results, pacing."""

from __future__ import annotations

import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from master_helpers import nan_scenario, raw, read_csv, short

import iwip_fmu.orchestration.master.events as master_events
from iwip_fmu.orchestration import CosimError, Master, Scenario, load_scenario, run_scenario
from iwip_fmu.orchestration.master import start_values
from iwip_fmu.orchestration.pacing import Pacer
from iwip_fmu.orchestration.reference_adapter import reference_results

pytestmark = pytest.mark.integration

PAPER = ("paper_stw", "paper_dostw", "paper_stw_levant", "paper_dostw_levant")


@pytest.fixture(scope="module")
def master(fmu_dir) -> Master:
    return Master(fmu_dir=fmu_dir)


@pytest.mark.parametrize("scheme", ("gauss-seidel", "jacobi"))
@pytest.mark.parametrize("name", ("paper_stw", "paper_dostw"))
def test_cosimulation_matches_the_reference(master, name, scheme, tmp_path):
    sc = replace(load_scenario(name), scheme=scheme)
    res = master.run(sc, out_dir=tmp_path)
    ref = reference_results(sc)
    assert len(res.results["time"]) == len(ref["time"]) == sc.n_steps + 1
    d = {k: float(np.max(np.abs(res.results[k] - ref[k]))) for k in ref}
    print(
        f"{name} {scheme}: max |d theta1| = {d['plant.theta1']:.3e}; {res.us_per_step:.1f} us/step"
    )
    assert max(d.values()) == 0.0, d  # bit for bit (issue 17 H7: exact, not 1e-9)
    assert np.array_equal(res.results["time"], np.arange(sc.n_steps + 1) * sc.step)  # t = k*h


@pytest.mark.parametrize("name", PAPER)
def test_paper_scenarios_end_upright(master, name, tmp_path):
    res = master.run(load_scenario(name), out_dir=tmp_path)
    th = res.results["plant.theta1"]
    print(
        f"{name}: |theta1(30 s)| = {abs(th[-1]):.3e} rad, settling {res.metrics['settling_time']} s"
    )
    assert abs(th[-1]) < 1e-3
    assert res.metrics["upright"] is True


@pytest.mark.parametrize("name", ("tilt_recovery", "mismatch", "encoder_noise"))
def test_other_scenarios_run_and_end_upright(master, name, tmp_path):
    sc = load_scenario(name)
    res = master.run(sc, out_dir=tmp_path)
    assert abs(res.results["plant.theta1"][-1]) < 1e-3
    if name != "encoder_noise":  # no changes: the reference is the same run
        np.testing.assert_array_equal(
            res.results["plant.theta1"], reference_results(sc)["plant.theta1"]
        )


def test_encoder_noise_matches_reference(master):
    sc = replace(load_scenario("encoder_noise"), stop_time=2.0)
    res = master.run(sc)
    ref = reference_results(sc)
    np.testing.assert_array_equal(res.results["plant.theta1"], ref["plant.theta1"])
    q = 2 * math.pi / 4096
    assert np.allclose(
        np.round(res.results["plant.theta1"] / q) * q, res.results["plant.theta1"], atol=1e-15
    )


def test_start_values_are_the_masters_under_the_scenarios(master):
    gs = load_scenario("paper_dostw")
    assert start_values(master, gs)["observer"]["tau_lag"] == 0
    assert start_values(master, replace(gs, scheme="jacobi"))["observer"]["tau_lag"] == 1
    assert start_values(master, gs)["controller"]["h"] == gs.step
    sc = Scenario.from_dict({"simulation": {"step": 2e-3}, "observer": {"tau_lag": 3}}, source="sv")
    sv = start_values(master, sc)
    assert (
        sv["observer"]["tau_lag"] == 3
        and sv["controller"]["h"] == 2e-3
        and "tau_lag" not in sv["plant"]
    )


def test_results_csv_metrics_and_figure(master, tmp_path):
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
    for key in (
        "peak_abs_theta1_after_event",
        "settling_time",
        "ise_theta1",
        "tau_rms",
        "tau_peak_abs",
        "tau_total_variation",
        "dtau_std",
        "final_dtheta2",
        "peak_abs_dtheta2",
    ):
        assert key in m
    assert m["status"] == "ok"
    assert m["stepper"] == res.stepper and m["recorder"] == res.recorder
    assert (tmp_path / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("recorder", ("inline", "process"))
@pytest.mark.parametrize("stepper", ("python", "native"))
def test_options_are_recorded_and_give_the_same_bytes(master, tmp_path, stepper, recorder):
    from stepping_native import require_native

    if stepper == "native":
        require_native()
    sc = short("paper_dostw", stop=1.2)
    ref = master.run(
        sc, out_dir=tmp_path / "ref", figure=False, stepper="python", recorder="inline"
    )
    res = master.run(sc, out_dir=tmp_path / "x", figure=False, stepper=stepper, recorder=recorder)
    assert (res.stepper, res.recorder) == (
        stepper,
        recorder,
    )  # an idle core is not needed when asked for
    m = json.loads((tmp_path / "x" / "metrics.json").read_text())
    assert (m["stepper"], m["recorder"]) == (stepper, recorder)
    assert (tmp_path / "x" / "results.csv").read_bytes() == (
        tmp_path / "ref" / "results.csv"
    ).read_bytes()
    assert ref.metrics["stepper"] == "python"


def test_recorder_none_writes_no_results_csv(master, tmp_path):
    res = master.run(short("paper_stw", stop=0.1), out_dir=tmp_path, figure=False, recorder="none")
    assert not (tmp_path / "results.csv").exists()
    assert json.loads((tmp_path / "metrics.json").read_text())["recorder"] == "none" == res.recorder
    assert len(res.results["time"]) == 101


def test_pulses_and_changes_on_the_grid(master):
    d = raw("paper_dostw")
    d["simulation"]["stop_time"] = 0.3
    d["pulse"] = [
        {"target": "plant.d1", "start": 0.1, "duration": 0.05, "magnitude": 0.5},
        {"target": "plant.d1", "start": 0.12, "duration": 0.01, "magnitude": 0.25},
    ]
    d["change"] = [{"time": 0.2, "target": "plant.d2", "value": 0.01}]
    res = master.run(Scenario.from_dict(d, source="events"))
    t, d1, d2 = res.results["time"], res.results["plant.d1"], res.results["plant.d2"]
    k = np.arange(len(t))
    assert np.array_equal(
        d1, np.where((k >= 100) & (k < 150), 0.5, 0.0) + np.where((k >= 120) & (k < 130), 0.25, 0.0)
    )
    assert np.array_equal(d2, np.where(k >= 200, 0.01, 0.0))


def test_reuse_and_determinism(master):
    sc = short("encoder_noise", stop=0.3)
    a, b = master.run(sc), master.run(sc)
    for c in a.results:
        assert np.array_equal(a.results[c], b.results[c])
    assert set(master.pool) == {
        "plant",
        "observer",
        "controller",
    }  # healthy instances kept for reuse


def test_run_scenario_api(fmu_dir, tmp_path):
    res = run_scenario(short("paper_stw", stop=0.1), out_dir=tmp_path, fmu_dir=fmu_dir)
    assert (
        res.out_dir == tmp_path
        and res.metrics["n_samples"] == 101
        and "plant.theta1" in res.results
    )


@pytest.mark.parametrize("stepper", ("python", "native"))
def test_fmu_failing_mid_run_leaves_partial_results(master, tmp_path, stepper):
    from stepping_native import require_native

    if stepper == "native":
        require_native()
    sc = load_scenario(nan_scenario(tmp_path))
    out = tmp_path / "out"
    with pytest.raises(CosimError) as e:
        master.run(sc, out_dir=out, stepper=stepper)
    msg = str(e.value)
    assert msg.startswith("plant: fmi2DoStep failed at t = 1.000 s: ")
    assert "input 'd2' must be finite" in msg
    header, rows = read_csv(out / "results.csv")
    assert (
        rows[-1, 0] == 1.0 and rows.shape[0] == 1001
    )  # every step before the failing one, and t = 1 s
    assert math.isnan(rows[-1, header.index("plant.d2")])
    ref = reference_results(replace(load_scenario("paper_dostw"), stop_time=1.0))
    np.testing.assert_array_equal(rows[:, header.index("plant.theta1")], ref["plant.theta1"])
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "failed" and m["error"] == msg and m["stepper"] == stepper
    # the master is still usable afterwards
    assert master.run(short("paper_stw", stop=0.05)).metrics["n_samples"] == 51


def test_interrupted_run_keeps_rows_and_frees_instances(master, tmp_path, monkeypatch):
    real = master_events.pulse_value

    def interrupt(table, target, k):
        if k == 1500:
            raise KeyboardInterrupt
        return real(table, target, k)

    d = raw("paper_dostw")
    d["simulation"]["stop_time"] = 3.0
    d["pulse"] = [{"target": "plant.d1", "start": 1.5, "duration": 0.05, "magnitude": 0.5}]
    monkeypatch.setattr(master_events, "pulse_value", interrupt)
    with pytest.raises(KeyboardInterrupt):
        master.run(Scenario.from_dict(d, source="int"), out_dir=tmp_path / "o", figure=False)
    monkeypatch.setattr(master_events, "pulse_value", real)
    header, rows = read_csv(tmp_path / "o" / "results.csv")
    assert rows.shape[0] == 1500 and rows[-1, 0] == 1.499
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["status"] == "failed"
    assert master.pool == {}  # interrupted instances are not reused
    assert master.run(short("paper_stw", stop=0.05)).metrics["n_samples"] == 51


def test_realtime_paced_run_takes_wall_time_and_reports_stats(master, tmp_path):
    """A 1 s run paced at RTF 1 (iwip_fmu.orchestration.pacing.Pacer): >= 1 s of wall time, stats in metrics.json."""
    sc = short("paper_dostw", stop=1.0)
    pacer = Pacer(sc.step, rtf=1.0)
    t0 = time.perf_counter()
    res = master.run(sc, out_dir=tmp_path, figure=False, pacer=pacer)
    wall = time.perf_counter() - t0
    assert wall >= 1.0 and res.wall_time >= (sc.n_steps - 1) * sc.step
    st = json.loads((tmp_path / "metrics.json").read_text())["pacing"]
    assert st == res.pacing == res.metrics["pacing"]
    assert st["steps"] == sc.n_steps == 1000 and st["rtf"] == 1.0
    # the mean of a heavy-tailed lateness is not bounded by its p99 (one ~10 ms stall in 1000 steps puts it
    # above: 1.016e-05 > 8.875e-06 seen under load); only bounds that hold for any distribution (issue 17 H1)
    assert (
        0.0 <= st["mean_s"] <= st["max_s"]
        and 0.0 <= st["p99_s"] <= st["max_s"]
        and 0 <= st["missed"] <= st["steps"]
    )
    print(
        f"paced 1 s: wall {wall:.3f} s, lateness mean {st['mean_s'] * 1e6:.1f} us, p99 {st['p99_s'] * 1e6:.1f} us, "
        f"max {st['max_s'] * 1e6:.1f} us, missed {st['missed']}"
    )
    free = master.run(sc, figure=False)  # pacing does not change the results
    for c in free.results:
        np.testing.assert_array_equal(res.results[c], free.results[c], err_msg=c)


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
    print(
        f"RSS after warm-up {r0:.1f} MB; after 250/500/750/1000 more runs: "
        + ", ".join(f"{x:.1f}" for x in marks)
    )
    assert marks[-1] - r0 < 20.0
    assert marks[-1] - marks[0] < 10.0


@pytest.mark.parametrize("stepper", ("python", "native"))
def test_streamed_run_writes_the_same_bytes_in_a_bounded_window(master, tmp_path, stepper):
    """keep_results=False: rows stream through a window of chunk + 1 rows; same results.csv,
    metrics equal (the sums to rounding), RunResult.results None."""
    from stepping_native import require_native

    from iwip_fmu.orchestration.master.run import Run

    if stepper == "native":
        require_native()
    sc = short("paper_dostw", stop=1.5)
    ref = master.run(sc, out_dir=tmp_path / "ref", figure=False, stepper=stepper)
    run = Run(master, sc, tmp_path / "s", False, 97, True, None, "auto", stepper, False)
    res = run.execute()
    assert run.rec.data.shape[0] == 98 and res.results is None
    assert (tmp_path / "s" / "results.csv").read_bytes() == (
        tmp_path / "ref" / "results.csv"
    ).read_bytes()
    assert (tmp_path / "s" / "figure.png").read_bytes()[:4] == b"\x89PNG"
    for k, v in ref.metrics.items():
        w = res.metrics[k]
        if isinstance(v, float) and k in (
            "ise_theta1",
            "tau_rms",
            "tau_total_variation",
            "dtau_std",
        ):
            assert math.isclose(w, v, rel_tol=1e-12), k
        else:
            assert w == v, k


def test_impossible_outputs_are_refused_before_any_fmi_call(master, tmp_path):
    from iwip_fmu.orchestration.master.run import Run
    from iwip_fmu.orchestration.results.recorder import OutputError

    sc = short("paper_stw", stop=0.05)
    with pytest.raises(OutputError, match=r"^output folder /proc/nope: cannot be created"):
        Run(master, sc, Path("/proc/nope"), False, 1000, False).execute()
    huge = replace(load_scenario("paper_stw"), stop_time=1e9)
    with pytest.raises(OutputError, match=r"in-memory results need .* GiB available"):
        Run(master, huge, None, False, 1000, False).execute()
    assert master.run(sc).metrics["n_samples"] == 51  # nothing was instantiated or broken
