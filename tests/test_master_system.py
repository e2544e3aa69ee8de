"""The master's system (orchestration.master.system): connection checks, Gauss-Seidel order,
column layout, the SSP forms, loading errors; all before any FMI call."""

from __future__ import annotations

import shutil
import zipfile
from dataclasses import replace

import numpy as np
import pytest
from master_helpers import short, ssd_with

from iwip_fmu.orchestration import (
    FmuLoadError,
    Master,
    Scenario,
    ScenarioError,
    SspError,
    load_scenario,
    pack_ssp,
    write_ssp_folder,
)
from iwip_fmu.orchestration.master.system import gauss_seidel_order, layout
from iwip_fmu.orchestration.reference_adapter import reference_results
from iwip_fmu.orchestration.scenario import static_interface
from iwip_fmu.orchestration.ssp import SSD_PATH, read_ssd

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def master(fmu_dir) -> Master:
    return Master(fmu_dir=fmu_dir)


def test_gauss_seidel_order_from_declared_dependencies(master):
    assert master.order == ["plant", "observer", "controller"]
    assert gauss_seidel_order(master.system, master.fmus) == master.order


def test_columns(master):
    sc = load_scenario("paper_dostw")
    assert master.columns(sc) == [
        "time",
        "plant.theta1",
        "plant.dtheta1",
        "plant.theta2",
        "plant.dtheta2",
        "plant.d1",
        "plant.d2",
        "observer.d1_hat",
        "observer.d2_hat",
        "controller.tau",
        "controller.sigma",
        "controller.theta1d",
    ]
    assert master.columns(replace(sc, extra_outputs=()))[1:4] == [
        "plant.theta1",
        "plant.dtheta1",
        "plant.dtheta2",
    ]
    assert (
        master.layout("plant", sc)
        == layout(master.system, master.fmus, "plant", sc)
        == (
            ["plant.theta1", "plant.dtheta1", "plant.theta2", "plant.dtheta2"],
            ["plant.d1", "plant.d2"],
        )
    )


def test_the_tables_checked_at_parse_time_are_the_loaded_modelDescriptions(master):
    """The two name checks (tables when parsing, modelDescriptions in the master) agree."""
    tables, loaded = static_interface(master.system), master.interface()
    assert set(loaded) == set(tables) == {"plant", "observer", "controller"}
    for comp, variables in loaded.items():
        assert list(variables) == list(tables[comp]), comp
        for name, v in variables.items():
            t = tables[comp][name]
            assert (v.causality, v.variability, v.type) == (t.causality, t.variability, t.type)


def test_master_takes_the_commands_structure(fmu_dir):
    system = read_ssd(SSD_PATH)
    m = Master(system, fmu_dir)
    assert m.system is system
    assert {c: f.path for c, f in m.fmus.items()} == system.fmu_paths(fmu_dir)


def test_scenario_mismatch_with_the_fmu_names_the_fmu_and_variable(master, fmu_dir):
    # a name the tables accept but this FMU does not declare: the master's check names both
    itf = static_interface(master.system)
    itf["plant"] = {**itf["plant"], "phantom": itf["plant"]["theta1_0"]}
    sc = Scenario.from_dict({"plant": {"phantom": 1.0}}, source="mm", interface=itf)
    with pytest.raises(ScenarioError) as e:
        master.run(sc)
    msg = str(e.value)
    assert "\n" not in msg and "[plant] phantom: unknown key" in msg
    assert f"modelDescription of {fmu_dir / 'IWIPPlant.fmu'}" in msg


def test_algebraic_loop_is_refused(fmu_dir, tmp_path):
    # controller.tau -> observer.tau and observer.d1_hat -> controller.d1_hat: both feed through
    ssd = ssd_with(
        tmp_path,
        'startElement="plant" startConnector="theta1" endElement="observer" endConnector="theta1"',
        'startElement="controller" startConnector="sigma" endElement="observer" endConnector="theta1"',
    )
    with pytest.raises(
        SspError,
        match=r"algebraic loop through .*observer.*controller|algebraic loop through .*controller",
    ):
        Master(ssd=ssd, fmu_dir=fmu_dir)


def test_packed_ssp_is_read_by_fmpy_and_runs(fmu_dir, tmp_path):
    from fmpy.ssp.ssd import read_ssd as fmpy_read_ssd

    ssp = pack_ssp(fmu_dir, tmp_path / "iwip.ssp")
    with zipfile.ZipFile(ssp) as zf:
        assert set(zf.namelist()) == {
            "SystemStructure.ssd",
            "resources/IWIPPlant.fmu",
            "resources/STWController.fmu",
            "resources/DisturbanceObserver.fmu",
        }
    ssd = fmpy_read_ssd(str(ssp))
    assert sorted(c.name for c in ssd.system.elements) == ["controller", "observer", "plant"]
    assert len(ssd.system.connections) == 10
    sc = short("paper_dostw", stop=0.2)
    a = Master(ssd=ssp).run(sc)  # FMUs from the zip's resources/
    b = Master(ssd=write_ssp_folder(fmu_dir, tmp_path / "folder")).run(sc)  # the unpacked form
    ref = reference_results(sc)
    for r in (a, b):
        np.testing.assert_array_equal(
            r.results["plant.theta1"], ref["plant.theta1"]
        )  # bit for bit (issue 17 H7)


def test_swapping_the_plant_is_one_line(fmu_dir, tmp_path):
    other = tmp_path / "fmus"
    shutil.copytree(fmu_dir, other)
    shutil.copyfile(other / "IWIPPlant.fmu", other / "OtherPlant.fmu")
    text = SSD_PATH.read_text()
    swapped = text.replace('source="resources/IWIPPlant.fmu"', 'source="resources/OtherPlant.fmu"')
    diff = [(a, b) for a, b in zip(text.splitlines(), swapped.splitlines()) if a != b]
    assert len(diff) == 1
    ssd = tmp_path / "SystemStructure.ssd"
    ssd.write_text(swapped)
    m = Master(ssd=ssd, fmu_dir=other)
    assert m.fmus["plant"].path.name == "OtherPlant.fmu"
    sc = short("paper_stw", stop=0.1)
    assert np.array_equal(m.run(sc).results["plant.theta1"], reference_results(sc)["plant.theta1"])


def test_ssp_with_a_wrong_variable(fmu_dir, tmp_path):
    # connector and connection renamed consistently: only the FMU knows the name is wrong
    ssd = ssd_with(tmp_path, "theta1d", "theta1_desired")
    with pytest.raises(
        SspError,
        match=r"component 'controller' \(STWController.fmu\) has no variable 'theta1_desired'|"
        r"connector 'theta1_desired' is not a variable of STWController.fmu",
    ):
        Master(ssd=ssd, fmu_dir=fmu_dir)
    text = SSD_PATH.read_text().replace(
        'startConnector="d1_hat" endElement="controller" endConnector="d1_hat"',
        'startConnector="d1_hat" endElement="controller" endConnector="d1_hat"/>'
        '<ssd:Connection startElement="plant" startConnector="d3" endElement="observer" endConnector="tau"',
    )
    # d3 is declared nowhere: caught while reading the SSD
    p = tmp_path / "b" / "SystemStructure.ssd"
    p.parent.mkdir()
    p.write_text(text)
    with pytest.raises(
        SspError,
        match=r"connection plant.d3 -> observer.tau: component 'plant' declares no connector 'd3'",
    ):
        Master(ssd=p, fmu_dir=fmu_dir)


def test_ssp_causality_mismatch(fmu_dir, tmp_path):
    ssd = ssd_with(
        tmp_path,
        'startElement="observer" startConnector="d1_hat" endElement="controller" endConnector="d1_hat"',
        'startElement="controller" startConnector="d1_hat" endElement="observer" endConnector="d1_hat"',
    )
    with pytest.raises(
        SspError,
        match=r"controller.d1_hat in STWController.fmu has causality 'input', expected 'output'",
    ):
        Master(ssd=ssd, fmu_dir=fmu_dir)


def test_missing_and_corrupt_fmus(fmu_dir, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FmuLoadError, match=r"plant: .*IWIPPlant.fmu: FMU not found"):
        Master(fmu_dir=empty)
    bad = tmp_path / "bad"
    shutil.copytree(fmu_dir, bad)
    (bad / "STWController.fmu").write_bytes(b"PK\x03\x04 this is not an FMU")
    with pytest.raises(FmuLoadError, match=r"controller: .*STWController.fmu: not a readable FMU"):
        Master(fmu_dir=bad)


def test_scenario_checked_against_the_fmus(master):
    with pytest.raises(
        ScenarioError,
        match=r"\[\[change\]\] target 'controller.theta1': this input is connected from plant.theta1",
    ):
        master.run(
            Scenario.from_dict(
                {"change": [{"time": 0.1, "target": "controller.theta1", "value": 0.0}]}, source="c"
            )
        )
    with pytest.raises(
        ScenarioError,
        match=r"\[\[pulse\]\] target 'plant.tau': this input is connected from controller.tau",
    ):
        master.run(
            Scenario.from_dict(
                {
                    "pulse": [
                        {"target": "plant.tau", "start": 0.1, "duration": 0.1, "magnitude": 1.0}
                    ]
                },
                source="p",
            )
        )


def test_options_are_checked(fmu_dir):
    with pytest.raises(
        ValueError, match=r"stepper must be one of auto, native, python; got 'fast'"
    ):
        Master(fmu_dir=fmu_dir, stepper="fast")
    with pytest.raises(
        ValueError, match=r"recorder must be one of auto, inline, process, none; got 'disk'"
    ):
        Master(fmu_dir=fmu_dir).run(short(), recorder="disk")
