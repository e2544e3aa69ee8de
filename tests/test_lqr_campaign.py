"""A campaign maps the recoverable push of a controller FMU that is not ours (issue 27, item 5):
``orchestration/campaigns/lqr_push_map.toml`` runs the LQR baseline (base scenario ``paper_lqr``:
``SystemStructure_lqr.ssd`` with ``LQRController.fmu`` as the controller)."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest

from iwip_fmu.export import lqr
from iwip_fmu.orchestration.cli import main

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def fmus(fmu_dir, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("lqr_sweep_fmus")
    for f in Path(fmu_dir).glob("*.fmu"):
        shutil.copyfile(f, d / f.name)
    lqr.build_lqr(d, "2")
    return d


def test_campaign_lists_the_lqr_grid(fmus, capsys):
    assert main(["sweep", "lqr_push_map", "--list", "--fmu-dir", str(fmus)]) == 0
    rows = [ln for ln in capsys.readouterr().out.splitlines() if ln[:1].isdigit()]
    assert len(rows) == 6 * 3 * 2
    assert all(r.split()[1] == "LQR" for r in rows)


def test_campaign_runs_the_lqr_fmu(fmus, tmp_path):
    out = tmp_path / "sweep"
    args = ["sweep", "lqr_push_map", "--fmu-dir", str(fmus), "--out", str(out)]
    # --limit 2 of 36: exit 2 = "cases missing, rerun to resume"
    assert main(args + ["--workers", "0", "--limit", "2", "--no-figures", "-q"]) == 2
    with open(out / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["scheme"] for r in rows] == ["LQR", "LQR"]
    assert all(r["status"] == "ok" and r["success"] == "True" for r in rows)
    assert float(rows[0]["push.magnitude"]) == 0.5
