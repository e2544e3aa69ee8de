"""``iwip-fmu compare --controller PATH.fmu [--label NAME]`` (issue 27): any controller FMU as the
third column next to STW and DO-STW; the LQR baseline by default.

The swap by SSD gives the numbers of the shipped LQR loop (SystemStructure_lqr.ssd); DO-STW's
verdicts against the third controller follow the claim rule on the numbers; a wrong interface is
refused in one line naming what differs, before anything is written.
"""

from __future__ import annotations

import copy
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from iwip_fmu.export import lqr
from iwip_fmu.orchestration import Master, load_scenario
from iwip_fmu.orchestration.cli import main
from iwip_fmu.orchestration.ssp import read_ssd
from iwip_fmu.orchestration.studies.compare import Runner, main_case
from iwip_fmu.orchestration.studies.compare.cases import PRESETS_COMPARED
from iwip_fmu.orchestration.studies.compare.foreign import (
    Foreign,
    ForeignCase,
    foreign_ssd,
    run_foreign_study,
)
from iwip_fmu.orchestration.studies.compare.foreign_report import foreign_lines, foreign_verdicts
from iwip_fmu.orchestration.studies.compare.metrics import run_metrics

pytestmark = pytest.mark.integration

SSD_LQR = Path(lqr.__file__).resolve().parents[3] / "orchestration" / "SystemStructure_lqr.ssd"


@pytest.fixture(scope="module")
def lqr_fmu(tmp_path_factory) -> Path:
    return lqr.build_lqr(tmp_path_factory.mktemp("lqr_c"), "2")


def _variant(src: Path, dst: Path, old: bytes, new: bytes) -> Path:
    with zipfile.ZipFile(src) as z, zipfile.ZipFile(dst, "w") as o:
        for n in z.namelist():
            b = z.read(n)
            if n == "modelDescription.xml":
                assert old in b
                b = b.replace(old, new)
            o.writestr(n, b)
    return dst


def test_foreign_ssd_keeps_the_connected_connectors(lqr_fmu, tmp_path):
    s = read_ssd(foreign_ssd(lqr_fmu, tmp_path))
    comp = s.components["controller"]
    assert comp.source == lqr_fmu.resolve().as_uri()
    assert set(comp.connectors) == {"theta1", "dtheta1", "dtheta2", "d1_hat", "d2_hat", "tau"}
    assert s.connections == read_ssd(SSD_LQR).connections  # the same wiring, by name


@pytest.mark.parametrize("case", ["unit", "missing input", "causality", "no file"])
def test_wrong_interface_is_refused_in_one_line(lqr_fmu, fmu_dir, tmp_path, capsys, case):
    if case == "unit":
        fmu = _variant(
            lqr_fmu,
            tmp_path / "BadUnit.fmu",
            b'initial="calculated">\n      <Real unit="N.m" />',
            b'initial="calculated">\n      <Real unit="rad" />',
        )
        words = ["connector 'tau' has unit 'N.m' in the SSD, the FMU declares unit 'rad'"]
    elif case == "missing input":
        fmu = _variant(lqr_fmu, tmp_path / "NoRate.fmu", b'name="dtheta2"', b'name="omega2"')
        words = ["'dtheta2'", "NoRate.fmu"]
    elif case == "causality":
        fmu = Path(fmu_dir) / "IWIPPlant.fmu"
        words = ["controller.theta1", "causality 'output'"]
    else:
        fmu, words = tmp_path / "missing.fmu", ["no such file"]
    out = tmp_path / "out"
    rc = main(
        ["compare", "--quick", "-q", "--out", str(out), "--fmu-dir", str(fmu_dir)]
        + ["--controller", str(fmu)]
    )
    err = [ln for ln in capsys.readouterr().err.splitlines() if "error:" in ln]
    assert rc == 1 and len(err) == 1 and not out.exists()
    assert err[0].startswith(f"iwip-fmu compare: error: --controller {fmu}")
    for w in words:
        assert w in err[0], err[0]


@pytest.fixture(scope="module")
def study(fmu_dir, lqr_fmu) -> tuple[dict, dict]:
    r = Runner(fmu_dir)
    mm = {
        f"{p}|{v}": r.run(main_case(p, v, "equal")).metrics
        for p in PRESETS_COMPARED
        for v in ("STW", "DO-STW")
    }
    f = run_foreign_study(Foreign(lqr_fmu, "MyLQR"), fmu_dir, True, mm)
    return f, mm


def test_swap_by_ssd_equals_the_shipped_lqr_loop(study, fmu_dir, lqr_fmu, tmp_path):
    """The third column's paper run is the shipped paper_lqr loop, metric for metric."""
    f, _ = study
    d = tmp_path / "fmus"
    shutil.copytree(fmu_dir, d)
    shutil.copyfile(lqr_fmu, d / "LQRController.fmu")
    res = Master(SSD_LQR, fmu_dir=d).run(load_scenario("paper_lqr"), figure=False).results
    case = ForeignCase("paper-torque", False, (10.0, 20.5), label_="MyLQR")
    want = run_metrics({k: np.asarray(v) for k, v in res.items()}, case)
    got = f["main"]["metrics"]
    for a, b in zip(want["pushes"], got["pushes"]):
        for k in ("peak_abs_theta1", "settling_time", "crossings_theta1", "dtau_std"):
            assert a[k] == b[k], k
    assert got["recovered"] and f["label"] == "MyLQR"


def test_verdicts_follow_the_numbers(study):
    f, mm = copy.deepcopy(study)
    data = {
        "foreign": f,
        "main": {
            f"{k.split('|')[0]}|equal|{k.split('|')[1]}": {"metrics": m} for k, m in mm.items()
        },
        "sensitivity": {},
        "robustness": {},
        "bisection": {
            f"{p}|{v}": {"largest_recovered": 1.0}
            for p in PRESETS_COMPARED
            for v in ("STW", "DO-STW")
        },
    }
    f["sensitivity"], f["robustness"] = {}, {}
    foreign_verdicts(data)
    third = f["main"]["metrics"]["pushes"]
    for p in PRESETS_COMPARED:
        do = mm[f"{p}|DO-STW"]["pushes"]
        c3 = [do[i]["peak_abs_theta1"] < third[i]["peak_abs_theta1"] for i in range(2)]
        want = "HOLDS" if all(c3) else ("DOES NOT HOLD" if not any(c3) else "MIXED")
        assert f["verdicts"]["paper"][p]["C3"] == want
        c1 = [do[i]["settling_time"] < third[i]["settling_time"] for i in range(2)]
        want = "HOLDS" if all(c1) else ("DOES NOT HOLD" if not any(c1) else "MIXED")
        assert f["verdicts"]["paper"][p]["C1"] == want
    text = "\n".join(foreign_lines(data))
    assert "## A third controller: MyLQR" in text and "DO-STW better than MyLQR" in text


def test_quick_study_runs_the_applicable_rows_only(study):
    f, _ = study
    assert set(f["sensitivity"]) <= {"mag-x2"} and "alpha1-x2" not in f["sensitivity"]
    assert f["bisection"]["largest_recovered"] > 0
    assert set(f["motors"]) == {"gimbal-gm4108", "neo550-vesc"}
