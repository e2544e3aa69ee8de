"""FMI Cross-Check references (``tests/data/xc``): each FMU alone, run by fmpy from the shipped
``<Model>_in.csv`` / ``_ref.opt``, reproduces the shipped ``<Model>_ref.csv``.

The references come from the reference core (``scripts/make_xc_reference.py`` ->
``fmi_xc.core_references``), never from the FMUs. Tolerance: 1e-12 absolute per sample
(measured 0.0) and fmpy's own cross-check judgement ``fmpy.util.validate_result`` = 0.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from interop_helpers import built_fmus

pytestmark = pytest.mark.fmu

ROOT = Path(__file__).resolve().parents[1]
XC_DIR = ROOT / "tests" / "data" / "xc"
MODELS = ("IWIPPlant", "STWController", "DisturbanceObserver")
TOL = 1e-12


@pytest.fixture(scope="module")
def project_fmus(tmp_path_factory):
    return built_fmus(tmp_path_factory)


def test_shipped_files_follow_the_cross_check_rules():
    from fmpy import read_model_description  # noqa: F401  (the test needs fmpy like the others)

    from iwip_fmu.model.variables import SPECS
    from iwip_fmu.orchestration.studies.interop.fmi_xc import MAX_BYTES, read_xc_csv

    assert sorted(p.name for p in XC_DIR.iterdir()) == sorted(MODELS)
    for m in MODELS:
        f = XC_DIR / m
        assert sorted(p.name for p in f.iterdir()) == sorted(
            f"{m}{s}" for s in ("_in.csv", "_ref.csv", "_ref.opt")
        )
        opt = dict(line.split(", ", 1) for line in (f / f"{m}_ref.opt").read_text().splitlines())
        assert {"StartTime", "StopTime", "StepSize", "RelTol"} <= set(opt)
        for name in (f"{m}_ref.csv", f"{m}_in.csv"):
            p = f / name
            assert p.stat().st_size <= MAX_BYTES
            head = p.read_text().splitlines()[0]
            assert head.startswith('"time",') and all(
                c.startswith('"') and c.endswith('"') for c in head.split(",")
            )
        ref, ins = read_xc_csv(f / f"{m}_ref.csv"), read_xc_csv(f / f"{m}_in.csv")
        assert list(ins)[1:] == list(SPECS[m].names("input")) and list(ref)[1:] == list(
            SPECS[m].names("output")
        )
        assert ref["time"][0] == float(opt["StartTime"]) and ref["time"][-1] == pytest.approx(
            float(opt["StopTime"])
        )
        assert 200 <= len(ref["time"]) <= 1000 and np.all(np.diff(ref["time"]) > 0)
    # the inputs excite the FMUs: the push reaches the plant, the pendulum moves, the observer sees it
    plant = read_xc_csv(XC_DIR / "IWIPPlant" / "IWIPPlant_ref.csv")
    assert np.max(np.abs(plant["theta1"])) > 1e-3
    obs = read_xc_csv(XC_DIR / "DisturbanceObserver" / "DisturbanceObserver_ref.csv")
    assert np.max(obs["d1_hat"]) > 0.1


def test_generator_reproduces_the_shipped_files(tmp_path):
    """``scripts/make_xc_reference.py`` (the reference core, no FMU) writes the shipped files byte for byte."""
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]),
    )
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "make_xc_reference.py"), str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    for m in MODELS:
        for s in ("_in.csv", "_ref.csv", "_ref.opt"):
            assert (tmp_path / m / f"{m}{s}").read_bytes() == (
                XC_DIR / m / f"{m}{s}"
            ).read_bytes(), f"{m}{s}"


@pytest.mark.parametrize("model", MODELS)
def test_fmu_reproduces_the_reference(project_fmus, model):
    """fmpy runs the FMU alone from the shipped inputs: within 1e-12 of the core's reference, fmpy's
    validate_result accepts it."""
    from iwip_fmu.orchestration.studies.interop.fmi_xc import check_against_reference

    d = check_against_reference(project_fmus / f"{model}.fmu", XC_DIR / model)
    assert d.pop("fmpy.validate_result") == 0.0
    assert max(d.values()) <= TOL, d


def test_a_wrong_reference_is_caught(project_fmus, tmp_path):
    """The comparison can fail: one reference sample moved by 1e-9 is reported."""
    import shutil

    from iwip_fmu.orchestration.studies.interop.fmi_xc import (
        check_against_reference,
        read_xc_csv,
        write_xc_csv,
    )

    d = tmp_path / "IWIPPlant"
    shutil.copytree(XC_DIR / "IWIPPlant", d)
    ref = read_xc_csv(d / "IWIPPlant_ref.csv")
    ref["theta1"][200] += 1e-9
    write_xc_csv(d / "IWIPPlant_ref.csv", ref)
    diffs = check_against_reference(project_fmus / "IWIPPlant.fmu", d)
    assert diffs["theta1"] == pytest.approx(1e-9, rel=1e-3) and diffs["dtheta1"] <= TOL


def test_fmi_cross_check_files(project_fmus, tmp_path):
    """``iwip-fmu crosscheck --fmi-files DIR``: the cross-check folder layout with the FMU and the core's files."""
    from interop_helpers import check_cross_check_folder

    from iwip_fmu.orchestration.cli import main

    assert main(["crosscheck", "--fmi-files", str(tmp_path), "--fmu-dir", str(project_fmus)]) == 0
    root = next((tmp_path / "fmus" / "2.0" / "cs" / "linux64" / "iwip-fmu").iterdir())
    assert sorted(f.name for f in root.iterdir()) == sorted(MODELS)
    for m in MODELS:
        f = root / m
        for suffix in (".fmu", "_ref.csv", "_ref.opt", "_in.csv"):
            assert (f / f"{m}{suffix}").is_file(), f"{m}{suffix}"
        for s in ("_in.csv", "_ref.csv", "_ref.opt"):  # the same files as shipped
            assert (f / f"{m}{s}").read_bytes() == (XC_DIR / m / f"{m}{s}").read_bytes()
        assert max(check_cross_check_folder(f).values()) <= TOL
    assert not (tmp_path / "_work").exists()


def test_fmi_xc_csv_rules(tmp_path):
    from iwip_fmu.orchestration.studies.interop.fmi_xc import write_xc_csv

    p = write_xc_csv(
        tmp_path / "a.csv", {"time": np.array([0.0, 0.5]), "y": np.array([1.0, -2.5e-7])}
    )
    assert p.read_text() == textwrap.dedent("""\
        "time","y"
        0.0,1.0
        0.5,-2.5e-07
        """)
    with pytest.raises(ValueError):
        write_xc_csv(tmp_path / "b.csv", {"y": np.zeros(2), "time": np.zeros(2)})
    assert os.path.getsize(p) < 100
