"""The plant's current-controlled DC motor (issue 14): envelope, outputs, bounds, anti-windup."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from iwip_fmu.model.actuator import MOTOR_PRESETS, kt_from_kv
from iwip_fmu.model.controller import PRESETS, ControllerConfig, controller_sample, integral_held
from iwip_fmu.model.params import DEFAULT, ParameterError
from iwip_fmu.model.plant import Plant, PlantConfig, motor_current, motor_torque, rk4_step

pytestmark = pytest.mark.core

NEO = MOTOR_PRESETS["neo550-vesc"]
G0 = DEFAULT.with_(g=1e-12)  # g must be > 0: 1e-12 m/s2 makes gravity negligible (< 1e-13 N.m)


def _wheel_rate_independent(
    tau_cmd: float,
    kt: float,
    R: float,
    V: float,
    I: float,  # noqa: E741
    J: float,
    T: float,
    n: int = 200_000,  # noqa: E741
) -> float:
    """Wheel rate at time T from rest with g = 0, by explicit midpoint integration of the
    relative rate alone (independent of the plant's RK4 on the full state).

    With g = 0 and no disturbance (12) gives ``ddtheta1 = -tau_m / I`` and
    ``ddtheta2 = tau_m / i2 - ddtheta1``, so ``ddtheta2 = tau_m / J`` with ``1/J = 1/i2 + 1/I``.
    """
    a = 1.0 / J
    dt = T / n
    w = 0.0

    def tm(w):
        i = tau_cmd / kt
        hi = min(I, (V - kt * w) / R)
        lo = max(-I, (-V - kt * w) / R)
        return kt * min(max(i, lo), hi)

    for _ in range(n):
        wm = w + 0.5 * dt * a * tm(w)
        w += dt * a * tm(wm)
    return w


def test_envelope_current_then_voltage_limit_against_independent_integration():
    # g ~ 0, constant command far above the limits: current limit, then along the voltage limit
    kt, R, V, I = NEO.kt, NEO.R, NEO.V_max, NEO.I_max  # noqa: E741
    p = G0
    inv = 1.0 / p.i2 + 1.0 / p.I
    cfg = PlantConfig(params=p, max_step=1e-4, motor_kt=kt, motor_R=R, motor_V_max=V, motor_I_max=I)
    plant = Plant(cfg)
    h = 1e-3
    # analytic corner: the current limit holds while (V - kt w)/R >= I, i.e. w <= w_c
    w_c = (V - R * I) / kt
    t_c = w_c / (kt * I * inv)
    free = V / kt
    rates = {}
    for k in range(1, 3001):
        plant.step(5.0, 0.0, 0.0, h)
        rates[k] = plant.x[3]
        if k == round(0.5 * t_c / h):
            # constant acceleration on the current limit: w = kt I inv t
            assert plant.x[3] == pytest.approx(kt * I * inv * k * h, rel=1e-9)
            assert plant.motor_output()[1] == pytest.approx(I, rel=1e-12)
    # beyond the corner the current falls as (V - kt w)/R: exponential approach to V/kt
    tau_e = R / (kt * kt * inv)
    for T in (t_c + 0.2, t_c + 1.0, 3.0):
        k = round(T / h)
        t = k * h
        analytic = free - (free - w_c) * math.exp(-(t - t_c) / tau_e)
        assert rates[k] == pytest.approx(analytic, rel=1e-6)
        assert rates[k] == pytest.approx(
            _wheel_rate_independent(5.0, kt, R, V, I, 1.0 / inv, t, n=20_000), rel=1e-6
        )
    assert rates[3000] < free
    tm, i = plant.motor_output()
    assert i == pytest.approx((V - kt * plant.x[3]) / R, rel=1e-12)
    assert tm == pytest.approx(kt * i, rel=1e-15)


def test_motor_current_clamp_cases():
    kt, R, V, I = 0.01, 0.1, 12.0, 20.0  # noqa: E741
    assert motor_current(0.1, 0.0, kt, R, V, I) == pytest.approx(10.0)  # inside: i* = tau/kt
    assert motor_current(1.0, 0.0, kt, R, V, I) == I  # current limit
    assert motor_current(-1.0, 0.0, kt, R, V, I) == -I
    w = 1100.0  # near the free speed: voltage limit (12 - 11)/0.1 = 10 A
    assert motor_current(1.0, w, kt, R, V, I) == pytest.approx(10.0)
    assert (
        motor_current(-1.0, w, kt, R, V, I) == -I
    )  # braking: (-12 - 11)/0.1 = -230 A, capped at -20 A
    assert motor_current(1.0, w, kt, R, V, 0.0) == pytest.approx(10.0)  # no current limit
    assert motor_current(1.0, w, kt, R, 0.0, I) == I  # no voltage limit
    assert motor_torque(1.0, w, kt, R, V, I) == kt * motor_current(1.0, w, kt, R, V, I)


@pytest.mark.parametrize("preset", ["gimbal-gm4108", "neo550-vesc"])
def test_tau_m_and_i_m_consistent(preset):
    m = MOTOR_PRESETS[preset]
    plant = Plant(PlantConfig(**m.plant_options()), (0.05, 0.0, 0.0, 0.0))
    for k in range(500):
        cmd = 2.0 * math.sin(0.02 * k)
        plant.step(cmd, 0.0, 0.0, 1e-3)
        tm, i = plant.motor_output()
        assert tm == m.kt * i
        assert abs(i) <= m.I_max * (1 + 1e-12) or abs(m.kt * plant.x[3]) > m.V_max
        assert i == motor_current(cmd, plant.x[3], m.kt, m.R, m.V_max, m.I_max)
        if abs(cmd) < 1e-9:
            continue
        assert abs(tm) <= abs(cmd) * (1 + 1e-12) or abs(m.kt * plant.x[3]) > m.V_max


def test_ideal_actuator_tau_m_is_the_saturated_command():
    plant = Plant(PlantConfig(tau_max=0.3))
    assert plant.motor_output() == (0.0, 0.0)
    plant.step(0.7, 0.0, 0.0, 1e-3)
    assert plant.motor_output() == (0.3, 0.0)
    plant.step(-0.1, 0.0, 0.0, 1e-3)
    assert plant.motor_output() == (-0.1, 0.0)


def test_motor_kt_zero_is_bit_identical():
    # every other motor parameter set: with kt = 0 they are unused, the arithmetic is today's
    x = (0.05, 0.1, 0.0, 3.0)
    for extra in ({}, {"b_visc": 1e-4, "tau_coulomb": 2e-3}):
        a = PlantConfig(max_step=1e-3, **extra)
        b = PlantConfig(
            max_step=1e-3, motor_kt=0.0, motor_R=1.0, motor_V_max=12.0, motor_I_max=3.0, **extra
        )
        xa = xb = x
        for k in range(300):
            tau = 0.4 * math.cos(0.05 * k)
            xa = rk4_step(xa, tau, 0.01, 0.0, 1e-3, a)
            xb = rk4_step(xb, tau, 0.01, 0.0, 1e-3, b)
            assert xa == xb  # exact float equality
    # and a motor that never limits changes only by kt*(tau/kt) rounding
    c = PlantConfig(motor_kt=0.5, motor_R=0.0, motor_V_max=0.0, motor_I_max=0.0)
    xc = rk4_step(x, 0.4, 0.0, 0.0, 1e-3, c)
    assert xc == pytest.approx(rk4_step(x, 0.4, 0.0, 0.0, 1e-3, PlantConfig()), rel=1e-14)


@pytest.mark.parametrize(
    "changes,name",
    [
        ({"motor_R": -1.0}, "motor_R"),
        ({"motor_kt": float("nan")}, "motor_kt"),
        ({"motor_I_max": -0.5}, "motor_I_max"),
        ({"motor_V_max": float("inf")}, "motor_V_max"),
        ({"motor_kt": 0.01, "motor_V_max": 12.0, "motor_R": 0.0}, "motor_R"),
        ({"motor_kt": 1e6}, "motor_kt"),
    ],
)
def test_bad_motor_parameters_name_the_parameter(changes, name):
    with pytest.raises(ParameterError, match=f"'{name}'"):
        Plant(PlantConfig(**changes))


def test_presets_follow_their_sources():
    neo = MOTOR_PRESETS["neo550-vesc"]
    assert neo.kt == pytest.approx(kt_from_kv(917.0))
    assert neo.kt * neo.I_max == pytest.approx(0.208, abs=0.002)  # issue: 20 A ~ 0.21 N.m
    assert neo.free_speed * 60 / (2 * math.pi) == pytest.approx(
        11000, rel=0.01
    )  # 11 000 rpm free speed
    assert neo.kt * neo.V_max / neo.R == pytest.approx(0.97, rel=0.08)  # 0.97 N.m stall at 100 A
    gim = MOTOR_PRESETS["gimbal-gm4108"]
    assert 0.1 <= gim.torque_limit <= 0.2  # issue: about 0.1-0.2 N.m available
    assert gim.free_speed * 60 / (2 * math.pi) == pytest.approx(540 * 12 / 20, rel=1e-9)
    assert math.isinf(MOTOR_PRESETS["ideal"].torque_limit)
    for m in MOTOR_PRESETS.values():
        PlantConfig(**m.plant_options()).validated()


def test_integral_held_rule():
    # shortfall > 0: the command exceeds what was delivered upwards; sigma < 0 moves w up -> hold
    assert integral_held(-1.0, 0.1, 0.5)
    assert not integral_held(1.0, 0.1, 0.5)  # the step leads back out of the limit
    assert not integral_held(-1.0, 1e-12, 0.5)  # rounding is no shortfall
    assert integral_held(1.0, -0.1, -0.5)


def _loop(anti_windup: bool, motor: dict, gains: str, magnitude: float, stop: float = 20.0):
    """Plant + STW controller (no observer) from 0.05 rad, one 50 ms push at 10 s: the numbers the
    docs quote for the anti-windup (docs/actuator.md)."""
    h = 1e-3
    plant = Plant(PlantConfig(**motor), (0.05, 0.0, 0.0, 0.0))
    cfg = ControllerConfig(PRESETS[gains], anti_windup=anti_windup).validated()
    y = plant.measurement()
    w, tau, sigma, _ = controller_sample(0.0, 0.0, None, (y[0], y[1], y[3]), (0.0, 0.0), cfg)
    w_peak, last_out, fell = 0.0, 0.0, False
    for k in range(round(stop / h)):
        d1 = magnitude if 10000 <= k < 10050 else 0.0
        y = plant.step(tau, d1, 0.0, h)
        tm, _ = plant.motor_output()
        w, tau, sigma, _ = controller_sample(
            w, sigma, h, (y[0], y[1], y[3]), (0.0, 0.0), cfg, tau, tm
        )
        w_peak = max(w_peak, abs(w))
        if k >= 10000 and abs(y[0]) > 1e-3:
            last_out = (k + 1) * h - 10.0
        if abs(y[0]) > math.pi / 2:
            fell = True
            break
    return {"w_peak": w_peak, "settling": last_out, "fell": fell, "final": abs(y[0])}


def test_anti_windup_bounds_the_integral_and_moves_the_recovery():
    neo = NEO.plant_options()
    off = _loop(False, neo, "levant-acceleration", 0.5)
    on = _loop(True, neo, "levant-acceleration", 0.5)
    assert not off["fell"] and not on["fell"]
    assert on["w_peak"] < 0.8 * off["w_peak"]  # the integral winds up less while saturated
    assert on["settling"] != off["settling"]  # the recovery changes (docs: slightly longer with it)
    # without saturation the switch changes nothing, bit for bit
    ideal = MOTOR_PRESETS["ideal"].plant_options()
    assert _loop(False, ideal, "paper-torque", 0.5, 12.0) == _loop(
        True, ideal, "paper-torque", 0.5, 12.0
    )


def test_controller_sample_without_tau_m_is_unchanged():
    cfg = ControllerConfig(anti_windup=True)
    base = replace(cfg, anti_windup=False)
    a = controller_sample(0.1, -0.2, 1e-3, (0.01, 0.0, 1.0), (0.0, 0.0), cfg)
    b = controller_sample(0.1, -0.2, 1e-3, (0.01, 0.0, 1.0), (0.0, 0.0), base)
    assert a == b
    held = controller_sample(0.1, -0.2, 1e-3, (0.01, 0.0, 1.0), (0.0, 0.0), cfg, 0.5, 0.2)
    assert held[0] == 0.1  # integral held
    assert controller_sample(0.1, -0.2, 1e-3, (0.01, 0.0, 1.0), (0.0, 0.0), base, 0.5, 0.2)[0] > 0.1
