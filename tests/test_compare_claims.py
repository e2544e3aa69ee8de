"""Claim verdicts of the comparison (``studies.compare.claims``) on hand-made metrics."""

from __future__ import annotations

import pytest

from iwip_fmu.orchestration.studies.compare import (
    CLAIMS,
    FAILS,
    HOLDS,
    MIXED,
    NA,
    better,
    c1_tolerance_rows,
    claim_verdicts,
    verdict_of,
)

pytestmark = pytest.mark.core


def _push(settle, peak, dstd=0.01, cross=2, ratio=0.5, d1=0.1, d2=0.0, t=10.0):
    return {
        "time": t,
        "settling_time": settle,
        "peak_abs_theta1": peak,
        "ise_theta1": peak**2,
        "crossings_theta1": cross,
        "crossings_dtheta1": cross,
        "swing_ratio": ratio,
        "swing_along": 1.0,
        "swing_against": ratio,
        "dtau_std": dstd,
        "tau_tv": 10 * dstd,
        "peak_abs_d1_hat": d1,
        "peak_d1_hat_at": t + 0.05,
        "peak_abs_d2_hat": d2,
        "peak_d2_hat_at": t + 0.05,
        "settling_by_tol": {"0.0005": settle, "0.002": settle, "0.005": settle},
    }


def test_better_and_verdict_rule():
    assert better(1.0, 2.0) and not better(2.0, 1.0) and not better(1.0, 1.0)
    assert (
        better(5.0, None) and not better(None, 5.0) and not better(None, None)
    )  # None = not settled = worst
    assert (
        verdict_of([True, True]) == HOLDS
        and verdict_of([False, False]) == FAILS
        and verdict_of([True, False]) == MIXED
    )
    assert verdict_of([]) == FAILS


def test_claim_verdicts_rules():
    stw = {
        "fell_at": None,
        "dtau_std": 0.02,
        "d1_hat_quiet": 1e-6,
        "d2_hat_quiet": 1e-17,
        "pushes": [_push(None, 0.01), _push(5.0, 0.01, t=20.5)],
    }
    do = {
        "fell_at": None,
        "dtau_std": 0.01,
        "d1_hat_quiet": 1e-6,
        "d2_hat_quiet": 1e-17,
        "pushes": [
            _push(2.0, 0.02, dstd=0.005, ratio=0.4),
            _push(6.0, 0.005, dstd=0.02, cross=3, d2=1e-16, t=20.5),
        ],
    }
    v = claim_verdicts(stw, do)
    assert set(v) == {cid for cid, _ in CLAIMS}
    assert v["C1"]["verdict"] == MIXED and v["C1"]["per_push"] == [
        True,
        False,
    ]  # None = not settled = worst
    assert "push 1: 2 s vs > 9 s (not settled)" in v["C1"]["detail"]
    assert v["C2"]["per_push"] == [True, False]  # (2, 0.4) < (2, 0.5); (3, .) > (2, .)
    assert v["C3"]["per_push"] == [False, True]
    assert v["C4"]["per_push"] == [True, False]
    assert v["C5a"]["verdict"] == HOLDS
    assert v["C5b"]["verdict"] == FAILS  # 1e-16 N.m is rounding, below the 1e-6 N.m floor
    fallen = dict(do, fell_at=1.2)
    assert {x["verdict"] for x in claim_verdicts(stw, fallen).values()} == {NA}


def test_c5_peak_must_come_soon_after_the_push_and_stand_out():
    stw = {"fell_at": None, "pushes": [_push(1.0, 0.01)]}
    late = _push(1.0, 0.01)
    late["peak_d1_hat_at"] = 10.0 + 0.05 + 0.2  # 0.2 s after the push end: too late
    do = {"fell_at": None, "d1_hat_quiet": 1e-6, "pushes": [late]}
    assert claim_verdicts(stw, do)["C5a"]["verdict"] == FAILS
    do = {
        "fell_at": None,
        "d1_hat_quiet": 0.02,
        "pushes": [_push(1.0, 0.01, d1=0.1)],
    }  # 0.1 < 10 x 0.02
    assert claim_verdicts(stw, do)["C5a"]["verdict"] == FAILS


def test_c1_tolerance_rows_reevaluate_c1():
    pushes_s = [_push(3.0, 0.01), _push(3.0, 0.01, t=20.5)]
    pushes_d = [_push(2.0, 0.01), _push(4.0, 0.01, t=20.5)]
    data = {"main": {}}
    for preset in ("paper-torque", "levant-acceleration"):
        for timing in ("paper", "equal"):
            data["main"][f"{preset}|{timing}|STW"] = {"metrics": {"pushes": pushes_s}}
            data["main"][f"{preset}|{timing}|DO-STW"] = {"metrics": {"pushes": pushes_d}}
    rows = c1_tolerance_rows(data)
    assert len(rows) == 2 * 2 * 4
    assert {r[3] for r in rows} == {MIXED}
    assert [r[2] for r in rows[:4]] == ["0.0005", "0.001 (default)", "0.002", "0.005"]
    assert rows[0][4] == "2 vs 3; 4 vs 3"
