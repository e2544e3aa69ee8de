"""The actuator section of ``iwip-fmu compare`` (issue 14): a fresh run against the committed report."""

from __future__ import annotations

from pathlib import Path

import pytest

from iwip_fmu.orchestration.studies.compare.actuator import (
    MOTORS_COMPARED,
    actuator_verdict_rows,
    motor_verdict_rows,
    run_actuator_study,
)
from iwip_fmu.orchestration.studies.compare.cases import CLAIMS

pytestmark = [pytest.mark.integration, pytest.mark.slow]

DOCS = Path(__file__).resolve().parents[1] / "docs" / "paper-reproduction.md"


@pytest.fixture(scope="module")
def study(fmu_dir) -> dict:
    return run_actuator_study(fmu_dir, quick=True)


def test_committed_report_has_the_actuator_verdicts_of_a_fresh_run(study):
    committed = DOCS.read_text()
    assert "## Actuator: the claims on a current-controlled DC motor" in committed
    rows = actuator_verdict_rows(committed)
    assert rows[0].startswith("| verdicts · ideal |")
    assert rows[1:] == motor_verdict_rows(study)  # the main-case runs are complete in --quick
    assert len(rows) == 1 + 2 * len(MOTORS_COMPARED)
    for motor in MOTORS_COMPARED:
        for key in ("delivered", "anti-windup", "commanded"):
            assert (
                f"| {motor} |" in committed and study["rows"][f"{motor}|{key}|DO-STW"] is not None
            )


def test_ideal_row_repeats_the_main_comparison(study):
    committed = DOCS.read_text()
    ideal = actuator_verdict_rows(committed)[0].split(" | ")[2:]
    ideal[-1] = ideal[-1].rstrip(" |")
    line = next(
        ln
        for ln in committed.splitlines()
        if ln.startswith("| nominal (equal timing) | paper-torque |")
    )
    assert ideal == line.split(" | ")[2:-1] + [line.split(" | ")[-1].rstrip(" |")]
    assert len(ideal) == len(CLAIMS)


def test_gimbal_motor_cannot_hold_the_paper_pendulum(study):
    for variant in ("STW", "DO-STW"):
        r = study["rows"][f"gimbal-gm4108|delivered|{variant}"]
        assert r["fell_at"] is not None and r["fell_at"] < 10.0  # before the first push
        assert r["peak_abs_dtheta2"] <= study["motors"]["gimbal-gm4108"]["free_speed"] * 1.1
        assert (
            r["bisection"]["largest_recovered"] == 0.0
            and r["bisection"]["no_push_recovered"] is False
        )
    assert all(
        v["verdict"] == "NOT ASSESSABLE"
        for v in study["claims"]["gimbal-gm4108|delivered"].values()
    )


def test_neo550_saturates_briefly_and_recovers_the_paper_push(study):
    for variant in ("STW", "DO-STW"):
        r = study["rows"][f"neo550-vesc|delivered|{variant}"]
        assert r["fell_at"] is None
        assert 0.0 < r["saturated_fraction"] < 0.1
        assert r["peak_abs_dtheta2"] < study["motors"]["neo550-vesc"]["free_speed"]
        assert r["bisection"]["largest_recovered"] >= 0.5  # the paper push is recovered
        assert r["bisection"]["smallest_failed"] is not None  # and a push that is not exists


def test_commanded_torque_makes_d2_hat_estimate_the_shortfall(study):
    for motor in MOTORS_COMPARED:
        fed_cmd = study["rows"][f"{motor}|commanded|DO-STW"]["peak_abs_d2_hat"]
        fed_tm = study["rows"][f"{motor}|delivered|DO-STW"]["peak_abs_d2_hat"]
        assert fed_cmd > 0.1 and fed_cmd > 100 * fed_tm
