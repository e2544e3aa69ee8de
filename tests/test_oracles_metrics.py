"""Independent oracles for the metrics behind the verdicts: hand-made signals with answers worked out by hand.

Covered: :func:`settling_time` and :func:`recovery` (``orchestration/metrics.py``), the ISE,
total variation and std of delta tau of :func:`compute_metrics`, the per-push metrics of the
comparison (``studies/compare/metrics.py``: window, settling, hysteresis crossings, swing ratio,
ISE, d_hat peaks and quiet level, the bisection's ``recovered`` criterion), the push bisection
(``bisect_push`` on a runner whose recovery threshold is known), the sweep's success rule
(``studies/sweep/runner.success_of``) and the claim verdicts C1-C5 end to end from two
hand-built runs whose every per-push number is known in closed form.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from iwip_fmu.model.events import Pulse
from iwip_fmu.orchestration.metrics import compute_metrics, recovery, settling_time
from iwip_fmu.orchestration.scenario import Change, Scenario
from iwip_fmu.orchestration.studies.compare import (
    FAILS,
    HOLDS,
    MIXED,
    Case,
    bisect_push,
    claim_verdicts,
    hysteresis_crossings,
    run_metrics,
)

pytestmark = pytest.mark.core

H = 1e-3


def _grid(stop: float, h: float = H) -> np.ndarray:
    return np.arange(round(stop / h) + 1) * h


# -- settling_time / recovery ------------------------------------------------------------------


def test_settling_time_of_a_step_down():
    """|y| = 0.5 until t = 2 s, 5e-4 after: below 1e-3 from the sample at 2 s on."""
    t = _grid(5.0)
    y = np.where(t < 2.0 - 1e-12, 0.5, 5e-4)
    assert settling_time(t, y, 0.0, 1e-3) == pytest.approx(2.0, abs=1e-12)
    assert settling_time(t, y, 1.0, 1e-3) == pytest.approx(1.0, abs=1e-12)  # measured from t0
    assert settling_time(t, y, 3.0, 1e-3) == 0.0  # below from t0 on
    assert settling_time(t, -y, 0.0, 1e-3) == pytest.approx(2.0, abs=1e-12)  # |y|


def test_settling_time_counts_the_last_exceedance_not_the_first_return():
    """Below tol at 1 s, back above at 3 s (one sample), below again: settled at 3.001 s."""
    t = _grid(5.0)
    y = np.where(t < 1.0 - 1e-12, 0.1, 0.0)
    y[3000] = 2e-3
    assert settling_time(t, y, 0.0, 1e-3) == pytest.approx(3.001, abs=1e-12)
    y[3000] = 1e-3  # equal to tol is not below
    assert settling_time(t, y, 0.0, 1e-3) == pytest.approx(3.001, abs=1e-12)
    y[3000] = np.nan  # NaN counts as not below
    assert settling_time(t, y, 0.0, 1e-3) == pytest.approx(3.001, abs=1e-12)
    y[-1] = 2e-3  # above at the last sample: not settled
    assert settling_time(t, y, 0.0, 1e-3) is None
    assert settling_time(t, np.zeros_like(t), 6.0, 1e-3) is None  # no sample after t0


def test_settling_time_slack_at_t0():
    t = np.array([0.0, 0.1, 0.2, 0.30000000000000004, 0.4])
    y = np.array([1.0, 1.0, 1.0, 0.0, 0.0])
    assert settling_time(t, y, 0.3, 0.5) == pytest.approx(
        0.0, abs=1e-15
    )  # 0.30000000000000004 counts as 0.3
    assert settling_time(t, np.array([1.0, 1.0, 1.0, 1.0, 0.0]), 0.3, 0.5) == pytest.approx(
        0.1, abs=1e-12
    )
    # a sample 1e-13 before t0 is inside the default slack (1e-12) but not inside a zero slack
    t2 = np.array([0.0, 1.0 - 1e-13, 2.0])
    y2 = np.array([1.0, 1.0, 0.0])
    assert settling_time(t2, y2, 1.0, 0.5) == pytest.approx(1.0, abs=1e-12)
    assert settling_time(t2, y2, 1.0, 0.5, slack=0.0) == pytest.approx(1.0, abs=1e-12)
    assert settling_time(t2, np.array([1.0, 0.0, 0.0]), 1.0, 0.5) == pytest.approx(
        -1e-13, abs=1e-15
    )
    assert settling_time(t2, np.array([1.0, 0.0, 0.0]), 1.0, 0.5, slack=0.0) == pytest.approx(
        1.0, abs=1e-12
    )


def test_recovery_hold_rule():
    """Return at t = 4 s, end at 10 s: success for hold <= 6 s, failure for a longer hold."""
    t = _grid(10.0)
    y = np.where(t < 4.0 - 1e-12, 0.3 * np.sin(t), 0.01)
    r = recovery(t, y, 1.0, 0.1, 6.0)
    assert r.success and r.recovery_time == pytest.approx(3.0, abs=1e-12)
    assert r.peak == pytest.approx(
        0.3 * np.sin(np.pi / 2), rel=1e-6
    )  # peak of 0.3 sin t over [1, 4): at pi/2
    r = recovery(t, y, 1.0, 0.1, 6.0 + 1e-6)
    assert not r.success and r.recovery_time is None and r.peak == pytest.approx(0.3, rel=1e-6)
    r = recovery(t, y, 1.0, 0.005, 0.0)  # never below 0.005: failure, peak still reported
    assert r == (False, None, pytest.approx(0.3, rel=1e-6))
    assert recovery(t, y, 11.0, 0.1, 0.0) == (False, None, None)


# -- compute_metrics ---------------------------------------------------------------------------


def test_compute_metrics_ise_tv_and_dtau_std_by_hand():
    """theta1 = 0.1 sin(2 pi t) over 2 s: ISE = 0.01 * 2 / 2 = 0.01 (trapezoid error O(h^2)).
    tau = 0, 1, 3, 2 repeated: delta tau = 1, 2, -1, -2, ... whose std and sum |.| are exact."""
    t = _grid(2.0)
    th = 0.1 * np.sin(2 * np.pi * t)
    base = np.array([0.0, 1.0, 3.0, 2.0])
    tau = np.tile(base, len(t) // 4 + 1)[: len(t)]
    m = compute_metrics({"time": t, "theta1": th, "tau": tau, "dtheta2": 5.0 - t})
    assert m["ise_theta1"] == pytest.approx(0.01, rel=1e-6)
    d = [1.0, 2.0, -1.0, -2.0]  # one period of delta tau (2 -> 0 closes it)
    n_d = len(t) - 1  # 2000 = 500 periods of 4
    assert m["tau_total_variation"] == pytest.approx(6.0 * n_d / 4, rel=1e-12)
    assert m["dtau_std"] == pytest.approx(
        math.sqrt(sum(x * x for x in d) / 4), rel=1e-12
    )  # mean 0: sqrt(2.5)
    assert m["tau_rms"] == pytest.approx(math.sqrt(14.0 / 4), rel=1e-3)
    assert m["tau_peak_abs"] == 3.0
    assert m["peak_abs_theta1"] == pytest.approx(0.1, rel=1e-6) and m["final_abs_theta1"] < 1e-12
    assert m["final_dtheta2"] == pytest.approx(3.0) and m["peak_abs_dtheta2"] == 5.0
    assert m["n_samples"] == 2001 and m["t_end"] == 2.0


def test_compute_metrics_event_peaks_and_settling_by_hand():
    """theta1 = 0.02 exp(-(t - 1)) after 1 s, 0.05 exp(-(t - 4)) after 4 s: peaks 0.02 at 1 s and
    0.05 at 4 s; settling after the last event: 0.05 e^-s < 1e-3 for s > ln 50 = 3.912 s."""
    t = _grid(10.0)
    th = np.where(t >= 1.0, 0.02 * np.exp(-(t - 1.0)), 0.0)
    th = np.where(t >= 4.0, 0.05 * np.exp(-(t - 4.0)), th)
    m = compute_metrics({"plant.theta1": th, "time": t}, event_times=[4.0, 1.0])
    p1, p2 = m["peak_abs_theta1_after_event"]
    assert (p1["time"], p1["at"], p2["time"], p2["at"]) == (1.0, 1.0, 4.0, 4.0)
    assert p1["peak_abs_theta1"] == pytest.approx(0.02) and p2["peak_abs_theta1"] == pytest.approx(
        0.05
    )
    s = math.log(50.0)
    assert s < m["settling_time"] <= s + H and m["settled_at"] == pytest.approx(
        4.0 + m["settling_time"]
    )
    assert m["upright"] is True
    m = compute_metrics({"plant.theta1": th, "time": t}, event_times=[4.0], tol=1e-4)
    assert m["settling_time"] is None and m["upright"] is False  # 0.05 e^-6 = 1.2e-4 at the end
    with pytest.raises(KeyError, match="theta1"):
        compute_metrics({"time": t})


# -- hysteresis crossings ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "x,band,want",
    [
        ([0.2, -0.2, 0.2, -0.2], 0.1, 3),
        (
            [0.2, 0.05, -0.05, 0.05, -0.05, 0.2],
            0.1,
            0,
        ),  # chatter inside the band, then back on the same side
        ([0.2, 0.05, -0.05, -0.2], 0.1, 1),  # one crossing through the band
        ([0.2, -0.1, 0.2], 0.1, 0),  # |x| = band is inside
        ([0.2, -0.1000001, 0.2], 0.1, 2),
        ([0.0, 0.0], 0.0, 0),
        ([-1.0], 0.1, 0),
    ],
)
def test_hysteresis_crossings_by_hand(x, band, want):
    assert hysteresis_crossings(np.array(x), band) == want


def test_hysteresis_crossings_of_a_sine():
    """sin(2 pi f t) over 1 s has 2f - 1 interior zero crossings; a band above the amplitude sees none."""
    t = np.linspace(0.0, 1.0, 10_001)[:-1]
    for f in (1, 3, 7):
        assert hysteresis_crossings(np.sin(2 * np.pi * f * t), 0.5) == 2 * f - 1
    assert hysteresis_crossings(0.09 * np.sin(2 * np.pi * 5 * t), 0.1) == 0


# -- per-push metrics (compare) -----------------------------------------------------------------


def _push_response(t, t0, peak, counter, settle):
    """0 at the push start, ``peak`` on (t0, t0 + settle/2), ``-counter`` on [t0 + settle/2, t0 + settle),
    5e-4 from t0 + settle on (below the 1e-3 settling tolerance, above the 1e-4 hysteresis band)."""
    s = t - t0
    k = np.round(s / H)
    half, end = round(settle / 2 / H), round(settle / H)
    return np.where(k <= 0, 0.0, np.where(k < half, peak, np.where(k < end, -counter, 5e-4)))


def _run(stop, pushes, tau_amp, d1_peak=0.1, push_sign=1.0):
    """A hand-made run: per push (t0, peak, counter, settle); tau alternates +-tau_amp per sample."""
    t = _grid(stop)
    th = np.zeros_like(t)
    for t0, peak, counter, settle in pushes:
        sel = t >= t0 - 1e-9
        th[sel] = push_sign * _push_response(t[sel], t0, peak, counter, settle)
    tau = np.where(np.arange(t.size) % 2, tau_amp, -tau_amp)
    d1 = np.full_like(t, 1e-7)
    for t0, *_ in pushes:
        d1[np.round((t - t0) / H) == 50] = d1_peak  # the peak 0.05 s after the push start
    z = np.zeros_like(t)
    return {
        "time": t,
        "plant.theta1": th,
        "plant.dtheta1": np.gradient(th, t),
        "plant.dtheta2": z,
        "controller.tau": tau,
        "observer.d1_hat": d1,
        "observer.d2_hat": z,
        "plant.d1": z,
    }


def test_per_push_metrics_by_hand():
    """One push at 10 s: 0.01 rad for 1.5 s, -0.004 rad for 1.5 s, then 5e-4 rad: every number is known.

    peak 0.01 at 10.001 s; settled at 13 s (first sample below 1e-3); 2 crossings (+, -, +) beyond the
    1e-4 band; swing along 0.01, against 0.004, ratio 0.4; ISE over the 9 s window =
    0.01^2 1.5 + 0.004^2 1.5 + (5e-4)^2 6 = 1.755e-4 (up to the trapezoid's half samples at the jumps)."""
    case = Case("paper-torque", True, (10.0,), stop_time=20.0)
    m = run_metrics(_run(20.0, [(10.0, 0.01, 0.004, 3.0)], 0.05), case)
    (p,) = m["pushes"]
    assert p["window"] == pytest.approx(9.0)
    assert p["peak_abs_theta1"] == 0.01 and p["peak_at"] == pytest.approx(10.001, abs=1e-9)
    assert p["settling_time"] == pytest.approx(3.0, abs=1e-9)
    assert p["settling_by_tol"]["0.0005"] is None  # 5e-4 is not below 5e-4
    assert p["settling_by_tol"]["0.005"] == pytest.approx(
        1.5, abs=1e-9
    )  # the -0.004 part is below 5e-3
    assert p["crossings_theta1"] == 2
    assert (p["swing_along"], p["swing_against"]) == (0.01, 0.004) and p[
        "swing_ratio"
    ] == pytest.approx(0.4)
    assert p["ise_theta1"] == pytest.approx(1e-4 * 1.5 + 1.6e-5 * 1.5 + 2.5e-7 * 6.0, rel=2e-3)
    assert p["dtau_std"] == pytest.approx(0.1, rel=1e-3) and p["tau_tv"] == pytest.approx(
        0.1 * (9000 - 1), rel=1e-9
    )
    assert p["peak_abs_d1_hat"] == 0.1 and p["peak_d1_hat_at"] == pytest.approx(10.05, abs=1e-9)
    assert m["d1_hat_quiet"] == pytest.approx(1e-7) and m["d2_hat_quiet"] == 0.0
    assert m["fell_at"] is None and m["recovered"] is True and m["final_window_abs_theta1"] == 5e-4


def test_swing_is_measured_along_the_push_direction():
    """A negative push: the excursion along the push is the negative one."""
    case = Case("paper-torque", True, (10.0,), stop_time=20.0, magnitude=-0.5)
    m = run_metrics(_run(20.0, [(10.0, 0.01, 0.004, 3.0)], 0.05, push_sign=-1.0), case)
    p = m["pushes"][0]
    assert (p["swing_along"], p["swing_against"]) == (0.01, 0.004)
    m = run_metrics(
        _run(20.0, [(10.0, 0.01, 0.004, 3.0)], 0.05, push_sign=-1.0),
        Case("paper-torque", True, (10.0,), stop_time=20.0),
    )  # read with a positive push
    p = m["pushes"][0]
    assert (p["swing_along"], p["swing_against"]) == (0.004, 0.01) and p[
        "swing_ratio"
    ] == pytest.approx(2.5)


def test_window_is_cut_at_the_next_push_and_the_quiet_level_excludes_pushes():
    case = Case("paper-torque", True, (10.0, 12.0), stop_time=20.0)
    res = _run(20.0, [(10.0, 0.01, 0.004, 1.0), (12.0, 0.01, 0.004, 1.0)], 0.05)
    res["observer.d1_hat"][round(11.5 / H)] = 0.5  # inside 2 s after the first push: not quiet
    res["observer.d1_hat"][round(6.0 / H)] = 3e-6  # quiet part (t >= 5 s, away from the pushes)
    res["observer.d1_hat"][round(4.0 / H)] = 1.0  # before 5 s: not quiet
    m = run_metrics(res, case)
    assert [p["window"] for p in m["pushes"]] == pytest.approx([2.0, 8.0])
    assert m["d1_hat_quiet"] == pytest.approx(3e-6)


@pytest.mark.parametrize(
    "change,recovered",
    [
        (None, True),
        (
            ("theta1", 19.5, 0.019),
            True,
        ),  # below the 0.02 rad recovery tolerance over the last second
        (("theta1", 19.5, 0.021), False),
        (("theta1", 18.5, 0.5), True),  # before the last second: does not count
        (("theta1", 15.0, 1.6), False),  # fell (|theta1| >= pi/2) even if it came back
        (("theta1", 12.0, np.nan), False),  # a non-finite sample anywhere
        (("stop", 19.0, None), False),  # the run did not reach its stop time
    ],
)
def test_recovered_criterion_of_the_bisection(change, recovered):
    case = Case("paper-torque", True, (10.0,), stop_time=20.0)
    res = _run(20.0, [(10.0, 0.01, 0.004, 3.0)], 0.05)
    if change and change[0] == "theta1":
        res["plant.theta1"][round(change[1] / H)] = change[2]
    elif change:
        n = round(change[1] / H) + 1
        res = {k: v[:n] for k, v in res.items()}
    m = run_metrics(res, case)
    assert m["recovered"] is recovered
    if change and change[2] == 1.6:
        assert m["fell_at"] == pytest.approx(15.0)


# -- the bisection --------------------------------------------------------------------------------


class _ThresholdRunner:
    """Recovers iff the push magnitude is at most ``threshold``; counts the runs."""

    def __init__(self, threshold):
        self.threshold = threshold
        self.cases = []

    def run(self, case, keep=False):
        self.cases.append(case)
        ok = case.magnitude <= self.threshold
        return SimpleNamespace(
            metrics={
                "recovered": ok,
                "fell_at": None if ok else 12.0,
                "peak_abs_theta1": case.magnitude,
            }
        )


def test_bisection_by_hand():
    """Threshold 1.3 N.m: doubling 0.5 (ok), 1 (ok), 2 (fails); bisection of [1, 2] seven times:
    1.5 F, 1.25 ok, 1.375 F, 1.3125 F, 1.28125 ok, 1.296875 ok, 1.3046875 F -> [1.296875, 1.3046875]."""
    r = _ThresholdRunner(1.3)
    b = bisect_push(r, "paper-torque", "DO-STW", 7)
    assert [x["magnitude"] for x in b["tried"]] == [
        0.5,
        1.0,
        2.0,
        1.5,
        1.25,
        1.375,
        1.3125,
        1.28125,
        1.296875,
        1.3046875,
    ]
    assert (b["largest_recovered"], b["smallest_failed"]) == (1.296875, 1.3046875)
    assert b["smallest_failed"] - b["largest_recovered"] == 1.0 / 2**7
    assert b["at_largest"]["magnitude"] == 1.296875 and b["at_largest"]["recovered"] is True
    c = r.cases[0]
    assert (c.preset, c.observer, c.times, c.stop_time) == ("paper-torque", True, (10.0,), 20.0)
    assert (
        bisect_push(_ThresholdRunner(1.3), "levant-acceleration", "STW", 2)["largest_recovered"]
        == 1.25
    )


def test_bisection_edges():
    b = bisect_push(
        _ThresholdRunner(0.1), "paper-torque", "STW", 3
    )  # fails at the first magnitude, 0.5
    assert [x["magnitude"] for x in b["tried"]] == [
        0.5,
        0.25,
        0.125,
        0.0625,
    ]  # bisection of [0, 0.5]
    assert (b["largest_recovered"], b["smallest_failed"]) == (0.0625, 0.125)
    b = bisect_push(_ThresholdRunner(0.01), "paper-torque", "STW", 2)  # nothing recovers
    assert (b["largest_recovered"], b["smallest_failed"], b["at_largest"]) == (0.0, 0.125, None)
    b = bisect_push(_ThresholdRunner(1e9), "paper-torque", "STW", 3)  # never fails up to 64 N.m
    assert b["largest_recovered"] == 64.0 and b["smallest_failed"] is None
    assert [x["magnitude"] for x in b["tried"]] == [0.5, 1, 2, 4, 8, 16, 32, 64]


# -- the sweep's success rule ---------------------------------------------------------------------


def test_sweep_success_rule_by_hand():
    """Success: |theta1| < tol from some time after the end of the last event to the end, held >= hold."""
    from iwip_fmu.orchestration.studies.sweep.runner import last_event_time, success_of

    sc = Scenario(
        "x",
        stop_time=10.0,
        pulses=(Pulse("plant.d1", 2.0, 0.5, 1.0), Pulse("plant.d1", 5.0, 0.05, 1.0)),
        changes=(Change(3.0, "plant.b_visc", 0.1),),
    )
    assert last_event_time(sc) == pytest.approx(5.05)
    assert last_event_time(Scenario("y"), 0.25) == 0.25
    t = _grid(10.0)
    th = np.where(
        t < 7.0 - 1e-12, 0.5, 0.05
    )  # returns below 0.1 at 7 s: 1.95 s after 5.05 s, held 3 s
    r = success_of({"time": t, "plant.theta1": th}, sc, 0.1, 3.0)
    assert r["success"] is True and r["recovery_time"] == pytest.approx(1.95, abs=1e-9)
    assert r["peak_abs_theta1_after_last_event"] == 0.5
    assert success_of({"time": t, "plant.theta1": th}, sc, 0.1, 3.001)["success"] is False
    assert success_of({"time": t, "plant.theta1": th}, sc, 0.04, 0.0)["success"] is False
    th2 = th.copy()
    th2[round(4.0 / H)] = 5.0  # before the last event ends: not counted in the peak
    assert (
        success_of({"time": t, "plant.theta1": th2}, sc, 0.1, 3.0)[
            "peak_abs_theta1_after_last_event"
        ]
        == 0.5
    )
    th2[round(9.0 / H)] = -0.2  # a late excursion: the return moves to 9.001 s, held < 1 s
    r = success_of({"time": t, "plant.theta1": th2}, sc, 0.1, 1.0)
    assert r["success"] is False and r["recovery_time"] is None


# -- a claim verdict end to end --------------------------------------------------------------------


def test_claim_verdicts_end_to_end_from_hand_built_runs():
    """Two runs, equal timing (pushes at 10 s and 20.5 s), built so that every claim's numbers are
    known: STW peaks 0.01, counter-swings 0.004 and settles in 3 s; DO-STW peaks 0.008,
    counter-swings 0.001 and settles in 1 s; tau alternates +-0.1 (STW) and +-0.05 (DO-STW);
    DO-STW's d1_hat peaks at 0.1 N.m 0.05 s after each push (quiet level 1e-7), d2_hat stays 0.

    By hand: C1 1 s < 3 s HOLDS; C2 (2 crossings, 0.125) < (2, 0.4) HOLDS; C3 0.008 < 0.01 HOLDS;
    C4 std 0.1 < 0.2 HOLDS; C5a 0.1 >= 10 x 1e-7 at 0.05 s HOLDS; C5b peak 0 < 1e-6 DOES NOT HOLD."""
    stw = Case("paper-torque", False, (10.0, 20.5), stop_time=30.0)
    do = Case("paper-torque", True, (10.0, 20.5), stop_time=30.0)
    ms = run_metrics(_run(30.0, [(10.0, 0.01, 0.004, 3.0), (20.5, 0.01, 0.004, 3.0)], 0.1), stw)
    md = run_metrics(_run(30.0, [(10.0, 0.008, 0.001, 1.0), (20.5, 0.008, 0.001, 1.0)], 0.05), do)
    assert [p["settling_time"] for p in md["pushes"]] == pytest.approx([1.0, 1.0], abs=1e-9)
    assert [p["swing_ratio"] for p in md["pushes"]] == pytest.approx([0.125, 0.125])
    v = claim_verdicts(ms, md)
    assert {k: x["verdict"] for k, x in v.items()} == {
        "C1": HOLDS,
        "C2": HOLDS,
        "C3": HOLDS,
        "C4": HOLDS,
        "C5a": HOLDS,
        "C5b": FAILS,
    }
    assert "push 1: 1 s vs 3 s" in v["C1"]["detail"]
    # the same runs swapped: every comparative claim flips
    w = claim_verdicts(md, ms)
    assert [w[c]["verdict"] for c in ("C1", "C2", "C3", "C4")] == [FAILS] * 4
    # DO-STW worse at the second push only: MIXED
    md2 = run_metrics(_run(30.0, [(10.0, 0.008, 0.001, 1.0), (20.5, 0.012, 0.006, 4.0)], 0.05), do)
    v2 = claim_verdicts(ms, md2)
    assert [v2[c]["verdict"] for c in ("C1", "C2", "C3")] == [MIXED] * 3
    assert v2["C1"]["per_push"] == [True, False]
