"""``iwip-fmu compare``: STW vs DO-STW through the master, the claims of Sec. V, the generated report.

The command runs once (``--quick``: the main comparison, hence every claim line, in full;
reduced sensitivity, robustness and bisection) into a temporary folder with the FMUs built
for this session. The numeric assertions state what the simulation shows, claim by claim:
where a claim of the paper does not hold, the test asserts the opposite relation that does
hold (the report states the same with its numbers).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from iwip_fmu.fileio import jsonable
from iwip_fmu.orchestration.cli import main
from iwip_fmu.orchestration.studies.compare import (
    CLAIMS,
    FAILS,
    HOLDS,
    MIXED,
    PRESETS_COMPARED,
    TIMINGS,
    VARIANTS,
    Runner,
    main_case,
    verdict_lines,
)

REPO_ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.integration

DOCS = REPO_ROOT / "docs" / "paper-reproduction.md"
PUSHES = (0, 1)


@pytest.fixture(scope="module")
def generated(fmu_dir, tmp_path_factory) -> Path:
    """``iwip-fmu compare --quick --out TMP --fmu-dir <session FMUs>`` through the CLI entry point."""
    out = tmp_path_factory.mktemp("compare")
    assert (
        main(["compare", "--quick", "--quiet", "--out", str(out), "--fmu-dir", str(fmu_dir)]) == 0
    )
    return out


@pytest.fixture(scope="module")
def data(generated) -> dict:
    return json.loads((generated / "paper-reproduction.json").read_text())


def metrics(data: dict, preset: str, timing: str, variant: str) -> dict:
    return data["main"][f"{preset}|{timing}|{variant}"]["metrics"]


def pair(data, preset, timing):
    return metrics(data, preset, timing, "STW"), metrics(data, preset, timing, "DO-STW")


# --------------------------------------------------------------------------- the report and figures


def test_report_figures_and_json_are_written(generated):
    md = (generated / "paper-reproduction.md").read_text()
    figs = sorted((generated / "figures").glob("*.png"))
    want = {f"fig{n}_{p}_{t}.png" for n in (3, 4, 5) for p in PRESETS_COMPARED for t in TIMINGS}
    assert {f.name for f in figs} == want
    for f in figs:
        b = f.read_bytes()
        assert b[:8] == b"\x89PNG\r\n\x1a\n" and len(b) > 10_000
        assert f"](figures/{f.name})" in md
    for section in (
        "## Claims of Sec. V",
        "## Metrics",
        "## Figures",
        "## Ambiguities",
        "## Sensitivity",
        "## Robustness",
        "### Largest recoverable push",
        "## Summary",
    ):
        assert section in md
    for what in ("(22)", "(28)", "units of K1", "push magnitude and duration", "sample time"):
        assert what in md


def test_every_claim_has_a_verdict_line_per_preset_and_timing(generated):
    lines = verdict_lines((generated / "paper-reproduction.md").read_text())
    assert len(lines) == len(CLAIMS) * len(PRESETS_COMPARED) * len(TIMINGS)
    for cid, name in CLAIMS:
        for preset in PRESETS_COMPARED:
            for timing in TIMINGS:
                head = f"- **{cid} {name}** · {preset} · {timing} timing: **"
                (ln,) = [x for x in lines if x.startswith(head)]
                verdict = ln[len(head) :].split("**")[0]
                assert verdict in (HOLDS, FAILS, MIXED)
                assert " — " in ln and any(c.isdigit() for c in ln.split(" — ")[1])


def test_committed_report_has_the_same_claim_lines(generated):
    """docs/paper-reproduction.md is written by the command; its verdict lines cannot drift from the code."""
    assert DOCS.is_file(), "run `iwip-fmu compare` to write docs/paper-reproduction.md"
    committed = DOCS.read_text()
    assert "Quick configuration" not in committed, (
        "the committed report must come from the full command"
    )
    assert verdict_lines(committed) == verdict_lines(
        (generated / "paper-reproduction.md").read_text()
    )
    for n in (3, 4, 5):
        for p in PRESETS_COMPARED:
            for t in TIMINGS:
                assert (DOCS.parent / "figures" / f"fig{n}_{p}_{t}.png").is_file()


# --------------------------------------------------------------------------- the claims, numerically


@pytest.mark.parametrize("timing", list(TIMINGS))
@pytest.mark.parametrize("preset", PRESETS_COMPARED)
def test_c1_do_stw_settles_faster_after_every_push(data, preset, timing):
    stw, do = pair(data, preset, timing)
    for i in PUSHES:
        s, d = stw["pushes"][i]["settling_time"], do["pushes"][i]["settling_time"]
        assert d is not None and d < 3.0
        assert s is None or d < s
    assert data["claims"][f"{preset}|{timing}"]["C1"]["verdict"] == HOLDS


@pytest.mark.parametrize("timing", list(TIMINGS))
def test_c1_depends_on_the_settling_tolerance_with_printed_gains(data, timing):
    """paper-torque: STW is back within 2e-3 rad sooner (DO-STW's counter-swing), but creeps below 1e-3 rad
    slowly; levant-acceleration: DO-STW settles first at every tolerance."""
    stw, do = pair(data, "paper-torque", timing)
    for i in PUSHES:
        for tol in ("0.002", "0.005"):
            assert (
                stw["pushes"][i]["settling_by_tol"][tol] < do["pushes"][i]["settling_by_tol"][tol]
            )
    stw, do = pair(data, "levant-acceleration", timing)
    for i in PUSHES:
        for tol in ("0.0005", "0.002", "0.005"):
            assert (
                do["pushes"][i]["settling_by_tol"][tol] < stw["pushes"][i]["settling_by_tol"][tol]
            )


@pytest.mark.parametrize("timing", list(TIMINGS))
@pytest.mark.parametrize("preset", PRESETS_COMPARED)
def test_c2_do_stw_does_not_oscillate_less(data, preset, timing):
    """Same number of theta1 zero crossings, but a larger counter-swing with the observer."""
    stw, do = pair(data, preset, timing)
    for i in PUSHES:
        ps, pd = stw["pushes"][i], do["pushes"][i]
        assert pd["crossings_theta1"] == ps["crossings_theta1"]
        assert pd["swing_against"] > ps["swing_against"]
        assert pd["swing_ratio"] > ps["swing_ratio"]
    assert data["claims"][f"{preset}|{timing}"]["C2"]["verdict"] == FAILS


@pytest.mark.parametrize("timing", list(TIMINGS))
def test_c3_rejection_holds_with_levant_gains_only(data, timing):
    stw, do = pair(data, "levant-acceleration", timing)
    for i in PUSHES:
        assert do["pushes"][i]["peak_abs_theta1"] < stw["pushes"][i]["peak_abs_theta1"]
        assert do["pushes"][i]["ise_theta1"] < stw["pushes"][i]["ise_theta1"]
    stw, do = pair(data, "paper-torque", timing)
    for i in (
        PUSHES
    ):  # the printed gains: DO-STW's peak is larger (the counter-swing), about twice STW's
        assert do["pushes"][i]["peak_abs_theta1"] > 1.5 * stw["pushes"][i]["peak_abs_theta1"]
    assert data["claims"][f"levant-acceleration|{timing}"]["C3"]["verdict"] == HOLDS
    assert data["claims"][f"paper-torque|{timing}"]["C3"]["verdict"] == FAILS


@pytest.mark.parametrize("timing", list(TIMINGS))
def test_c4_smoother_torque_with_printed_gains_only(data, timing):
    stw, do = pair(data, "paper-torque", timing)
    for i in PUSHES:
        assert do["pushes"][i]["dtau_std"] < stw["pushes"][i]["dtau_std"]
        assert do["pushes"][i]["tau_tv"] < stw["pushes"][i]["tau_tv"]
    assert do["dtau_std"] < stw["dtau_std"]
    stw, do = pair(data, "levant-acceleration", timing)
    for i in PUSHES:  # slightly rougher with the observer (within 5 %)
        assert (
            stw["pushes"][i]["dtau_std"]
            < do["pushes"][i]["dtau_std"]
            < 1.05 * stw["pushes"][i]["dtau_std"]
        )
    assert data["claims"][f"paper-torque|{timing}"]["C4"]["verdict"] == HOLDS
    assert data["claims"][f"levant-acceleration|{timing}"]["C4"]["verdict"] == FAILS


@pytest.mark.parametrize("timing", list(TIMINGS))
@pytest.mark.parametrize("preset", PRESETS_COMPARED)
def test_c5_d1_hat_peaks_at_the_pushes_d2_hat_does_not(data, preset, timing):
    _, do = pair(data, preset, timing)
    expected = 0.5 * -math.expm1(-5.0 * 0.05)  # first-order filter over the 50 ms push
    for i, t0 in zip(PUSHES, TIMINGS[timing]["DO-STW"]):
        p = do["pushes"][i]
        assert p["peak_abs_d1_hat"] == pytest.approx(expected, rel=0.01)
        assert t0 + 0.05 - 1e-9 <= p["peak_d1_hat_at"] <= t0 + 0.05 + 0.003
        assert p["peak_abs_d1_hat"] > 1e3 * do["d1_hat_quiet"]
        assert p["peak_abs_d2_hat"] < 1e-12  # exact model, push on the body: rounding only
    claims = data["claims"][f"{preset}|{timing}"]
    assert claims["C5a"]["verdict"] == HOLDS and claims["C5b"]["verdict"] == FAILS


def test_paper_timing_and_equal_timing_share_the_stw_run(data, fmu_dir):
    """The two timings differ only in DO-STW's push times: STW's paper-timing run, rerun on a
    runner of its own (no shared outcome cache), gives the equal-timing STW numbers; the
    DO-STW runs of the two timings differ."""
    r = Runner(fmu_dir)
    for preset in PRESETS_COMPARED:
        paper_stw = json.loads(
            json.dumps(jsonable(r.run(main_case(preset, "STW", "paper")).metrics))
        )
        assert paper_stw == metrics(data, preset, "equal", "STW")
        do_paper, do_equal = (
            metrics(data, preset, "paper", "DO-STW"),
            metrics(data, preset, "equal", "DO-STW"),
        )
        assert [p["time"] for p in do_paper["pushes"]] == [10.5, 21.0]
        assert [p["time"] for p in do_equal["pushes"]] == [10.0, 20.5]
        assert do_paper["ise_theta1"] != do_equal["ise_theta1"]


def test_printed_readings_fall(data):
    amb = data["ambiguities"]
    for variant in VARIANTS:
        assert amb[f"printed-gains-acceleration|{variant}"]["fell_at"] < 1.0
        for preset in PRESETS_COMPARED:
            for printed in ("eq22-printed", "eq28-printed"):
                assert amb[f"{printed}|{preset}|{variant}"]["fell_at"] < 5.0


def test_robustness_and_bisection_rows(data):
    rob = data["robustness"]["encoder-noise"]
    for preset in PRESETS_COMPARED:
        for variant in VARIANTS:
            m = rob[preset]["metrics"][variant]
            assert m["fell_at"] is None and m["final_abs_theta1"] < 2e-3
    for preset in PRESETS_COMPARED:
        for variant in VARIANTS:
            b = data["bisection"][f"{preset}|{variant}"]
            assert b["largest_recovered"] >= 0.5  # the default push is recoverable
            assert b["smallest_failed"] > b["largest_recovered"]
            assert all(
                t["recovered"] == (t["magnitude"] <= b["largest_recovered"]) for t in b["tried"]
            )


# --------------------------------------------------------------------------- determinism


def test_rerun_gives_identical_numbers(data, fmu_dir):
    """A new runner (no outcome cache; the master's pooled FMU instances are reset), same numbers
    to the last bit (the velocity noise is seeded); another seed gives other numbers."""
    r = Runner(fmu_dir)
    cases = [
        ("main", "paper-torque|equal|DO-STW", main_case("paper-torque", "DO-STW", "equal")),
        ("main", "levant-acceleration|paper|STW", main_case("levant-acceleration", "STW", "paper")),
    ]
    for kind, key, case in cases:
        again = json.loads(json.dumps(jsonable(r.run(case).metrics)))
        assert again == data[kind][key]["metrics"]
    for variant in VARIANTS:
        case = main_case(
            "levant-acceleration", variant, "equal", encoder_cpr=4096, noise_std=0.002, seed=1
        )
        again = json.loads(json.dumps(jsonable(r.run(case).metrics)))
        assert (
            again == data["robustness"]["encoder-noise"]["levant-acceleration"]["metrics"][variant]
        )
    other = json.loads(
        json.dumps(
            jsonable(
                r.run(
                    main_case(
                        "levant-acceleration",
                        "STW",
                        "equal",
                        encoder_cpr=4096,
                        noise_std=0.002,
                        seed=2,
                    )
                ).metrics
            )
        )
    )
    assert other != data["robustness"]["encoder-noise"]["levant-acceleration"]["metrics"]["STW"]


# --------------------------------------------------------------------------- the third column (issue 27)


def test_the_lqr_baseline_is_the_third_column(generated, data):
    """``iwip-fmu compare`` without --controller puts the LQR baseline next to STW and DO-STW."""
    md = (generated / "paper-reproduction.md").read_text()
    assert "## A third controller: LQR" in md
    f = data["foreign"]
    assert f["label"] == "LQR" and f["fmu"].startswith("LQRController.fmu")
    for p in PRESETS_COMPARED:
        assert f"| DO-STW ({p}) |" in md or f"DO-STW ({p})" in md
        assert set(f["verdicts"]["paper"][p]) == {"C1", "C2", "C3", "C4"}
    assert f["main"]["metrics"]["recovered"] is True
    assert f["bisection"]["largest_recovered"] > 0
    assert "- DO-STW against LQR (C1–C4, paper scenario):" in md
