"""The master runs FMI 3.0 FMUs and mixed 2.0/3.0 systems from the same SSP (issue 13)."""

from __future__ import annotations

import hashlib
import json
import math
import shutil
from dataclasses import replace

import pytest
from fmi3_helpers import fmi3_fmus
from master_helpers import nan_scenario, read_csv, short

from iwip_fmu.host.fmi3 import Fmi3Instance
from iwip_fmu.host.loading import load_fmu
from iwip_fmu.orchestration import CosimError, Master, load_scenario

pytestmark = pytest.mark.integration

#: the sha256 of results.csv of the FMI 2.0 runs (tests/test_results_pinned.py)
PINNED = {
    (
        "paper_stw",
        "gauss-seidel",
    ): "decc7e918d003eda48e4a0a928a35ebc2e48617c1560a4b18aa6941a1083f7bd",
    ("paper_stw", "jacobi"): "5c2e374edaf086454490bd0f69b7711518ac0a258d271d5b428a82cc97eb2e20",
    (
        "paper_dostw",
        "gauss-seidel",
    ): "f7987aab728ca22ce1208dedfe8694e0e8874a3aa74e6bf4ca5ce33b46592c38",
    ("paper_dostw", "jacobi"): "95ca8a3593f6b08ce7c86748d99daa5d96b5b7328b4611e0a03d7db06ea4c82c",
    (
        "paper_stw_levant",
        "gauss-seidel",
    ): "506a3b82e21cbd049d77b72a95dd878bac8681daa726c49e6380324303fcf017",
    (
        "paper_dostw_levant",
        "gauss-seidel",
    ): "b4bd06e2d8be7a9bbcca24ec009c4c7eabb7299b5a3e6a8ce71e3f8e11c4d966",
    (
        "tilt_recovery",
        "gauss-seidel",
    ): "16faf8c2f9ded8c295446e912513095a16b482e1b0b8b9a28511e6067db5c739",
}


@pytest.fixture(scope="module")
def fmu_dir3():
    return next(iter(fmi3_fmus().values())).parent


@pytest.fixture(scope="module")
def master3(fmu_dir3):
    return Master(fmu_dir=fmu_dir3)


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_the_master_loads_them_as_fmi3(master3):
    assert all(f.fmi_major == 3 and f.fmi_version == "3.0" for f in master3.fmus.values())
    f = master3.fmus["plant"]
    assert f.variables["tau"].type == "Real" and f.variables["tau"].fmi_type == "Float64"
    assert f.variables["time"].causality == "independent"
    assert f.feedthrough()["theta1"] == set()


@pytest.mark.parametrize("name,scheme", sorted(PINNED))
def test_paper_runs_are_byte_identical_to_fmi2(master3, tmp_path, name, scheme):
    sc = replace(load_scenario(name), scheme=scheme)
    res = master3.run(sc, out_dir=tmp_path, figure=False)
    assert _sha(res.out_dir / "results.csv") == PINNED[(name, scheme)], f"{name} ({scheme})"
    assert all(isinstance(i, Fmi3Instance) for i in master3.pool.values())


@pytest.mark.parametrize("stepper", ("python", "native"))
def test_both_steppers_serve_fmi3(master3, tmp_path, stepper):
    from stepping_native import require_native

    if stepper == "native":
        require_native()
    sc = short("paper_dostw", stop=2.0)
    a = master3.run(sc, out_dir=tmp_path / "a", figure=False, stepper=stepper)
    assert a.metrics["stepper"] == stepper
    b = master3.run(sc, out_dir=tmp_path / "b", figure=False, stepper="python")  # noqa: F841
    assert _sha(tmp_path / "a" / "results.csv") == _sha(tmp_path / "b" / "results.csv")


@pytest.mark.parametrize("mix", ({"plant": 3}, {"controller": 3, "observer": 3}, {"observer": 3}))
def test_mixed_systems_equal_the_fmi2_run(fmu_dir, tmp_path, mix):
    """An SSP whose components are partly FMI 2.0 and partly FMI 3.0: same bytes."""
    files = {
        "plant": "IWIPPlant.fmu",
        "controller": "STWController.fmu",
        "observer": "DisturbanceObserver.fmu",
    }
    d = tmp_path / "mixed"
    d.mkdir()
    f3 = fmi3_fmus()
    for comp, file in files.items():
        shutil.copy(f3[file[:-4]] if mix.get(comp) == 3 else fmu_dir / file, d / file)
    m = Master(fmu_dir=d)
    assert {c for c, f in m.fmus.items() if f.fmi_major == 3} == set(mix)
    sc = replace(load_scenario("paper_dostw"), stop_time=5.0)
    a = m.run(sc, out_dir=tmp_path / "a", figure=False)
    b = Master(fmu_dir=fmu_dir).run(sc, out_dir=tmp_path / "b", figure=False)
    assert _sha(a.out_dir / "results.csv") == _sha(b.out_dir / "results.csv")


@pytest.mark.parametrize("stepper", ("python", "native"))
def test_failing_fmi3_fmu_names_the_fmi3_call_and_keeps_rows(master3, tmp_path, stepper):
    from stepping_native import require_native

    if stepper == "native":
        require_native()
    sc = load_scenario(nan_scenario(tmp_path))
    out = tmp_path / "out"
    with pytest.raises(CosimError) as e:
        master3.run(sc, out_dir=out, stepper=stepper)
    msg = str(e.value)
    assert msg.startswith("plant: fmi3DoStep failed at t = 1.000 s: "), msg
    assert "input 'd2' must be finite" in msg and msg.endswith("(status fmi3Error)")
    header, rows = read_csv(out / "results.csv")
    assert rows.shape[0] == 1001 and math.isnan(rows[-1, header.index("plant.d2")])
    assert json.loads((out / "metrics.json").read_text())["status"] == "failed"
    assert master3.run(short("paper_stw", stop=0.05)).metrics["n_samples"] == 51  # still usable


def test_bad_parameter_fails_in_initialisation_naming_fmi3(master3, tmp_path):
    d = short("paper_stw", stop=0.1)
    sc = replace(
        d, start_values={**d.start_values, "plant": {**d.start_values.get("plant", {}), "i2": -1.0}}
    )
    with pytest.raises(
        CosimError, match=r"plant: fmi3ExitInitializationMode failed at t = 0 s: .*'i2'.*fmi3Error"
    ):
        master3.run(sc, out_dir=tmp_path, figure=False)


def test_load_fmu_dispatches_on_the_version(fmu_dir):
    f2 = load_fmu(fmu_dir / "IWIPPlant.fmu", "plant")
    f3 = load_fmu(fmi3_fmus()["IWIPPlant"], "plant")
    assert (f2.fmi_major, f3.fmi_major) == (2, 3)
    assert f2.interface()["tau"] == f3.interface()["tau"]
