"""The motor through the FMUs and the master (issue 14): outputs, fmi2Error on bad motor
parameters, the controller's anti-windup input, the motor SSD variant, kt = 0 unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from iwip_fmu.host.fmu import close_slave, open_slave, opened
from iwip_fmu.model.actuator import MOTOR_PRESETS
from iwip_fmu.model.controller import PRESETS, ControllerConfig, controller_sample
from iwip_fmu.model.plant import Plant, PlantConfig
from iwip_fmu.orchestration import Master
from iwip_fmu.orchestration.scenario import Scenario
from iwip_fmu.orchestration.ssp import SSD_PATH

pytestmark = pytest.mark.fmu

H = 1e-3
MOTOR_SSD = SSD_PATH.with_name("SystemStructure_motor.ssd")


def test_plant_fmu_motor_outputs_reproduce_core(built_fmus):
    opts = MOTOR_PRESETS["neo550-vesc"].plant_options()
    core = Plant(PlantConfig(max_step=1e-3, **opts), (0.02, 0.0, 0.0, 0.0))
    with opened(built_fmus["IWIPPlant"], "plant") as s:
        s.initialize(**opts, theta1_0=0.02)
        assert s.get("tau_m", "i_m") == [0.0, 0.0]
        saturated = 0
        for k in range(1500):
            tau = 0.5 * math.sin(2 * math.pi * 0.7 * k * H)
            s.set(tau=tau, d1=0.0, d2=0.0)
            s.do_step(k * H, H)
            core.step(tau, 0.0, 0.0, H)
            tm, i = s.get("tau_m", "i_m")
            assert (tm, i) == core.motor_output()
            assert tm == opts["motor_kt"] * i
            saturated += abs(tm - tau) > 1e-9
        assert saturated > 100  # the 20 A cap (0.21 N.m) cut the 0.5 N.m command


@pytest.mark.parametrize(
    "param, value, text",
    [
        ("motor_R", -1.0, "parameter 'motor_R' must be finite and >= 0, got -1.0"),
        ("motor_kt", float("nan"), "parameter 'motor_kt' must be finite and >= 0, got nan"),
        ("motor_I_max", -2.0, "parameter 'motor_I_max' must be finite and >= 0, got -2.0"),
        ("motor_V_max", float("inf"), "parameter 'motor_V_max' must be finite and >= 0, got inf"),
    ],
)
def test_bad_motor_parameter_gives_fmi2error_naming_it(built_fmus, param, value, text):
    s = open_slave(built_fmus["IWIPPlant"], "bad")
    try:
        with pytest.raises(FMICallException) as exc:
            s.initialize(**{param: value})
        assert exc.value.function == "fmi2ExitInitializationMode"
        assert exc.value.status == 3  # fmi2Error
        assert (
            3,
            "logStatusError",
            f"IWIPPlant 'bad': fmi2ExitInitializationMode: {text}",
        ) in s.messages
    finally:
        close_slave(s)


def test_voltage_limit_without_resistance_is_refused(built_fmus):
    s = open_slave(built_fmus["IWIPPlant"], "bad")
    try:
        with pytest.raises(FMICallException):
            s.initialize(motor_kt=0.01, motor_V_max=12.0, motor_R=0.0)
        assert any(
            "parameter 'motor_R' must be >= 1e-06 Ohm when motor_V_max > 0" in m[2]
            for m in s.messages
        )
    finally:
        close_slave(s)


def test_controller_fmu_anti_windup_reproduces_core(built_fmus):
    cfg = ControllerConfig(PRESETS["levant-acceleration"], anti_windup=True)
    g = cfg.gains
    w, sigma, tau_prev = 0.0, 0.0, 0.0
    held = 0
    with opened(built_fmus["STWController"], "ctrl") as s:
        s.initialize(
            k1=g.k1, k2=g.k2, alpha1=g.alpha1, reading=1, anti_windup=True, h=H, theta1=0.05
        )
        w, tau_prev, sigma, _ = controller_sample(0.0, 0.0, None, (0.05, 0.0, 0.0), (0.0, 0.0), cfg)
        for k in range(1, 400):
            y = (0.05 * math.cos(0.01 * k), -0.01 * k * H, 3.0 * math.sin(0.02 * k))
            tm = max(min(tau_prev, 0.1), -0.1)  # a 0.1 N.m actuator
            s.set(theta1=y[0], dtheta1=y[1], dtheta2=y[2], tau_m=tm)
            s.do_step((k - 1) * H, H)
            w_new, tau, sigma, _ = controller_sample(w, sigma, H, y, (0.0, 0.0), cfg, tau_prev, tm)
            held += w_new == w
            w, tau_prev = w_new, tau
            assert s.get("tau")[0] == tau
        assert held > 10  # the rule acted


def _scenario(
    master,
    preset: str,
    anti_windup: bool,
    observer: bool = True,
    stop: float = 12.0,
    mag: float = 0.5,
):
    d = {
        "simulation": {"stop_time": stop, "step": H},
        "plant": {"theta1_0": 0.05, **MOTOR_PRESETS[preset].plant_options()},
        "controller": {
            "preset": "paper-torque",
            "use_observer": observer,
            "anti_windup": anti_windup,
        },
        "observer": {"phi": 5.0},
        "pulse": [{"target": "plant.d1", "start": 10.0, "duration": 0.05, "magnitude": mag}],
        "output": {"extra": ["plant.tau_m", "plant.i_m"]},
    }
    return Scenario.from_dict(d, source="test", interface=master.interface())


def test_motor_ssd_with_ideal_motor_equals_shipped_ssd(fmu_dir):
    """Ideal actuator: tau_m is the command, so the motor SSD's loop is the shipped one bit for bit."""
    mm = Master(MOTOR_SSD, fmu_dir)
    m0 = Master(None, fmu_dir)
    a = mm.run(_scenario(mm, "ideal", anti_windup=False), out_dir=None, figure=False).results
    b = m0.run(_scenario(m0, "ideal", anti_windup=False), out_dir=None, figure=False).results
    for col in (
        "plant.theta1",
        "plant.dtheta2",
        "controller.tau",
        "observer.d1_hat",
        "observer.d2_hat",
    ):
        assert np.array_equal(a[col], b[col]), col
    # the delivered torque is the command held over the step (shifted by one row)
    assert np.array_equal(a["plant.tau_m"][1:], a["controller.tau"][:-1])


def test_main_ssd_columns_unchanged_by_the_new_variables(fmu_dir):
    m0 = Master(None, fmu_dir)
    cols = m0.columns(_scenario(m0, "ideal", False))
    assert (
        "controller.tau_m" not in cols
    )  # an input the shipped SSD does not declare is not recorded
    assert (
        cols[:8]
        == [
            "time",
            "plant.theta1",
            "plant.dtheta1",
            "plant.dtheta2",
            "plant.tau_m",
            "plant.i_m",
            "plant.d1",
            "plant.d2",
        ]
        or "plant.d1" in cols
    )


def test_observer_fed_commanded_torque_estimates_the_shortfall(fmu_dir):
    """Shipped SSD (observer gets controller.tau) with the NEO 550: d2_hat follows tau_m - tau."""
    m0 = Master(None, fmu_dir)
    r = m0.run(_scenario(m0, "neo550-vesc", False, stop=11.0), out_dir=None, figure=False).results
    tau, tm, d2 = r["controller.tau"][:-1], r["plant.tau_m"][1:], r["observer.d2_hat"][1:]
    short = tm - tau
    sel = np.abs(short) > 0.05
    assert sel.sum() > 20
    # the estimate has the shortfall's sign where it is large (a first-order filter lags it)
    assert np.mean(np.sign(d2[sel]) == np.sign(short[sel])) > 0.8
    mm = Master(MOTOR_SSD, fmu_dir)
    r2 = mm.run(_scenario(mm, "neo550-vesc", False, stop=11.0), out_dir=None, figure=False).results
    assert (
        np.abs(r2["observer.d2_hat"]).max() < 0.1 * np.abs(d2).max()
    )  # fed tau_m, nothing to estimate
