"""Per-push metrics of the comparison (``studies.compare.metrics``) on synthetic signals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from iwip_fmu.orchestration.studies.compare import (
    Case,
    hysteresis_crossings,
    in_window,
    run_metrics,
)

pytestmark = pytest.mark.core

H = 1e-3


def test_hysteresis_crossings():
    t = np.linspace(0, 1, 1001)
    assert hysteresis_crossings(np.sin(2 * np.pi * 3 * t), 0.1) == 5
    assert (
        hysteresis_crossings(1e-5 * np.sin(2 * np.pi * 50 * t), 1e-4) == 0
    )  # chatter inside the band
    assert hysteresis_crossings(np.array([1.0, 0.05, -0.05, 0.05, -1.0]), 0.1) == 1
    assert hysteresis_crossings(np.array([]), 0.1) == 0


def test_in_window_is_half_open():
    t = np.arange(0, 21) * 0.5
    assert list(t[in_window(t, 2.0, 4.0)]) == [2.0, 2.5, 3.0, 3.5]


def _run(theta1, tau=None, d1_hat=None, stop=20.0):
    t = np.arange(round(stop / H) + 1) * H
    th = theta1(t)
    z = np.zeros_like(t)
    return {
        "time": t,
        "plant.theta1": th,
        "plant.dtheta1": np.gradient(th, t),
        "plant.dtheta2": z,
        "controller.tau": tau(t) if tau else z,
        "observer.d1_hat": d1_hat(t) if d1_hat else z,
        "observer.d2_hat": z,
        "plant.d1": z,
    }


def test_decaying_oscillation_after_a_push():
    """theta1 = A exp(-(t - 10)/tc) sin(w (t - 10)) after t = 10: peak, settling and crossings known in closed form."""
    A, tc, w = 0.02, 0.5, 2 * np.pi  # period 1 s

    def theta1(t):
        s = np.clip(t - 10.0, 0.0, None)
        return np.where(t >= 10.0, A * np.exp(-s / tc) * np.sin(w * s), 0.0)

    case = Case("paper-torque", True, (10.0,), stop_time=20.0)
    m = run_metrics(
        _run(theta1, d1_hat=lambda t: np.where((t >= 10.0) & (t < 10.05), 0.1, 1e-9)), case
    )
    (p,) = m["pushes"]
    # peak of A e^(-s/tc) sin(w s): tan(w s) = w tc
    s_pk = math.atan(w * tc) / w
    assert p["peak_abs_theta1"] == pytest.approx(
        A * math.exp(-s_pk / tc) * math.sin(w * s_pk), rel=1e-5
    )
    assert p["peak_at"] == pytest.approx(10.0 + s_pk, abs=H)
    # settling below 1e-3 rad: after the last |theta1| >= 1e-3, bounded by the envelope's crossing
    s_env = tc * math.log(A / 1e-3)
    assert s_env - 0.5 < p["settling_time"] <= s_env + H
    # zero crossings every half period while the envelope exceeds the 1e-4 band
    n_expected = int(tc * math.log(A / 1e-4) / 0.5)
    assert abs(p["crossings_theta1"] - n_expected) <= 1
    assert p["swing_along"] == pytest.approx(p["peak_abs_theta1"])
    assert 0.0 < p["swing_ratio"] < 1.0  # the counter-swing is one half period of decay smaller
    assert p["peak_abs_d1_hat"] == 0.1 and p["peak_d1_hat_at"] == 10.0
    assert m["d1_hat_quiet"] == pytest.approx(1e-9)
    assert m["fell_at"] is None and m["recovered"] is True


def test_never_above_tolerance_settles_at_once_and_not_settled_is_none():
    case = Case("paper-torque", False, (10.0,), stop_time=20.0)
    m = run_metrics(_run(lambda t: np.full_like(t, 1e-4)), case)
    assert m["pushes"][0]["settling_time"] == 0.0
    m = run_metrics(_run(lambda t: np.where(t >= 10.0, 0.01, 0.0)), case)
    assert (
        m["pushes"][0]["settling_time"] is None and m["recovered"] is True
    )  # 0.01 < 0.02 recovery tolerance
    assert m["pushes"][0]["settling_by_tol"]["0.005"] is None


def test_fall_and_torque_smoothness():
    case = Case("paper-torque", False, (10.0,), stop_time=20.0)
    m = run_metrics(
        _run(
            lambda t: np.where(t >= 12.0, 2.0, 0.0),
            tau=lambda t: np.where(np.arange(t.size) % 2, 0.1, -0.1),
        ),
        case,
    )
    assert m["fell_at"] == pytest.approx(12.0) and m["recovered"] is False
    p = m["pushes"][0]
    assert p["dtau_std"] == pytest.approx(
        0.2, rel=1e-3
    )  # alternating +-0.1: |diff| = 0.2 always, mean ~ 0
    assert p["tau_tv"] == pytest.approx(0.2 * (9.0 / H - 1), rel=1e-6)
