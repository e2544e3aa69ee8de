"""Scenario files, the SSD and the metrics; the shipped scenarios checked with the reference."""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from iwip_fmu.errors import IwipError
from iwip_fmu.model.controller import PRESETS
from iwip_fmu.orchestration import Scenario, ScenarioError, list_scenarios, load_scenario, read_ssd
from iwip_fmu.orchestration.metrics import compute_metrics
from iwip_fmu.orchestration.reference_adapter import reference_results, to_loop_config
from iwip_fmu.orchestration.scenario import (
    SCENARIO_DIR,
    STATIC_INTERFACE,
    scenario_system,
    static_interface,
)
from iwip_fmu.orchestration.ssp import SSD_PATH, SspError

pytestmark = pytest.mark.core

S = STATIC_INTERFACE
PAPER = ("paper_stw", "paper_dostw", "paper_stw_levant", "paper_dostw_levant")
SHIPPED = (
    "paper_stw",
    "paper_dostw",
    "paper_stw_levant",
    "paper_dostw_levant",
    "tilt_recovery",
    "mismatch",
    "encoder_noise",
)


def raw(name: str) -> dict:
    with open(SCENARIO_DIR / f"{name}.toml", "rb") as f:
        return tomllib.load(f)


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# --- loading --------------------------------------------------------------------------


def test_every_required_scenario_is_shipped():
    assert set(SHIPPED) <= set(list_scenarios())


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_load(name):
    sc = load_scenario(name, interface=S)
    assert (
        sc.name == name and sc.stop_time > 0 and sc.n_steps * sc.step == pytest.approx(sc.stop_time)
    )
    assert sc.scheme == "gauss-seidel"
    assert sc.description


def test_paper_scenarios_as_specified():
    for name, times, obs in (
        ("paper_stw", (10.0, 20.5), False),
        ("paper_dostw", (10.5, 21.0), True),
    ):
        sc = load_scenario(name, interface=S)
        assert sc.stop_time == 30.0 and sc.step == 1e-3
        assert [p.start for p in sc.pulses] == list(times)
        assert all(
            p.target == "plant.d1" and p.magnitude == 0.5 and p.duration == 0.05 for p in sc.pulses
        )
        assert sc.value("plant", "theta1_0") == 0.05
        assert sc.value("controller", "use_observer") is obs
        assert sc.presets["controller"] == "paper-torque"
        lev = load_scenario(name + "_levant", interface=S)
        assert lev.presets["controller"] == "levant-acceleration" and lev.pulses == sc.pulses


def test_preset_expands_and_explicit_keys_win():
    d = {"controller": {"preset": "levant-acceleration", "k2": 7.0}}
    sc = Scenario.from_dict(d, interface=S)
    g = PRESETS["levant-acceleration"]
    assert sc.start_values["controller"] == {
        "k1": g.k1,
        "k2": 7.0,
        "alpha1": g.alpha1,
        "reading": 1,
    }


def test_reading_alias():
    sc = Scenario.from_dict({"controller": {"reading": "acceleration"}}, interface=S)
    assert sc.value("controller", "reading") == 1
    with pytest.raises(
        ScenarioError, match=r"\[controller\] reading: expected one of torque, acceleration"
    ):
        Scenario.from_dict({"controller": {"reading": "speed"}}, interface=S)


def test_defaults():
    sc = Scenario.from_dict({}, source="empty", interface=S)
    assert (sc.stop_time, sc.step, sc.scheme, sc.pulses, sc.changes) == (
        30.0,
        1e-3,
        "gauss-seidel",
        (),
        (),
    )


def test_mismatch_is_plus_20_percent():
    from iwip_fmu.model.params import DEFAULT

    sc = load_scenario("mismatch", interface=S)
    for comp in ("controller", "observer"):
        for k, v in DEFAULT.scaled(1.2).as_dict().items():
            if k != "g":
                assert sc.value(comp, k) == v, (comp, k)
    assert not any(k in sc.start_values["plant"] for k in ("i1", "i2", "m"))


def test_encoder_noise_settings():
    sc = load_scenario("encoder_noise", interface=S)
    assert sc.value("plant", "encoder_cpr") == 4096 and sc.value("plant", "noise_std") == 0.002
    assert isinstance(sc.value("plant", "seed"), int)


# --- errors: one ScenarioError naming the file, the key and what was expected ----------------


@pytest.mark.parametrize(
    "text, pattern",
    [
        (
            "[simulation]\nstop_tme = 3.0\n",
            r"\[simulation\]: unknown key 'stop_tme' \(did you mean 'stop_time'\?\); expected one of: stop_time",
        ),
        ("[simulation]\nstep = 0.0\n", r"\[simulation\] step: expected a number > 0, got 0.0"),
        ("[simulation]\nstep = -1e-3\n", r"\[simulation\] step: expected a number > 0"),
        ('[simulation]\nstep = "1ms"\n', r"\[simulation\] step: expected a number, got str '1ms'"),
        (
            "[simulation]\nstop_time = 1.0005\nstep = 1e-3\n",
            r"\[simulation\] stop_time: expected a multiple of step = 0.001, got 1.0005",
        ),
        (
            '[simulation]\nscheme = "seidel"\n',
            r"\[simulation\] scheme: expected one of gauss-seidel, jacobi, got 'seidel'",
        ),
        (
            "[plantt]\ntheta1_0 = 0.1\n",
            r"top level: unknown key 'plantt' \(did you mean 'plant'\?\)",
        ),
        (
            "[plant]\ntheta1_O = 0.1\n",
            r"\[plant\] theta1_O: unknown key \(did you mean 'theta1_0'\?\); expected a parameter or input of 'plant'",
        ),
        (
            '[plant]\ntheta1_0 = "0.1"\n',
            r"\[plant\] theta1_0: expected a number \(Real variable\), got str '0.1'",
        ),
        (
            "[plant]\nsubsteps = 2.5\n",
            r"\[plant\] substeps: expected an integer \(Integer variable\), got float 2.5",
        ),
        (
            "[plant]\ntheta1 = 0.1\n",
            r"\[plant\] theta1: expected a parameter or input, but plant.theta1 has causality 'output'",
        ),
        (
            "[controller]\nuse_observer = 1\n",
            r"\[controller\] use_observer: expected true or false \(Boolean variable\), got int 1",
        ),
        (
            '[controller]\npreset = "paper"\n',
            r"\[controller\] preset: expected one of paper-torque, levant-acceleration, got 'paper'",
        ),
        (
            '[observer]\npreset = "paper-torque"\n',
            r"\[observer\] preset: presets apply to the controller only",
        ),
        (
            '[[pulse]]\ntarget = "plant.d1"\nstart = 1.0\nduration = 0.1\n',
            r"\[\[pulse\]\] #1: missing key 'magnitude'",
        ),
        (
            '[[pulse]]\ntarget = "plant.d1"\nstart = 1.0\nduration = 0.1\nmagnitude = 1\nwidth = 2\n',
            r"\[\[pulse\]\] #1: unknown key 'width'",
        ),
        (
            '[[pulse]]\ntarget = "plant.d3"\nstart = 1.0\nduration = 0.1\nmagnitude = 1\n',
            r"\[\[pulse\]\] #1 target: component 'plant' has no variable 'd3'",
        ),
        (
            '[[pulse]]\ntarget = "plant.theta1"\nstart = 1.0\nduration = 0.1\nmagnitude = 1\n',
            r"\[\[pulse\]\] #1 target: expected a Real input, but plant.theta1 is a Real output",
        ),
        (
            '[[pulse]]\ntarget = "d1"\nstart = 1.0\nduration = 0.1\nmagnitude = 1\n',
            r"\[\[pulse\]\] #1 target: expected \"component.variable\", got 'd1'",
        ),
        (
            '[[pulse]]\ntarget = "wheel.d1"\nstart = 1.0\nduration = 0.1\nmagnitude = 1\n',
            r"\[\[pulse\]\] #1 target: unknown component 'wheel'",
        ),
        (
            '[[pulse]]\ntarget = "plant.d1"\nstart = 1.0\nduration = 0.0\nmagnitude = 1\n',
            r"\[\[pulse\]\] #1 duration: expected a number > 0",
        ),
        (
            '[[pulse]]\ntarget = "plant.d1"\nstart = 40.0\nduration = 0.1\nmagnitude = 1\n',
            r"\[\[pulse\]\] #1 start: expected a time <= stop_time",
        ),
        (
            '[[change]]\ntime = 1.0\ntarget = "plant.i2"\nvalue = 1e-3\n',
            r"\[\[change\]\] #1 target: expected a tunable parameter or an input, but plant.i2 is a fixed parameter",
        ),
        (
            '[[change]]\ntime = 1.0\ntarget = "plant.d2"\nvalue = true\n',
            r"\[\[change\]\] #1 value: expected a number \(Real variable\), got bool True",
        ),
        (
            '[[change]]\ntime = 1.0\ntarget = "plant.d2"\n',
            r"\[\[change\]\] #1: missing key 'value'",
        ),
        ('[output]\nextra = "controller.sigma"\n', r"\[output\] extra: expected a list"),
        (
            '[output]\nextra = ["controller.sigmaa"]\n',
            r"\[output\] extra\[0\]: component 'controller' has no variable 'sigmaa' \(did you mean 'sigma'\?\)",
        ),
        (
            '[output]\nextra = ["controller.reading"]\n',
            r"\[output\] extra\[0\]: expected a Real variable",
        ),
        ("description = 3\n", r"description: expected a string, got int 3"),
        ("pulse = 3\n", r"pulse: expected an array of tables"),
        ("[simulation\n", r"TOML syntax error"),
    ],
)
def test_bad_scenarios_give_one_clear_error(tmp_path, text, pattern):
    p = write(tmp_path, text)
    with pytest.raises(ScenarioError, match=pattern) as e:
        load_scenario(p, interface=S)
    assert str(e.value).startswith(str(p) + ": ")
    assert "\n" not in str(e.value)
    assert isinstance(e.value, IwipError)


def test_missing_scenario_lists_the_shipped_ones():
    with pytest.raises(
        ScenarioError, match="no such scenario file or shipped scenario.*paper_dostw"
    ):
        load_scenario("no_such_scenario")


def test_system_must_exist(tmp_path):
    p = write(tmp_path, '[simulation]\nsystem = "nowhere.ssd"\n')
    with pytest.raises(ScenarioError, match=r"\[simulation\] system: expected an existing .ssd"):
        load_scenario(p, interface=S)


def test_nan_change_value_is_allowed_on_purpose():
    sc = Scenario.from_dict(
        {"change": [{"time": 1.0, "target": "plant.d2", "value": math.nan}]}, interface=S
    )
    assert math.isnan(sc.changes[0].value)


# --- the SSD ----------------------------------------------------------------------------


def test_ssd_components_and_wiring():
    s = read_ssd(SSD_PATH)
    assert {c: s.components[c].source for c in s.components} == {
        "plant": "resources/IWIPPlant.fmu",
        "observer": "resources/DisturbanceObserver.fmu",
        "controller": "resources/STWController.fmu",
    }
    conns = {(c.start, c.end) for c in s.connections}
    for y in ("theta1", "dtheta1", "dtheta2"):
        assert (f"plant.{y}", f"observer.{y}") in conns and (
            f"plant.{y}",
            f"controller.{y}",
        ) in conns
    assert ("controller.tau", "plant.tau") in conns and ("controller.tau", "observer.tau") in conns
    assert ("observer.d1_hat", "controller.d1_hat") in conns and (
        "observer.d2_hat",
        "controller.d2_hat",
    ) in conns
    assert len(conns) == 10
    # every input of every component is driven, except the plant's disturbance inputs
    ends = {c.end for c in s.connections}
    for comp in s.components.values():
        for name, kind in comp.connectors.items():
            if kind == "input":
                assert f"{comp.name}.{name}" in ends or f"{comp.name}.{name}" in (
                    "plant.d1",
                    "plant.d2",
                )


def test_ssd_is_schema_valid_ssp_1_0():
    from fmpy.ssp.ssd import validate_tree
    from lxml import etree

    root = etree.parse(str(SSD_PATH)).getroot()
    assert root.get("version") == "1.0"
    validate_tree(root, "SystemStructureDescription.xsd")


def test_read_ssd_checks_the_schema_without_fmpy(tmp_path):
    """read_ssd validates against the SSP 1.0 XSD (fmpy's schema file, fmpy not imported)."""
    p = tmp_path / "SystemStructure.ssd"
    p.write_text(SSD_PATH.read_text().replace("<ssd:System ", '<ssd:System bogus="1" ', 1))
    with pytest.raises(SspError, match=r"(?s)Failed to validate .*attribute 'bogus'") as e:
        read_ssd(p)
    assert str(e.value).startswith(f"{p}: ")
    assert read_ssd(p, validate=False).components  # the schema check is what refused it


def test_ssd_connection_to_undeclared_connector(tmp_path):
    text = SSD_PATH.read_text().replace(
        'startElement="plant" startConnector="theta1" endElement="observer"',
        'startElement="plant" startConnector="theta1x" endElement="observer"',
    )
    p = tmp_path / "SystemStructure.ssd"
    p.write_text(text)
    with pytest.raises(
        SspError,
        match=r"connection plant.theta1x -> observer.theta1: component 'plant' declares no connector 'theta1x'",
    ):
        read_ssd(p)
    with pytest.raises(SspError, match="SystemStructure.ssd"):
        read_ssd(tmp_path)  # the folder form


def test_ssd_bad_xml_and_missing(tmp_path):
    p = tmp_path / "x.ssd"
    p.write_text("<ssd:SystemStructureDescription")
    with pytest.raises(SspError, match="cannot parse the SSD"):
        read_ssd(p)
    with pytest.raises(SspError, match="no such"):
        read_ssd(tmp_path / "none.ssd")
    bad = tmp_path / "bad.ssp"
    bad.write_bytes(b"not a zip")
    with pytest.raises(SspError, match="not a valid SSP"):
        read_ssd(bad)


# --- metrics ---------------------------------------------------------------------------


def test_names_come_from_the_tables_of_the_ssds_fmus(tmp_path):
    """Parsing reads the SSD, never an FMU: the interface is the declaration tables of the FMUs
    its sources name; a component whose FMU has no table is left to the master's check."""
    text = SSD_PATH.read_text().replace("resources/IWIPPlant.fmu", "resources/OtherPlant.fmu")
    (tmp_path / "SystemStructure.ssd").write_text(text)
    system = read_ssd(tmp_path / "SystemStructure.ssd")
    itf = static_interface(system)
    assert itf["plant"] is None and itf["controller"] == STATIC_INTERFACE["controller"]
    d = {
        "plant": {"anything": 1.0},
        "controller": {"k1": 2.0},
        "pulse": [{"target": "plant.d9", "start": 0.1, "duration": 0.1, "magnitude": 1.0}],
        "output": {"extra": ["plant.whatever"]},
    }
    sc = Scenario.from_dict(d, source="open", interface=itf)
    assert sc.start_values["plant"] == {"anything": 1.0}
    with pytest.raises(ScenarioError, match=r"\[controller\] k9: unknown key"):
        Scenario.from_dict({"controller": {"k9": 1.0}}, source="open", interface=itf)
    p = tmp_path / "s.toml"
    p.write_text('[simulation]\nsystem = "SystemStructure.ssd"\n[plant]\nanything = 1\n')
    assert scenario_system(p) == (tmp_path / "SystemStructure.ssd").resolve()
    assert load_scenario(p).start_values["plant"] == {"anything": 1}  # its own SSD's tables
    assert scenario_system("paper_stw") is None
    with pytest.raises(SspError, match="cannot parse the SSD"):
        static_interface(tmp_path / "s.toml")  # an unreadable SSD is an error, no fallback


def test_metrics_on_a_synthetic_run():
    h = 1e-3
    t = np.arange(0, 10 + h / 2, h)
    th = 0.05 * np.exp(-t)
    th[(t >= 5.0)] = 0.01 * np.exp(-(t[t >= 5.0] - 5.0) * 3)  # a push at 5 s
    tau = np.sin(t)
    w = 2 * t
    m = compute_metrics(
        {"time": t, "plant.theta1": th, "controller.tau": tau, "plant.dtheta2": w}, [5.0]
    )
    assert m["peak_abs_theta1_after_event"] == [{"time": 5.0, "peak_abs_theta1": 0.01, "at": 5.0}]
    # |theta1| < 1e-3 from 5 + ln(10)/3 s on
    assert m["settling_time"] == pytest.approx(math.log(10) / 3, abs=2 * h)
    assert m["ise_theta1"] == pytest.approx(
        0.05**2 / 2 * (1 - math.exp(-10)) + 0.01**2 / 6, rel=1e-3
    )
    assert m["tau_rms"] == pytest.approx(np.sqrt(np.mean(np.sin(t) ** 2)))
    assert m["tau_peak_abs"] == pytest.approx(1.0, abs=1e-6)
    assert m["tau_total_variation"] == pytest.approx(np.abs(np.diff(tau)).sum())
    assert m["dtau_std"] == pytest.approx(np.diff(tau).std())
    assert m["final_dtheta2"] == pytest.approx(20.0) and m["peak_abs_dtheta2"] == pytest.approx(
        20.0
    )
    assert m["upright"] is True


def test_metrics_never_settling_and_reference_names():
    t = np.linspace(0, 1, 11)
    m = compute_metrics({"time": t, "theta1": np.full(11, 0.1), "tau": np.zeros(11)}, [])
    assert (
        m["settling_time"] is None
        and m["upright"] is False
        and m["peak_abs_theta1_after_event"] == []
    )


# --- the shipped scenarios with the monolithic reference (same semantics as the master) -----


def test_loop_config_conversion():
    sc = load_scenario("mismatch", interface=S)
    cfg = to_loop_config(sc)
    assert cfg.x0 == (0.05, 0.0, 0.0, 0.0)
    assert (
        cfg.controller.params.i1 == pytest.approx(1.2 * 0.031468)
        and cfg.plant.params.i1 == 0.031468
    )
    assert cfg.controller.use_observer and cfg.observer.tau_lag == 0
    assert to_loop_config(replace(sc, scheme="jacobi")).observer.tau_lag == 1
    with pytest.raises(ValueError, match="no \\[\\[change\\]\\]"):
        to_loop_config(
            Scenario.from_dict(
                {"change": [{"time": 1.0, "target": "plant.d2", "value": 0.1}]}, interface=S
            )
        )


@pytest.mark.parametrize("scheme", ("gauss-seidel", "jacobi"))
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_end_upright_in_the_reference(name, scheme):
    sc = replace(load_scenario(name, interface=S), scheme=scheme)
    r = reference_results(sc)
    assert np.all(np.isfinite(r["plant.theta1"]))
    final = abs(r["plant.theta1"][-1])
    print(f"{name} {scheme}: |theta1({sc.stop_time:g} s)| = {final:.3e} rad")
    assert final < 1e-3
