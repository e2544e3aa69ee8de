"""The declaration tables (iwip_fmu.model.variables) and what derives from them, without FMUs."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import pytest

from iwip_fmu.gateway import plantcfg
from iwip_fmu.model import variables as V
from iwip_fmu.model.controller import ControllerConfig, controller_sample, controller_update
from iwip_fmu.model.params import DEFAULT, PARAM_INFO
from iwip_fmu.model.plant import Plant, PlantConfig, n_substeps
from iwip_fmu.orchestration.scenario import STATIC_INTERFACE, load_scenario, static_interface
from iwip_fmu.orchestration.ssp import SSD_PATH
from iwip_fmu.orchestration.studies.interop.container import OUTPUTS

pytestmark = pytest.mark.core

GATEWAY_SSD = SSD_PATH.with_name("SystemStructure_gateway.ssd")


@pytest.mark.parametrize("name", sorted(V.SPECS))
def test_every_real_has_a_known_unit_and_no_bracket_prefix(name):
    for v in V.SPECS[name].variables:
        assert not v.description.startswith("["), v.name
        if v.type == "Real":
            assert v.unit in V.UNITS, v.name
        if v.min is not None and v.start is not None:
            assert v.start >= v.min, v.name
        if v.max is not None and v.start is not None:
            assert v.start <= v.max, v.name


def test_physical_bounds():
    """The declared min is the smallest accepted value (issue 24 item 3; tests/test_declared_ranges.py)."""
    from iwip_fmu.model.params import FLOORS, GAIN_MIN, STEP_MIN

    for spec in (V.PLANT, V.CONTROLLER, V.OBSERVER):
        for n in ("i1", "i2", "l", "L", "m", "M"):
            assert 0.0 < spec.var(n).min == FLOORS[n]
        assert spec.var("g").min == 0.0  # g = 0 accepted
        assert spec.var("h").min == STEP_MIN > 0.0
    for n in ("k1", "k2", "alpha1"):
        assert V.CONTROLLER.var(n).min == GAIN_MIN > 0.0
    assert V.CONTROLLER.var("tau_max").min == 0.0
    assert V.OBSERVER.var("phi").min == GAIN_MIN
    assert (V.CONTROLLER.var("reading").min, V.CONTROLLER.var("reading").max) == (0, 1)


def test_table_defaults_are_the_model_defaults():
    assert {n: V.PLANT.var(n).start for n in PARAM_INFO} == DEFAULT.as_dict()
    opts = {f.name for f in fields(PlantConfig)} - {"params"}
    assert set(V.PLANT_OPTIONS) == opts
    cfg = PlantConfig()
    for n in opts - {"max_step"}:
        assert V.PLANT.var(n).start == getattr(cfg, n), n
    assert V.PLANT.var("max_step").start == 1e-3 and V.PLANT.var("max_step").unit == "s"


def test_units_have_si_exponents():
    assert V.UNITS["N.m"] == {"kg": 1, "m": 2, "s": -2}
    assert V.UNITS["rad/s"] == {"rad": 1, "s": -1}
    assert V.UNITS["kg.m2"] == {"kg": 1, "m": 2}
    assert V.UNITS["N.m/(rad/s)^0.5"] is None  # fractional exponents: no BaseUnit
    with pytest.raises(ValueError, match="unit 'furlong'"):
        V.Var("x", "parameter", "Real", 0.0, "furlong")


def test_static_interface_is_the_tables():
    assert set(STATIC_INTERFACE) == {"plant", "controller", "observer"}
    assert list(STATIC_INTERFACE["plant"]) == list(V.PLANT.names())
    assert STATIC_INTERFACE["controller"]["use_observer"].type == "Boolean"
    assert STATIC_INTERFACE["plant"]["max_step"].causality == "parameter"


def test_gateway_ssd_interface_without_built_fmus():
    """The gateway SSD names HardwareGateway: its interface comes from the table (proposal 1.9 finding)."""
    itf = static_interface(GATEWAY_SSD)
    assert list(itf["plant"]) == list(V.GATEWAY.names())
    sc = load_scenario("paper_dostw_gateway", interface=itf)
    assert sc.start_values["plant"]
    assert static_interface() == STATIC_INTERFACE


def test_derived_name_lists():
    assert plantcfg.X0_NAMES == V.X0_NAMES == ("theta1_0", "dtheta1_0", "theta2_0", "dtheta2_0")
    assert set(plantcfg.PLANT_OPTIONS) == set(V.PLANT_OPTIONS) - {"max_step"} - {
        v.name for v in V.MOTOR_VARS
    }
    assert set(plantcfg.PLANT_OPTIONS) <= set(V.GATEWAY.names("parameter"))
    assert list(OUTPUTS) == list(
        V.PLANT.names("output") + V.CONTROLLER.names("output") + V.OBSERVER.names("output")
    )


def test_n_substeps():
    c = PlantConfig(max_step=1e-3)
    assert [n_substeps(h, c) for h in (5e-4, 1e-3, 2e-3, 3e-3, 1.0000001e-3)] == [1, 1, 2, 3, 2]
    assert n_substeps(7e-3, PlantConfig()) == 1  # max_step = 0: substeps only (the C plant's rule)
    assert n_substeps(1e-3, PlantConfig(substeps=3, max_step=1e-3)) == 3


def test_plant_one_long_step_equals_substeps():
    a = Plant(PlantConfig(max_step=1e-3), (0.1, 0.0, 0.0, 0.0))
    b = Plant(PlantConfig(substeps=4), (0.1, 0.0, 0.0, 0.0))
    assert a.step(0.01, 0.0, 0.0, 4e-3) == b.step(0.01, 0.0, 0.0, 4e-3)


def test_controller_sample_at_constant_interval_equals_controller_update():
    cfg = ControllerConfig()
    w_a = w_b = 0.0
    sigma = 0.0
    for k in range(300):
        y = (0.05 * (1 - k / 300), 0.01 * k / 300, 2.0)
        w_a, tau_a, s_a, th_a = controller_update(w_a, y, (0.0, 0.0), cfg, 1e-3)
        w_b, tau_b, sigma, th_b = controller_sample(
            w_b, sigma, None if k == 0 else 1e-3, y, (0.0, 0.0), cfg
        )
        assert (tau_a, s_a, th_a) == (tau_b, sigma, th_b), k


def test_fmus_readme_exists_next_to_the_slave_scripts():
    assert (Path(__file__).resolve().parents[1] / "fmus" / "README.md").is_file()
