"""The LQR baseline (issue 27) in third-party masters: the plain-C FMU in fmpy's simulate_fmu,
and the LQR loop (SystemStructure_lqr.ssd, paper_lqr) in ecos and libcosim against the fmpy
master: 0.0 difference on every signal."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu
from interop_helpers import ecos_or_skip, libcosim_or_skip

from iwip_fmu.export import lqr
from iwip_fmu.orchestration.studies.interop.crosscheck import SIGNALS, crosscheck

pytestmark = pytest.mark.interop


@pytest.fixture(scope="module")
def loop_dir(fmu_dir, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("lqr_xc_fmus")
    for f in Path(fmu_dir).glob("*.fmu"):
        shutil.copyfile(f, d / f.name)
    lqr.build_lqr(d, "2")
    return d


@pytest.mark.parametrize("v", ["2", "3"])
def test_fmpy_simulates_the_fmu_alone(tmp_path, v):
    f = lqr.build_lqr(tmp_path, v)
    r = simulate_fmu(
        str(f), stop_time=0.01, step_size=1e-3, start_values={"theta1": 0.01, "tau_max": 0.5}
    )
    assert np.all(r["tau"] == lqr.DEFAULT_GAINS[0] * 0.01)


def test_lqr_loop_in_ecos_and_libcosim_equals_the_fmpy_master(loop_dir, tmp_path):
    ecos_or_skip()
    libcosim_or_skip()
    out = tmp_path / "xc"
    (out / "fmus").mkdir(parents=True)
    # crosscheck stages the shipped SSD's FMUs; the LQR one is staged here
    shutil.copyfile(loop_dir / "LQRController.fmu", out / "fmus" / "LQRController.fmu")
    rep = crosscheck("paper_lqr", out=out, fmu_dir=loop_dir, tools=("ecos", "libcosim"))
    assert rep.failures == 0
    for tool in ("ecos", "libcosim"):
        assert rep.tools[tool].ok, rep.tools[tool].note
        for s in SIGNALS:
            assert rep.diffs[tool][s]["max_abs"] == 0.0, (tool, s)
