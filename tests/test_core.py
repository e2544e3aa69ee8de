"""Core (FMI-free) unit tests against analytic cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iwip_fmu.model.controller import (
    PRESETS,
    ControllerConfig,
    STWController,
    STWGains,
    alpha_beta,
    desired_trajectory,
    levant_gains,
    super_twisting,
)
from iwip_fmu.model.events import Pulse, pulse_table, pulse_value
from iwip_fmu.model.observer import DisturbanceObserver, ObserverConfig
from iwip_fmu.model.params import DEFAULT, IWIPParams, ParameterError
from iwip_fmu.model.plant import Plant, PlantConfig, derivatives, energy, quantise, rk4_step
from iwip_fmu.reference import LoopConfig, drift_rate_bound, simulate

pytestmark = pytest.mark.core
P = DEFAULT
H = 1e-3


def run_plant(x0, n, tau=0.0, d1=0.0, d2=0.0, cfg=PlantConfig()):
    x = x0
    for _ in range(n):
        x = rk4_step(x, tau, d1, d2, H, cfg)
    return x


def test_derived_constants():
    assert P.I == pytest.approx(P.m * P.l**2 + P.M * P.L**2 + P.i1, rel=1e-15)
    assert P.m0 == pytest.approx(P.m * P.l + P.M * P.L, rel=1e-15)
    assert P.I == pytest.approx(0.04476193, rel=1e-6)


def test_upright_equilibrium_is_exact_and_unstable():
    assert run_plant((0.0, 0.0, 0.0, 0.0), 1000) == (0.0, 0.0, 0.0, 0.0)
    assert abs(run_plant((1e-6, 0.0, 0.0, 0.0), 2000)[0]) > 1e-4  # exponential growth


def test_hanging_equilibrium_and_small_oscillation():
    x = run_plant((math.pi, 0.0, 0.0, 0.0), 10_000)
    assert abs(x[0] - math.pi) < 1e-9 and abs(x[1]) < 1e-9
    # small swing about the hanging position: period 2 pi / sqrt(m0 g / I)
    w = math.sqrt(P.m0 * P.g / P.I)
    n = round(2 * math.pi / w / H)
    x = run_plant((math.pi + 1e-4, 0.0, 0.0, 0.0), n)
    assert x[0] - math.pi == pytest.approx(1e-4 * math.cos(w * n * H), abs=2e-8)


def test_small_angle_linearisation():
    """Linear model theta1'' = m0 g theta1 / I gives theta1 = eps cosh(lambda t)."""
    eps, n = 1e-7, 500
    lam = math.sqrt(P.m0 * P.g / P.I)
    x = run_plant((eps, 0.0, 0.0, 0.0), n)
    assert x[0] == pytest.approx(eps * math.cosh(lam * n * H), rel=1e-9)
    assert x[1] == pytest.approx(eps * lam * math.sinh(lam * n * H), rel=1e-9)
    # the wheel does not move relative to the body without torque: theta2'' = -theta1''
    assert x[3] == pytest.approx(-x[1], rel=1e-12)


def test_energy_conserved_without_torque():
    x0 = (1.0, 0.3, 0.0, 2.0)
    e0 = energy(x0, P)
    x = x0
    worst = 0.0
    for _ in range(10):
        x = run_plant(x, 1000)
        worst = max(worst, abs(energy(x, P) - e0) / abs(e0))
    assert worst < 1e-8


def test_constant_torque_gives_wheel_momentum_ramp():
    """Second row of (12): i2 (theta1'' + theta2'') = tau, so i2 (w1 + w2) = tau t."""
    tau, n = 0.02, 3000
    x = run_plant((0.1, 0.0, 0.0, 0.0), n, tau=tau)
    assert P.i2 * (x[1] + x[3]) == pytest.approx(tau * n * H, rel=1e-11)


def test_disturbances_enter_as_in_eq29():
    """d1 alone changes the total momentum z1 at rate m0 g sin(theta1) + d1."""
    dx = derivatives((0.0, 0.0, 0.0, 0.0), 0.0, 0.3, 0.0, P)
    assert (P.I + P.i2) * dx[1] + P.i2 * dx[3] == pytest.approx(0.3, rel=1e-12)
    dx = derivatives((0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.3, P)
    assert P.i2 * (dx[1] + dx[3]) == pytest.approx(0.3, rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(
    th1=st.floats(-1.5, 1.5),
    w1=st.floats(-5, 5),
    w2=st.floats(-300, 300),
    u=st.floats(-100, 100),
    d1=st.floats(-1, 1),
    d2=st.floats(-0.1, 0.1),
)
def test_torque_law_linearises_the_wheel(th1, w1, w2, u, d1, d2):
    """(8)-(10): tau = alpha u + beta with exact estimates gives theta2'' = u (collocated PFL)."""
    alpha, beta = alpha_beta(th1, P, d1, d2)
    assert alpha == pytest.approx(P.i2 * P.I / (P.I + P.i2), rel=1e-15)
    dx = derivatives((th1, w1, 0.0, w2), alpha * u + beta, d1, d2, P)
    assert dx[3] == pytest.approx(u, abs=1e-9 * (1 + abs(u)))


def test_desired_trajectory_derivative_sign():
    """(22) corrected: d/dt(-arctan z1) = -z1'/(1+z1^2), checked by finite differences."""
    z1, dz1, dt = 0.3, 0.7, 1e-7
    th_a, dth = desired_trajectory(z1, dz1)
    th_b, _ = desired_trajectory(z1 + dz1 * dt, dz1)
    assert dth == pytest.approx((th_b - th_a) / dt, rel=1e-6)
    assert dth < 0


def test_super_twisting_reaches_sigma_zero_in_finite_time():
    """sigma' = v + rho(t), |rho'| <= C: STW with Levant's gains converges in finite time."""
    C, h = 0.5, 1e-4
    k1, k2 = 1.5 * math.sqrt(C), 1.1 * C
    sigma, w = 1.0, 0.0
    trace = []
    for k in range(200_000):
        v, w = super_twisting(sigma, w, k1, k2, h)
        sigma += h * (v + 0.5 * math.sin(k * h))
        trace.append(abs(sigma))
    trace = np.asarray(trace)
    outside = np.nonzero(trace > 1e-5)[0]
    t_reach = (outside[-1] + 1) * h
    assert t_reach < 15.0  # reached, then stays for the rest of the 20 s
    # an exponential decay would still be far from zero: the tail is at the sampling floor
    assert trace[-50_000:].max() < 1e-5


def test_observer_error_decays_exponentially():
    """Constant d1 balanced by tau keeps theta1 = 0; d1_hat error = c exp(-phi t) (33)."""
    c, phi = 0.05, 5.0
    plant = Plant(PlantConfig(), (0.0, 0.0, 0.0, 0.0))
    obs = DisturbanceObserver(ObserverConfig(phi=phi))
    y = plant.measurement()
    obs.reset(y[1], y[3])
    for k in range(1, 2001):
        y = plant.step(c, c, 0.0, H)
        d1h, d2h = obs.step(y[0], y[1], y[3], c, H)
        if k % 250 == 0:
            assert c - d1h == pytest.approx(c * math.exp(-phi * k * H), rel=1e-6, abs=1e-12)
            assert abs(d2h) < 1e-9


def test_observer_tau_lag_uses_previous_torque():
    obs = DisturbanceObserver(ObserverConfig(tau_lag=1))
    obs.reset(0.0, 0.0, tau=0.0)
    obs.step(0.0, 0.0, 0.0, 1.0, H)  # tau = 1 arrives but the previous (0) is used
    assert obs.d2_hat == pytest.approx(0.0, abs=1e-15)
    obs.step(0.0, 0.0, 0.0, 1.0, H)
    assert obs.d2_hat < 0.0


def test_encoder_quantisation_and_noise_are_seeded():
    assert quantise(0.0011, 4096) == pytest.approx(
        round(0.0011 / (2 * math.pi / 4096)) * 2 * math.pi / 4096
    )
    assert quantise(0.0011, 0) == 0.0011
    cfg = PlantConfig(noise_std=0.01, seed=7, encoder_cpr=1024)
    a = [Plant(cfg, (0.1, 0, 0, 0)).step(0.0, 0, 0, H) for _ in range(2)]
    assert a[0] == a[1]
    assert Plant(PlantConfig(noise_std=0.01, seed=8), (0.1, 0, 0, 0)).step(0, 0, 0, H) != a[0]


def test_measurement_delay():
    cfg = PlantConfig(delay_steps=2)
    plant, ideal = Plant(cfg, (0.1, 0, 0, 0)), Plant(PlantConfig(), (0.1, 0, 0, 0))
    ys = [plant.step(0, 0, 0, H) for _ in range(5)]
    yi = [ideal.measurement()] + [ideal.step(0, 0, 0, H) for _ in range(5)]
    assert ys[2:] == yi[1:4]


@pytest.mark.parametrize(
    "cfg, name",
    [
        (PlantConfig(params=IWIPParams(i2=-1.0)), "i2"),
        (PlantConfig(params=IWIPParams(m=float("nan"))), "m"),
        (PlantConfig(substeps=0), "substeps"),
        (PlantConfig(tau_max=-1.0), "tau_max"),
        (PlantConfig(encoder_cpr=-2), "encoder_cpr"),
    ],
)
def test_bad_plant_parameters_are_named(cfg, name):
    with pytest.raises(ParameterError, match=f"'{name}'"):
        Plant(cfg)


def test_bad_controller_parameters_are_named():
    with pytest.raises(ParameterError, match="'k2'"):
        STWController(ControllerConfig(gains=STWGains(k2=0.0)))
    with pytest.raises(ParameterError, match="'reading'"):
        STWController(ControllerConfig(gains=STWGains(reading="volts")))


def test_pulses_on_the_step_grid():
    table = pulse_table([Pulse("plant.d1", 10.0, 0.05, 0.5)], H)
    assert pulse_value(table, "plant.d1", 9999) == 0.0
    assert pulse_value(table, "plant.d1", 10000) == 0.5
    assert pulse_value(table, "plant.d1", 10049) == 0.5
    assert pulse_value(table, "plant.d1", 10050) == 0.0
    assert pulse_value(table, "plant.d2", 10000) == 0.0


def _tilt(gains, stop=5.0, scheme="gauss-seidel"):
    return simulate(
        LoopConfig(
            controller=ControllerConfig(gains=gains),
            x0=(0.05, 0, 0, 0),
            stop_time=stop,
            scheme=scheme,
        )
    )


def test_printed_gains_fail_in_the_acceleration_reading():
    r = _tilt(STWGains(1.2, 0.15, 0.1, "acceleration"), stop=1.0)
    fall = r["time"][np.argmax(np.abs(r["theta1"]) > 0.5)]
    assert np.abs(r["theta1"]).max() > 0.5 and fall < 0.6


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_presets_stabilise_a_tilt(preset, scheme):
    r = _tilt(PRESETS[preset], stop=10.0, scheme=scheme)
    assert np.abs(r["theta1"]).max() < 0.06
    assert abs(r["theta1"][-1]) < 2e-3


def test_levant_preset_meets_levant_condition_along_a_recovery():
    """k2' = b k2 must exceed the bound C on |d/dt| of the sigma-dynamics drift."""
    g = PRESETS["levant-acceleration"]
    b = P.i2 / (P.I + P.i2)
    assert g == levant_gains(20.0, g.alpha1)
    r = _tilt(g, stop=5.0)
    C_meas = drift_rate_bound(r["theta1"], r["dtheta1"], r["dtheta2"], r["tau"], g, P, H)
    assert 1.0 < C_meas < b * g.k2
    # the printed gains in the torque reading do not meet it: they work with margin to spare in k1
    gp = PRESETS["paper-torque"]
    alpha = P.i2 * P.I / (P.I + P.i2)
    assert b * gp.k2 / alpha < C_meas


def _generic_rk4(x, tau, d1, d2, h, cfg):
    """Textbook RK4 on `derivatives` (the hot-path `rk4_step` is written out in scalars)."""
    from iwip_fmu.model.plant import joint_torque

    def f(s):
        return derivatives(
            s, joint_torque(tau, s[3], cfg.tau_max, cfg.b_visc, cfg.tau_coulomb), d1, d2, cfg.params
        )

    dt = h / cfg.substeps
    for _ in range(cfg.substeps):
        k1 = f(x)
        k2 = f(tuple(a + 0.5 * dt * b for a, b in zip(x, k1)))
        k3 = f(tuple(a + 0.5 * dt * b for a, b in zip(x, k2)))
        k4 = f(tuple(a + dt * b for a, b in zip(x, k3)))
        x = tuple(a + dt / 6 * (p + 2 * q + 2 * r + s) for a, p, q, r, s in zip(x, k1, k2, k3, k4))
    return x


@pytest.mark.parametrize(
    "cfg",
    [PlantConfig(), PlantConfig(substeps=3, tau_max=0.05, b_visc=1e-4, tau_coulomb=2e-3)],
)
def test_scalar_rk4_equals_textbook_rk4(cfg):
    x = y = (0.2, -0.5, 1.0, 30.0)
    for k in range(200):
        tau = 0.1 * math.sin(0.05 * k)
        x = rk4_step(x, tau, 0.01, -0.002, H, cfg)
        y = _generic_rk4(y, tau, 0.01, -0.002, H, cfg)
    assert np.allclose(x, y, rtol=1e-12, atol=1e-13)
