"""The pure update functions of the controller and the observer (``controller_update``, ``observer_update``).

The classes hold the state and call these functions; the tests check the functions against
hand-computed values of the equations and against the classes sample by sample.
"""

from __future__ import annotations

import math

import pytest

from iwip_fmu.model.controller import (
    PRESETS,
    ControllerConfig,
    STWController,
    STWGains,
    controller_update,
    desired_trajectory_printed,
    sliding_variable_printed,
)
from iwip_fmu.model.observer import DisturbanceObserver, ObserverConfig, observer_update
from iwip_fmu.model.params import DEFAULT
from iwip_fmu.model.plant import Plant, PlantConfig

pytestmark = pytest.mark.core

H = 1e-3


def _by_hand(w, theta1, dtheta1, dtheta2, d1, cfg, printed22=False, printed28=False):
    """(13), (21)-(22), (28), (26)-(27), (8)-(10) written out for the torque reading."""
    p, g = cfg.params, cfg.gains
    z1 = (p.I + p.i2) * dtheta1 + p.i2 * dtheta2
    dz1 = p.m0 * p.g * math.sin(theta1) + d1
    th1d = -math.atan(z1)
    dth1d = (1.0 if printed22 else -1.0) * dz1 / (1.0 + z1 * z1)
    e = th1d - theta1
    sigma = (e if printed28 else dth1d - dtheta1) + g.alpha1 * e
    s = math.copysign(1.0, sigma)
    v = -g.k1 * math.sqrt(abs(sigma)) * s + w
    beta = p.i2 * (p.m0 * p.g * math.sin(theta1) + d1) / (p.I + p.i2)
    return w - H * g.k2 * s, v + beta, sigma, th1d


@pytest.mark.parametrize("printed22,printed28", [(False, False), (True, False), (False, True)])
def test_controller_update_matches_the_equations(printed22, printed28):
    cfg = ControllerConfig(STWGains(1.2, 0.15, 0.1, "torque"), DEFAULT, use_observer=True)
    kw = {}
    if printed22:
        kw["desired_rate"] = desired_trajectory_printed
    if printed28:
        kw["sliding"] = sliding_variable_printed
    got = controller_update(0.01, (0.05, -0.1, 2.0), (0.02, 0.0), cfg, H, **kw)
    want = _by_hand(0.01, 0.05, -0.1, 2.0, 0.02, cfg, printed22, printed28)
    assert got == pytest.approx(want, rel=1e-12, abs=1e-15)


def test_controller_update_ignores_estimates_without_observer_and_clamps():
    cfg = ControllerConfig(PRESETS["paper-torque"], DEFAULT, use_observer=False, tau_max=0.01)
    a = controller_update(0.0, (0.05, 0.0, 0.0), (5.0, -3.0), cfg, H)
    b = controller_update(0.0, (0.05, 0.0, 0.0), (0.0, 0.0), cfg, H)
    assert a == b
    free = controller_update(
        0.0, (0.05, 0.0, 0.0), (0.0, 0.0), ControllerConfig(PRESETS["paper-torque"]), H
    )
    assert abs(free[1]) > 0.01 and a[1] == math.copysign(0.01, free[1])


def test_printed_readings_differ_from_the_corrected_ones():
    assert desired_trajectory_printed(0.3, 0.2) == (-math.atan(0.3), 0.2 / 1.09)
    assert sliding_variable_printed(0.1, 5.0, 0.3, -7.0, 0.5) == pytest.approx(0.2 + 0.5 * 0.2)


@pytest.mark.parametrize("preset", list(PRESETS))
@pytest.mark.parametrize("tau_lag", [0, 1])
def test_classes_are_the_pure_functions_with_state(preset, tau_lag):
    """A closed loop with the classes and the same loop with the functions: identical floats."""
    ccfg = ControllerConfig(PRESETS[preset], DEFAULT, use_observer=True)
    ocfg = ObserverConfig(phi=5.0, tau_lag=tau_lag)
    ctrl, obs = STWController(ccfg), DisturbanceObserver(ocfg)
    w, state = 0.0, None
    p1, p2 = Plant(PlantConfig(), (0.05, 0, 0, 0)), Plant(PlantConfig(), (0.05, 0, 0, 0))
    tau1 = tau2 = 0.0
    for k in range(3000):
        d1 = 0.5 if 1000 <= k < 1050 else 0.0
        y1, y2 = p1.step(tau1, d1, 0.0, H), p2.step(tau2, d1, 0.0, H)
        dh1 = obs.step(y1[0], y1[1], y1[3], tau1, H)
        tau1 = ctrl.step(y1[0], y1[1], y1[3], dh1[0], dh1[1], H)
        state, dh2 = observer_update(state, (y2[0], y2[1], y2[3]), tau2, ocfg, H)
        w, tau2, sigma, th1d = controller_update(w, (y2[0], y2[1], y2[3]), dh2, ccfg, H)
        assert (tau1, ctrl.sigma, ctrl.theta1d, dh1) == (tau2, sigma, th1d, dh2)
        assert (obs.d1_hat, obs.d2_hat) == dh2
    assert abs(tau1) > 0.0 and max(abs(x) for x in dh1) > 0.0


def test_observer_update_first_sample_and_lag():
    cfg = ObserverConfig(phi=5.0, tau_lag=1)
    st, dh = observer_update(
        None, (0.0, 0.0, 0.0), 1.0, cfg, H
    )  # no previous sample: zero acceleration
    gain = -math.expm1(-5.0 * H)
    assert dh == (0.0, 0.0)  # the lagged tau (0) is used, not the 1.0 that just arrived
    st, dh = observer_update(st, (0.0, 0.0, 0.0), 1.0, cfg, H)
    assert dh == pytest.approx((0.0, -gain))  # d2 = i2 (dd1 + dd2) - tau with tau = 1
    st0, dh0 = observer_update(None, (0.0, 0.0, 0.0), 1.0, ObserverConfig(phi=5.0, tau_lag=0), H)
    assert dh0 == pytest.approx((0.0, -gain))
