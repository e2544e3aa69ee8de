"""Independent oracles for the model layer: numbers worked out by hand, not by the code under test.

* the controller step (13)-(15), (21)-(22), (28), (26)-(27), (8)-(10) at states chosen so that
  tau, sigma and theta1d have closed forms (arctan(1) = pi/4, sin(0) = 0), incl. the tau_max clamp;
* the plant's saturation and friction through the momentum balances of eq. (12), which never
  call ``joint_torque``: the wheel's absolute momentum ``i2 (dtheta1 + dtheta2)`` changes at the
  rate of the joint torque, the whole body's ``(I + i2) dtheta1 + i2 dtheta2`` only by gravity
  and ``d1``;
* the velocity noise: its sample standard deviation within a 5-sigma statistical bound.

The parameters come from Table I written out here (not from ``IWIPParams.I``/``m0``), so a
wrong derived constant is caught too.
"""

from __future__ import annotations

import math
import statistics

import pytest

from iwip_fmu.model.controller import (
    PRESETS,
    ControllerConfig,
    STWController,
    STWGains,
    controller_sample,
    controller_update,
    levant_gains,
)
from iwip_fmu.model.observer import DisturbanceObserver, ObserverConfig, observer_update
from iwip_fmu.model.params import DEFAULT, FLOORS, ParameterError
from iwip_fmu.model.plant import (
    MAX_STEP_MIN,
    TORQUE_BOUND,
    Plant,
    PlantConfig,
    n_substeps,
    quantise,
    rk4_step,
)

pytestmark = pytest.mark.core

# Table I, by hand
I1, I2, LB, LW, MB, MW, G = 0.031468, 4.176e-4, 0.06, 0.044, 3.228, 0.86422, 9.8
I_PEND = MB * LB**2 + MW * LW**2 + I1  # 0.0447619...
M0 = MB * LB + MW * LW  # 0.2317097...
H = 1e-3


def test_table_one_and_derived_constants_by_hand():
    assert DEFAULT.as_dict() == {"i1": I1, "i2": I2, "l": LB, "L": LW, "m": MB, "M": MW, "g": G}
    assert DEFAULT.I == pytest.approx(
        0.04476192992, rel=1e-12
    )  # 0.0116208 + 0.00167312992 + 0.031468
    assert DEFAULT.m0 == pytest.approx(0.23170568, rel=1e-12)  # 0.19368 + 0.03802568
    s = DEFAULT.scaled(2.0)
    assert (s.i1, s.i2, s.l, s.L, s.m, s.M, s.g) == (
        2 * I1,
        2 * I2,
        2 * LB,
        2 * LW,
        2 * MB,
        2 * MW,
        G,
    )
    assert DEFAULT.with_(g=1.0).g == 1.0 and DEFAULT.with_(g=1.0).i1 == I1


@pytest.mark.parametrize(
    "name,bad",
    [
        ("i1", 0.0),
        ("i2", -1e-9),
        ("l", math.nan),
        ("L", math.inf),
        ("m", -3.0),
        ("M", 0.0),
        ("g", -9.8),
    ],
)
def test_each_parameter_is_checked_and_named(name, bad):
    sign = ">=" if name == "g" else ">"  # g = 0 is a horizontal rig (issue 24 item 3)
    with pytest.raises(ParameterError, match=f"parameter '{name}' must be finite and {sign} 0"):
        DEFAULT.with_(**{name: bad}).validated()
    floor = FLOORS[name]  # the declared min: small but accepted
    assert DEFAULT.with_(**{name: floor}).validated().as_dict()[name] == floor


# -- controller ------------------------------------------------------------------------------------


def _cfg(k1=1.2, k2=0.15, alpha1=0.1, reading="torque", observer=False, tau_max=0.0):
    return ControllerConfig(
        STWGains(k1, k2, alpha1, reading), DEFAULT, use_observer=observer, tau_max=tau_max
    )


def test_controller_step_at_unit_momentum_by_hand():
    """theta1 = dtheta1 = 0 and i2 dtheta2 = 1: z1 = 1, theta1d = -pi/4, dtheta1d = 0 (sin 0 = 0),
    sigma = 0.1 (-pi/4) = -pi/40, tau = v = 1.2 sqrt(pi/40) = 0.33630, w_next = +h 0.15."""
    c = STWController(_cfg())
    tau = c.step(0.0, 0.0, 1.0 / I2, 0.0, 0.0, H)
    assert c.theta1d == pytest.approx(-math.pi / 4, rel=1e-14)
    assert c.sigma == pytest.approx(-math.pi / 40, rel=1e-14)
    assert tau == pytest.approx(1.2 * math.sqrt(math.pi / 40), rel=1e-14)
    assert tau == pytest.approx(0.3362995, rel=1e-6)  # sqrt(0.0785398) = 0.2802496
    assert c.w == pytest.approx(H * 0.15, rel=1e-14)
    # second sample at the same state: the integral adds w to v and advances again
    tau2 = c.step(0.0, 0.0, 1.0 / I2, 0.0, 0.0, H)
    assert tau2 == pytest.approx(1.2 * math.sqrt(math.pi / 40) + 0.15 * H, rel=1e-14)
    assert c.w == pytest.approx(2 * 0.15 * H, rel=1e-14)
    # the mirror state: every sign flips
    m = STWController(_cfg())
    assert m.step(0.0, 0.0, -1.0 / I2, 0.0, 0.0, H) == pytest.approx(-tau, rel=1e-14)
    assert (
        m.sigma == pytest.approx(math.pi / 40)
        and m.theta1d == pytest.approx(math.pi / 4)
        and m.w == -0.15 * H
    )


def test_controller_at_the_origin_outputs_nothing():
    c = STWController(_cfg(observer=True))
    assert c.step(0.0, 0.0, 0.0, 0.0, 0.0, H) == 0.0
    assert (c.sigma, c.theta1d, c.w) == (0.0, 0.0, 0.0)  # sign(0) = 0: the integral does not move


def test_controller_acceleration_reading_by_hand():
    """Same state, acceleration reading: tau = alpha v with alpha = i2 I / (I + i2) (8)-(10)."""
    c = STWController(_cfg(k1=3.0, k2=2.0, alpha1=1.0, reading="acceleration"))
    tau = c.step(0.0, 0.0, 1.0 / I2, 0.0, 0.0, H)
    sigma = -math.pi / 4  # alpha1 = 1
    v = 3.0 * math.sqrt(math.pi / 4)
    assert c.sigma == pytest.approx(sigma, rel=1e-14)
    assert tau == pytest.approx(I2 * I_PEND / (I_PEND + I2) * v, rel=1e-13)
    assert c.w == pytest.approx(2.0 * H, rel=1e-14)


def test_controller_with_estimates_by_hand():
    """A tilted state with d1_hat, d2_hat: every term of (13)-(15), (21)-(22), (28), (8)-(10) written out
    from Table I (not from the model's helpers)."""
    th1, w1, w2, d1h, d2h = 0.3, -0.2, 50.0, 0.04, -0.01
    z1 = (I_PEND + I2) * w1 + I2 * w2
    dz1 = M0 * G * math.sin(th1) + d1h
    th1d = -math.atan(z1)
    dth1d = -dz1 / (1 + z1**2)
    sigma = (dth1d - w1) + 0.1 * (th1d - th1)
    v = -1.2 * math.sqrt(abs(sigma)) * math.copysign(1.0, sigma) + 0.002
    beta = I2 * (M0 * G * math.sin(th1) + d1h) / (I_PEND + I2) - d2h
    w_next, tau, s, t1d = controller_update(
        0.002, (th1, w1, w2), (d1h, d2h), _cfg(observer=True), H
    )
    assert (s, t1d) == pytest.approx((sigma, th1d), rel=1e-13)
    assert tau == pytest.approx(v + beta, rel=1e-13)
    assert w_next == pytest.approx(0.002 - H * 0.15 * math.copysign(1.0, sigma), rel=1e-13)
    # the acceleration reading scales v only, beta is added as is
    _, tau_a, _, _ = controller_update(
        0.002, (th1, w1, w2), (d1h, d2h), _cfg(reading="acceleration", observer=True), H
    )
    assert tau_a == pytest.approx(I2 * I_PEND / (I_PEND + I2) * v + beta, rel=1e-13)
    # without the observer the estimates are zero in (21)-(22) and in beta
    _, tau0, s0, _ = controller_update(0.002, (th1, w1, w2), (d1h, d2h), _cfg(observer=False), H)
    dz0 = M0 * G * math.sin(th1)
    sigma0 = (-dz0 / (1 + z1**2) - w1) + 0.1 * (th1d - th1)
    assert s0 == pytest.approx(sigma0, rel=1e-13)
    assert tau0 == pytest.approx(
        -1.2 * math.sqrt(abs(sigma0)) * math.copysign(1.0, sigma0)
        + 0.002
        + I2 * dz0 / (I_PEND + I2),
        rel=1e-13,
    )


@pytest.mark.parametrize("sgn", [1.0, -1.0])
def test_controller_tau_max_clamp_by_hand(sgn):
    """Unclamped tau = +-0.33630 N.m (the unit-momentum state); tau_max = 0.3 gives exactly +-0.3, and
    tau_max = 0.4 (above |tau|) leaves it alone; sigma and w are not affected by the clamp."""
    c = STWController(_cfg(tau_max=0.3))
    assert c.step(0.0, 0.0, sgn / I2, 0.0, 0.0, H) == sgn * 0.3
    assert c.sigma == pytest.approx(-sgn * math.pi / 40) and c.w == pytest.approx(sgn * 0.15 * H)
    free = STWController(_cfg(tau_max=0.4)).step(0.0, 0.0, sgn / I2, 0.0, 0.0, H)
    assert free == pytest.approx(sgn * 1.2 * math.sqrt(math.pi / 40), rel=1e-14)
    exact = STWController(_cfg(tau_max=1.2 * math.sqrt(math.pi / 40)))
    assert exact.step(0.0, 0.0, sgn / I2, 0.0, 0.0, H) == pytest.approx(
        sgn * 1.2 * math.sqrt(math.pi / 40)
    )


def test_controller_sample_with_variable_interval_by_hand():
    """controller_sample advances w over the interval just ended with the previous sigma."""
    cfg = _cfg()
    w, tau, sigma, _ = controller_sample(0.0, 0.0, None, (0.0, 0.0, 1.0 / I2), (0.0, 0.0), cfg)
    assert w == 0.0 and tau == pytest.approx(1.2 * math.sqrt(math.pi / 40))
    w, tau, _, _ = controller_sample(w, sigma, 0.004, (0.0, 0.0, 1.0 / I2), (0.0, 0.0), cfg)
    assert w == pytest.approx(0.15 * 0.004) and tau == pytest.approx(
        1.2 * math.sqrt(math.pi / 40) + 0.15 * 0.004
    )


@pytest.mark.parametrize(
    "field,value,name", [("k1", 0.0, "k1"), ("k2", -1.0, "k2"), ("alpha1", math.nan, "alpha1")]
)
def test_controller_gains_are_checked(field, value, name):
    g = dict(k1=1.2, k2=0.15, alpha1=0.1)
    g[field] = value
    with pytest.raises(ParameterError, match=f"'{name}'"):
        STWController(_cfg(**g))
    with pytest.raises(ParameterError, match="'tau_max'"):
        STWController(_cfg(tau_max=-0.1))
    with pytest.raises(ParameterError, match="'reading'"):
        STWController(_cfg(reading="velocity"))


def test_presets_by_hand():
    assert PRESETS["paper-torque"] == STWGains(1.2, 0.15, 0.1, "torque")
    b = I2 / (I_PEND + I2)  # Levant: k1 = 1.5 sqrt(C) / b, k2 = 1.1 C / b
    lv = PRESETS["levant-acceleration"]
    assert (lv.k1, lv.k2, lv.alpha1) == pytest.approx(
        (1.5 * math.sqrt(20.0) / b, 1.1 * 20.0 / b, 1.0), rel=1e-13
    )
    assert lv.reading == "acceleration"
    assert levant_gains(4.0, 0.5).k1 == pytest.approx(3.0 / b, rel=1e-13)


# -- observer --------------------------------------------------------------------------------------


def test_observer_constant_disturbance_by_hand():
    """A measured state consistent with constant d1, d2 and tau: (30) gives d exactly, and the
    filter (31) closes the gap by the factor exp(-phi h) per sample."""
    phi, d1, d2, tau, th1 = 5.0, 0.3, -0.02, 0.01, 0.2
    # accelerations of (12) with those torques (by hand)
    dd1 = (M0 * G * math.sin(th1) + d1 - tau - d2) / I_PEND
    dd2 = (tau + d2) / I2 - dd1
    obs = DisturbanceObserver(ObserverConfig(phi=phi))
    obs.reset(0.0, 0.0)
    w1 = w2 = 0.0
    for k in range(1, 6):
        w1, w2 = w1 + dd1 * H, w2 + dd2 * H
        d1h, d2h = obs.step(th1, w1, w2, tau, H)
        decay = math.exp(-phi * H * k)
        assert d1h == pytest.approx(d1 * (1 - decay), rel=1e-6)
        assert d2h == pytest.approx(d2 * (1 - decay), rel=1e-6)
    assert (obs.d1_hat, obs.d2_hat) == (d1h, d2h)


def test_observer_first_sample_and_config_checks():
    obs = DisturbanceObserver(ObserverConfig(phi=5.0))
    assert (obs.d1_hat, obs.d2_hat) == (0.0, 0.0)
    d1h, d2h = obs.step(0.0, 7.0, 9.0, 0.0, H)  # first sample: no acceleration, so d_meas = 0
    assert (d1h, d2h) == (0.0, 0.0)
    gain = 1 - math.exp(-5.0 * H)
    # second sample: dtheta1 up by 1e-3 -> a1 = 1, d1_meas = (I + i2), d2_meas = i2
    d1h, d2h = obs.step(0.0, 7.001, 9.0, 0.0, H)
    assert d1h == pytest.approx(gain * (I_PEND + I2), rel=1e-6) and d2h == pytest.approx(
        gain * I2, rel=1e-6
    )
    with pytest.raises(ParameterError, match="'phi'"):
        DisturbanceObserver(ObserverConfig(phi=0.0))
    with pytest.raises(ParameterError, match="'tau_lag'"):
        DisturbanceObserver(ObserverConfig(tau_lag=2))
    with pytest.raises(ParameterError, match="'i2'"):
        DisturbanceObserver(ObserverConfig(params=DEFAULT.with_(i2=0.0)))


def test_observer_tau_lag_one_by_hand():
    cfg = ObserverConfig(phi=5.0, tau_lag=1)
    gain = 1 - math.exp(-5.0 * H)
    st, _ = observer_update(None, (0.0, 0.0, 0.0), 2.0, cfg, H)
    st, dh = observer_update(st, (0.0, 0.0, 0.0), 7.0, cfg, H)  # uses 2.0, the previous input
    assert dh == pytest.approx((0.0, -2.0 * gain), rel=1e-12)
    assert st[4] == 7.0


# -- plant: saturation and friction through momentum balances ------------------------------------


def _momenta(x):
    """(body+wheel momentum about the pivot, wheel absolute momentum) from (12)."""
    return (I_PEND + I2) * x[1] + I2 * x[3], I2 * (x[1] + x[3])


@pytest.mark.parametrize(
    "tau,tau_max,want", [(5.0, 0.2, 0.2), (-5.0, 0.2, -0.2), (0.1, 0.2, 0.1), (5.0, 0.0, 5.0)]
)
def test_saturation_through_the_wheel_momentum(tau, tau_max, want):
    """i2 (ddtheta1 + ddtheta2) = tau_j + d2 (second row of (12)): with the torque constant over the
    step, RK4 gives i2 delta(dtheta1 + dtheta2) = sat(tau) h exactly; gravity does not enter."""
    x0 = (0.4, 0.3, 0.0, 2.0)
    p = Plant(PlantConfig(tau_max=tau_max, substeps=3), x0)
    p.step(tau, 0.7, 0.0, 0.01)
    assert _momenta(p.x)[1] - _momenta(x0)[1] == pytest.approx(want * 0.01, rel=1e-9)
    # the torque is internal: the whole body's momentum sees gravity and d1 only (first row of (12))
    q = Plant(PlantConfig(tau_max=tau_max), (0.0, 0.0, 0.0, 2.0))
    q.step(tau, 0.7, 0.0, 1e-4)
    assert _momenta(q.x)[0] - I2 * 2.0 == pytest.approx(
        0.7 * 1e-4, rel=1e-4
    )  # sin(theta1) ~ 0 over 1e-4 s


def test_saturation_bounds_the_wheel_acceleration_not_the_command():
    """A saturated command gives the same trajectory as the limit itself."""
    a = Plant(PlantConfig(tau_max=0.25), (0.05, 0.0, 0.0, 0.0))
    b = Plant(PlantConfig(), (0.05, 0.0, 0.0, 0.0))
    for _ in range(50):
        a.step(3.0, 0.0, 0.0, H)
        b.step(0.25, 0.0, 0.0, H)
    assert a.x == b.x


@pytest.mark.parametrize("w2", [30.0, -30.0])
def test_coulomb_friction_through_the_wheel_momentum(w2):
    """Coulomb friction c opposes the wheel's relative speed: i2 delta(dtheta1 + dtheta2) =
    (tau - c sign(dtheta2)) h while dtheta2 keeps its sign over the step."""
    x0 = (0.1, 0.0, 0.0, w2)
    p = Plant(PlantConfig(tau_coulomb=0.004), x0)
    p.step(0.01, 0.0, 0.0, 0.01)
    assert _momenta(p.x)[1] - _momenta(x0)[1] == pytest.approx(
        (0.01 - math.copysign(0.004, w2)) * 0.01, rel=1e-9
    )


def test_coulomb_friction_is_off_at_rest():
    """At dtheta2 = 0 exactly, Coulomb friction exerts nothing (sign(0) = 0)."""
    a = rk4_step((0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, H, PlantConfig(tau_coulomb=0.1))
    assert a == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("w2", [40.0, -25.0])
def test_viscous_friction_through_the_wheel_momentum(w2):
    """Viscous friction b: over a short step, i2 delta(dtheta1 + dtheta2) = (tau - b dtheta2) h to
    first order, and the body momentum is unaffected."""
    x0 = (0.0, 0.0, 0.0, w2)
    b, tau, h = 2e-4, 0.003, 1e-5
    p = Plant(PlantConfig(b_visc=b), x0)
    p.step(tau, 0.0, 0.0, h)
    assert _momenta(p.x)[1] - _momenta(x0)[1] == pytest.approx((tau - b * w2) * h, rel=1e-4)
    assert abs(_momenta(p.x)[0] - _momenta(x0)[0]) < 1e-15  # theta1 ~ 0: gravity ~ 0 over the step


def test_friction_decays_a_free_wheel_exponentially():
    """Pendulum hanging (theta1 = pi, body held by gravity), wheel spinning, viscous friction only:
    the relative speed decays as exp(-b t / i2_eff) with i2_eff = i2 I / (I + i2) to first order
    (body at rest). Checked over 10 ms against the exponential written by hand."""
    b, w0 = 1e-5, 100.0
    i_eff = I2 * I_PEND / (I_PEND + I2)
    p = Plant(PlantConfig(b_visc=b), (math.pi, 0.0, 0.0, w0))
    for _ in range(10):
        p.step(0.0, 0.0, 0.0, H)
    assert p.x[3] == pytest.approx(w0 * math.exp(-b * 0.01 / i_eff), rel=1e-4)


def test_gravity_by_hand():
    """From rest at theta1, no torque: ddtheta1 = m0 g sin(theta1) / I, ddtheta2 = -ddtheta1 (12)."""
    th = 0.25
    x = rk4_step((th, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 1e-6, PlantConfig())
    a = M0 * G * math.sin(th) / I_PEND
    assert x[1] / 1e-6 == pytest.approx(a, rel=1e-5)
    assert x[3] == pytest.approx(-x[1], rel=1e-12)
    # d2 on the wheel: ddtheta1 = -d2 / I, ddtheta2 = d2 / i2 - ddtheta1
    x = rk4_step((0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.01, 1e-6, PlantConfig())
    assert x[1] / 1e-6 == pytest.approx(-0.01 / I_PEND, rel=1e-6)
    assert x[3] / 1e-6 == pytest.approx(0.01 / I2 + 0.01 / I_PEND, rel=1e-6)


# -- plant: measurement -----------------------------------------------------------------------------


def test_velocity_noise_standard_deviation_within_a_statistical_bound():
    """noise_std = 0.01 rad/s on both velocities. The plant stays exactly at the upright equilibrium
    (no input), so every measured velocity is pure noise. With N samples the sample std has a
    standard error of sigma / sqrt(2 N); 5 standard errors bound it. The mean, the correlation of
    the two channels and the angles (no noise) are checked too."""
    sigma, n = 0.01, 20_000
    p = Plant(PlantConfig(noise_std=sigma, seed=7))
    w1, w2 = [], []
    for _ in range(n):
        y = p.step(0.0, 0.0, 0.0, H)
        assert y[0] == 0.0 and y[2] == 0.0
        w1.append(y[1])
        w2.append(y[3])
    assert p.x == (0.0, 0.0, 0.0, 0.0)  # noise is on the measurement only
    bound = 5 * sigma / math.sqrt(2 * n)
    for w in (w1, w2):
        assert abs(statistics.pstdev(w) - sigma) < bound
        assert abs(statistics.fmean(w)) < 5 * sigma / math.sqrt(n)
    assert abs(statistics.correlation(w1, w2)) < 5 / math.sqrt(n)
    other = Plant(PlantConfig(noise_std=sigma, seed=8)).step(0.0, 0.0, 0.0, H)
    assert other[1] != w1[0]


def test_encoder_quantisation_by_hand():
    q = 2 * math.pi / 4096
    assert quantise(0.01, 4096) == round(0.01 / q) * q == 7 * q  # 0.01 / q = 6.52
    assert quantise(-0.01, 4096) == -7 * q
    assert quantise(0.01, 0) == 0.01
    p = Plant(PlantConfig(encoder_cpr=4096), (0.01, 0.5, 0.0, 0.0))
    assert p.measurement() == (7 * q, 0.5, 0.0, 0.0)  # velocities are not quantised


def test_measurement_delay_by_hand():
    p = Plant(PlantConfig(delay_steps=2), (0.0, 0.0, 0.0, 0.0))
    ys = [p.step(0.01, 0.0, 0.0, H) for _ in range(3)]
    assert ys[0] == ys[1] == (0.0, 0.0, 0.0, 0.0)  # the initial state, twice
    assert ys[2][3] > 0.0  # then the state after the first step
    q = Plant(PlantConfig(), (0.0, 0.0, 0.0, 0.0))
    assert ys[2] == q.step(0.01, 0.0, 0.0, H)


def test_substeps_by_hand():
    assert n_substeps(0.003, PlantConfig(max_step=0.001)) == 3  # 0.003/0.001 = 3.0000000000000004
    assert n_substeps(0.0031, PlantConfig(max_step=0.001)) == 4
    assert n_substeps(0.001, PlantConfig(substeps=5, max_step=0.001)) == 5
    assert n_substeps(0.5, PlantConfig(substeps=2)) == 2


@pytest.mark.parametrize(
    "kw,name",
    [
        ({"substeps": 0}, "substeps"),
        ({"substeps": 1001}, "substeps"),
        ({"max_step": MAX_STEP_MIN / 2}, "max_step"),
        ({"max_step": 1.5}, "max_step"),
        ({"tau_max": -1.0}, "tau_max"),
        ({"b_visc": math.nan}, "b_visc"),
        ({"noise_std": -0.1}, "noise_std"),
        ({"encoder_cpr": 1.5}, "encoder_cpr"),
        ({"delay_steps": -1}, "delay_steps"),
        ({"delay_steps": 10_001}, "delay_steps"),
    ],
)
def test_plant_options_checked_and_named(kw, name):
    with pytest.raises(ParameterError, match=f"'{name}'"):
        Plant(PlantConfig(**kw))


def test_plant_limits_are_inclusive_and_named():
    p = Plant(PlantConfig(tau_max=2.0))
    p.step(1e9, TORQUE_BOUND, -TORQUE_BOUND, 1.0)  # saturated tau, bounds and h = 1 s are allowed
    for args, name in (
        ((TORQUE_BOUND * 1.01, 0.0, 0.0, H), "tau"),
        ((0.0, math.nan, 0.0, H), "d1"),
        ((0.0, 0.0, -TORQUE_BOUND * 1.01, H), "d2"),
        ((0.0, 0.0, 0.0, 0.0), "step size h"),
        ((0.0, 0.0, 0.0, 1.0 + 1e-9), "step size h"),
    ):
        with pytest.raises(ParameterError, match=name):
            Plant().step(*args)
    with pytest.raises(ParameterError, match="'theta1_0'"):
        Plant(PlantConfig(), (math.inf, 0.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match="'dtheta2_0'"):
        Plant(PlantConfig(), (0.0, 0.0, 0.0, 2e6))
    Plant(PlantConfig(), (0.0, 0.0, 0.0, 1e6))


# -- kills of surviving mutants (benchmarks/mutation_model.py) -----------------------------------


def test_noise_is_added_to_the_true_velocity():
    """With both bodies moving, each measured velocity is the true one plus noise (not the noise alone):
    every sample within 5 sigma of the true state after that step."""
    p = Plant(PlantConfig(noise_std=1e-3, seed=3), (0.0, 0.5, 0.0, 50.0))
    for _ in range(200):
        y = p.step(0.0, 0.0, 0.0, H)
        assert abs(y[1] - p.x[1]) < 5e-3 and abs(y[3] - p.x[3]) < 5e-3
    assert p.x[1] > 0.5 and p.x[3] < 50.0  # gravity tilts it further, the wheel reacts
    quiet = Plant(PlantConfig(noise_std=0.0, seed=3), (0.0, 0.0, 0.0, 50.0))
    assert quiet.step(0.0, 0.0, 0.0, H) == quiet.x  # no noise: the exact state


def test_encoder_reads_each_angle_from_its_own_state():
    q = 2 * math.pi / 4096
    p = Plant(PlantConfig(encoder_cpr=4096), (0.01, 0.0, 0.02, 7.0))
    assert p.measurement() == (
        7 * q,
        0.0,
        13 * q,
        7.0,
    )  # 0.02 / q = 13.04; theta2 from theta2, not dtheta2
    assert quantise(0.01, 1) == 0.0 and quantise(3.5, 1) == pytest.approx(
        2 * math.pi
    )  # one count per turn


@pytest.mark.parametrize(
    "args",
    [
        (TORQUE_BOUND, 0.0, 0.0),
        (-TORQUE_BOUND, 0.0, 0.0),
        (0.0, -TORQUE_BOUND, 0.0),
        (0.0, TORQUE_BOUND, 0.0),
        (0.0, 0.0, TORQUE_BOUND),
        (0.0, 0.0, -TORQUE_BOUND),
    ],
)
def test_input_bounds_are_inclusive(args):
    Plant().step(*args, H)


@pytest.mark.parametrize(
    "args,msg",
    [
        ((2000.0, 0.0, 0.0, H), "input 'tau' must be finite and within +-1000 N.m, got 2000.0"),
        ((0.0, -2000.0, 0.0, H), "input 'd1' must be finite and within +-1000 N.m, got -2000.0"),
        ((0.0, 0.0, math.inf, H), "input 'd2' must be finite and within +-1000 N.m, got inf"),
        ((0.0, 0.0, 0.0, -H), "step size h must be in (0, 1] s, got -0.001"),
    ],
)
def test_bad_step_messages_by_hand(args, msg):
    with pytest.raises(ParameterError) as e:
        Plant().step(*args)
    assert str(e.value) == msg


def test_saturated_command_within_the_bound_is_accepted():
    """A huge command with tau_max set is saturated before the bound check (any positive tau_max)."""
    p = Plant(PlantConfig(tau_max=0.5))
    p.step(1e9, 0.0, 0.0, H)
    p.step(-1e9, 0.0, 0.0, H)


@pytest.mark.parametrize(
    "i,name", [(0, "theta1_0"), (1, "dtheta1_0"), (2, "theta2_0"), (3, "dtheta2_0")]
)
def test_initial_state_names_in_messages(i, name):
    x0 = [0.0] * 4
    x0[i] = math.nan
    with pytest.raises(ParameterError, match=f"parameter '{name}' must be finite"):
        Plant(PlantConfig(), tuple(x0))


def test_option_bounds_are_inclusive():
    from iwip_fmu.model.plant import (
        DELAY_STEPS_MAX,
        MOTOR_KT_MAX,
        MOTOR_R_MIN,
        STEP_BOUND,
        SUBSTEPS_MAX,
    )

    for cfg in (
        PlantConfig(substeps=SUBSTEPS_MAX),
        PlantConfig(max_step=MAX_STEP_MIN),
        PlantConfig(max_step=STEP_BOUND),
        PlantConfig(delay_steps=DELAY_STEPS_MAX),
        PlantConfig(motor_kt=MOTOR_KT_MAX),
        PlantConfig(motor_kt=0.1, motor_V_max=12.0, motor_R=MOTOR_R_MIN),
        PlantConfig(motor_kt=0.0, motor_V_max=12.0, motor_R=0.0),  # ideal actuator: R unused
        PlantConfig(motor_kt=0.1, motor_V_max=0.0, motor_R=0.0),
    ):  # no voltage limit: R unused
        assert cfg.validated() is cfg
    with pytest.raises(
        ParameterError, match=r"parameter 'motor_kt' must be <= 1000 N.m/A, got 1001.0"
    ):
        PlantConfig(motor_kt=1001.0).validated()
    with pytest.raises(
        ParameterError,
        match=r"parameter 'motor_R' must be >= 1e-06 Ohm when motor_V_max > 0, got 0.0",
    ):
        PlantConfig(motor_kt=0.1, motor_V_max=12.0, motor_R=0.0).validated()
    with pytest.raises(ParameterError, match="parameter 'motor_R'"):
        PlantConfig(
            motor_kt=0.1, motor_V_max=0.5, motor_R=0.0
        ).validated()  # V_max below 1 V counts too


def test_substeps_near_an_integer_quotient():
    """0.07 / 1e-6 = 70000.00000000001: counts as 70000 sub-steps (rounding), not 70001."""
    assert 0.07 / 1e-6 != 70000.0
    assert n_substeps(0.07, PlantConfig(max_step=1e-6)) == 70000
    assert n_substeps(0.9, PlantConfig(max_step=1e-6)) == 900000


def test_energy_by_hand():
    from iwip_fmu.model.plant import energy

    x = (0.3, 0.2, 1.0, 5.0)
    want = 0.5 * (I_PEND * 0.2**2 + I2 * 5.2**2) + M0 * G * math.cos(0.3)
    assert energy(x, DEFAULT) == pytest.approx(want, rel=1e-13)


def test_motor_output_of_the_ideal_actuator_by_hand():
    p = Plant(PlantConfig(tau_max=0.2))
    assert p.motor_output() == (0.0, 0.0)  # before the first step
    p.step(0.5, 0.0, 0.0, H)
    assert p.motor_output() == (0.2, 0.0)  # the command after tau_max, no current
    p.step(-0.1, 0.0, 0.0, H)
    assert p.motor_output() == (-0.1, 0.0)


def test_controller_state_and_injected_readings():
    from iwip_fmu.model.controller import alpha_beta, sliding_variable_printed

    c = STWController(_cfg())
    assert (c.w, c.sigma, c.theta1d) == (0.0, 0.0, 0.0)
    pr = STWController(_cfg(), sliding=sliding_variable_printed)
    y = (0.05, -0.3, 20.0)
    pr.step(*y, 0.0, 0.0, H)
    want = controller_update(0.0, y, (0.0, 0.0), _cfg(), H, sliding=sliding_variable_printed)
    assert (pr.w, pr.sigma, pr.theta1d) == (want[0], want[2], want[3])
    assert pr.sigma != controller_update(0.0, y, (0.0, 0.0), _cfg(), H)[2]
    assert alpha_beta(0.2, DEFAULT) == alpha_beta(
        0.2, DEFAULT, 0.0, 0.0
    )  # the estimates default to 0
    alpha, beta = alpha_beta(0.0, DEFAULT, 0.01, 0.002)
    assert alpha == pytest.approx(I2 * I_PEND / (I_PEND + I2), rel=1e-14)
    assert beta == pytest.approx(I2 * 0.01 / (I_PEND + I2) - 0.002, rel=1e-12)


def test_controller_sample_uses_the_estimates():
    cfg = _cfg(observer=True)
    y = (0.02, 0.0, 0.0)
    a = controller_sample(0.0, 0.0, None, y, (0.05, 0.01), cfg)
    b = controller_update(0.0, y, (0.05, 0.01), cfg, H)
    assert a[1:] == b[1:] and a[0] == 0.0


def test_observer_reset_defaults_to_zero_torque():
    obs = DisturbanceObserver(ObserverConfig(phi=5.0, tau_lag=1))
    obs.reset(0.0, 0.0)
    assert obs.state == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert obs.step(0.0, 0.0, 0.0, 3.0, H) == (0.0, 0.0)  # uses the reset's tau (0), not 3.0


def test_bad_step_message_names_the_offending_input_only():
    """Inputs exactly at the bounds are fine, so a bad h is reported as h (not as tau, d1 or d2)."""
    for args in (
        (TORQUE_BOUND, -TORQUE_BOUND, TORQUE_BOUND, 0.0),
        (-TORQUE_BOUND, TORQUE_BOUND, -TORQUE_BOUND, 0.0),
    ):
        with pytest.raises(ParameterError, match=r"^step size h must be in \(0, 1\] s, got 0.0$"):
            Plant().step(*args)


def test_friction_above_one_newton_metre_is_not_saturated():
    """A 3 N.m command with Coulomb friction: nothing saturates it (tau_max = 0)."""
    x0 = (0.0, 0.0, 0.0, 10.0)
    p = Plant(PlantConfig(tau_coulomb=0.004), x0)
    p.step(3.0, 0.0, 0.0, 1e-4)
    assert _momenta(p.x)[1] - _momenta(x0)[1] == pytest.approx((3.0 - 0.004) * 1e-4, rel=1e-9)


@pytest.mark.parametrize("w2", [20.0, -20.0])
def test_motor_with_friction_through_the_wheel_momentum(w2):
    """Motor (kt = 0.5 N.m/A, I_max = 4 A: up to 2 N.m) and friction together: over a short step
    i2 delta(dtheta1 + dtheta2) = (tau_m - b dtheta2 - c sign(dtheta2)) h, tau_m = kt min(tau/kt, I_max)."""
    from iwip_fmu.model.plant import motor_torque

    b, c, h, tau = 1e-4, 0.003, 1e-5, 1.5
    x0 = (0.0, 0.0, 0.0, w2)
    p = Plant(PlantConfig(motor_kt=0.5, motor_I_max=4.0, b_visc=b, tau_coulomb=c), x0)
    p.step(tau, 0.0, 0.0, h)
    assert motor_torque(tau, w2, 0.5, 0.0, 0.0, 4.0) == 1.5
    want = (1.5 - b * w2 - math.copysign(c, w2)) * h
    assert _momenta(p.x)[1] - _momenta(x0)[1] == pytest.approx(want, rel=1e-4)


def test_motor_voltage_limit_below_one_volt():
    """V_max = 0.5 V, R = 1 Ohm, kt = 0.1, wheel at rest: i <= 0.5 A, so tau_m <= 0.05 N.m."""
    from iwip_fmu.model.plant import motor_current

    assert motor_current(1.0, 0.0, 0.1, 1.0, 0.5, 0.0) == 0.5
    assert motor_current(-1.0, 0.0, 0.1, 1.0, 0.5, 0.0) == -0.5
    assert motor_current(1.0, 2.0, 0.1, 1.0, 0.5, 0.0) == pytest.approx(0.3)  # back-EMF 0.2 V


def test_integral_held_thresholds_by_hand():
    """Held iff |shortfall| > WINDUP_TOL (1 + |tau|) and the step -sign(sigma) has the shortfall's sign."""
    from iwip_fmu.model.controller import WINDUP_TOL, integral_held

    assert WINDUP_TOL == 1e-9
    assert not integral_held(
        -1.0, WINDUP_TOL * (1.0 + 2.0), 2.0
    )  # exactly at the threshold: not held
    assert integral_held(-1.0, 3.5e-9, 2.0) and not integral_held(
        -1.0, 1.5e-9, 2.0
    )  # threshold 3e-9 at tau = 2
    assert integral_held(-1.0, 1.5e-9, 0.0) and not integral_held(
        -1.0, 0.9e-9, 0.0
    )  # threshold 1e-9 at tau = 0
    assert not integral_held(0.0, 1.0, 0.0)  # sigma = 0: no step, nothing to hold
    assert not integral_held(1.0, 1.0, 0.0) and integral_held(
        1.0, -1.0, 0.0
    )  # a step back out is taken


def test_controller_sample_default_previous_command_is_zero():
    """anti_windup with tau_m = 1 N.m delivered and the previous command defaulting to 0: shortfall -1,
    sigma > 0 (step -h k2 < 0 has the shortfall's sign): the integral is held."""
    from dataclasses import replace as dc_replace

    cfg = dc_replace(_cfg(), anti_windup=True)
    y = (0.0, 0.0, 1.0 / I2)
    w, _, _, _ = controller_sample(0.01, 0.5, 1e-3, y, (0.0, 0.0), cfg, tau_m=1.0)
    assert w == 0.01
    w, _, _, _ = controller_sample(
        0.01, 0.5, 1e-3, y, (0.0, 0.0), cfg, tau=1.0, tau_m=1.0
    )  # delivered as asked
    assert w == pytest.approx(0.01 - 1e-3 * 0.15)
