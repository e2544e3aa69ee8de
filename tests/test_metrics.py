"""The one settling/recovery implementation (metrics.settling_time, metrics.recovery) and its
agreement with compute_metrics."""

from __future__ import annotations

import numpy as np
import pytest

from iwip_fmu.orchestration.metrics import Recovery, compute_metrics, recovery, settling_time

pytestmark = pytest.mark.core

T = np.arange(11) * 0.1  # 0.0 .. 1.0 s


def test_settling_time_is_the_return_after_the_last_excursion():
    y = np.array([0, 0, 5, -5, 5, 0.5, 0.2, 0.1, 0.0, 0.0, 0.0])
    assert settling_time(T, y, 0.2, 1.0) == pytest.approx(0.5 - 0.2)
    assert settling_time(T, y, 0.2, 0.15) == pytest.approx(0.7 - 0.2)
    # the sign does not matter (|y|)
    assert settling_time(T, -y, 0.2, 0.15) == settling_time(T, y, 0.2, 0.15)


def test_settling_time_none_when_not_settled_or_no_sample_after_t0():
    y = np.array([0, 0, 5, 0, 0, 0, 0, 0, 0, 0, 2.0])
    assert settling_time(T, y, 0.0, 1.0) is None  # last sample outside
    assert settling_time(T, np.zeros(11), 2.0, 1.0) is None  # nothing after t0
    assert settling_time(T, np.zeros(11), 0.3, 1.0) == pytest.approx(0.0)


def test_nan_counts_as_outside():
    y = np.zeros(11)
    y[6] = np.nan
    assert settling_time(T, y, 0.0, 1.0) == pytest.approx(0.7)
    y[-1] = np.nan
    assert settling_time(T, y, 0.0, 1.0) is None


def test_recovery_needs_the_hold_time():
    y = np.array([0, 0, 5, 5, 5, 5, 0, 0, 0, 0, 0.0])
    r = recovery(T, y, 0.2, 1.0, hold=0.4)
    assert isinstance(r, Recovery)
    assert r.success and r.recovery_time == pytest.approx(0.4) and r.peak == 5.0
    r = recovery(T, y, 0.2, 1.0, hold=0.45)  # returns at 0.6, ends at 1.0: held 0.4 s only
    assert not r.success and r.recovery_time is None and r.peak == 5.0
    assert recovery(T, y, 5.0, 1.0, hold=0.0) == Recovery(False, None, None)
    y[-1] = 3.0
    assert recovery(T, y, 0.2, 1.0, hold=0.0) == Recovery(False, None, 5.0)


def test_compute_metrics_uses_the_same_settling_time():
    rng = np.random.default_rng(3)
    t = np.arange(500) * 1e-3
    for _ in range(50):
        th = rng.normal(0, 2e-3, t.size) * np.exp(-t / rng.uniform(0.01, 0.3))
        ev = sorted(rng.uniform(0, 0.4, rng.integers(0, 3)))
        m = compute_metrics({"time": t, "plant.theta1": th}, ev)
        t_ref = ev[-1] if ev else 0.0
        assert m["settling_time"] == settling_time(t, th, t_ref, 1e-3)
        if m["settling_time"] is not None:
            assert m["settled_at"] - t_ref == m["settling_time"]
