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

from iwip_fmu.orchestration.studies.compare import (CLAIMS, FAILS, HOLDS, MIXED, NA, PRESETS_COMPARED, SCHEMES, TIMINGS, Runner,
                                   _jsonable, claim_verdicts, hysteresis_crossings, main_case, verdict_lines)
REPO_ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.integration

DOCS = REPO_ROOT / "docs" / "paper-reproduction.md"
PUSHES = (0, 1)


@pytest.fixture(scope="module")
def generated(fmu_dir, tmp_path_factory) -> Path:
    """``iwip-fmu compare --quick --out TMP --fmu-dir <session FMUs>`` through the CLI entry point."""
    from iwip_fmu.orchestration.cli import main

    out = tmp_path_factory.mktemp("compare")
    assert main(["compare", "--quick", "--quiet", "--out", str(out), "--fmu-dir", str(fmu_dir)]) == 0
    return out


@pytest.fixture(scope="module")
def data(generated) -> dict:
    return json.loads((generated / "paper-reproduction.json").read_text())


def metrics(data: dict, preset: str, timing: str, scheme: str) -> dict:
    return data["main"][f"{preset}|{timing}|{scheme}"]["metrics"]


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
    for section in ("## Claims of Sec. V", "## Metrics", "## Figures", "## Ambiguities", "## Sensitivity",
                    "## Robustness", "### Largest recoverable push", "## Summary"):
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
                verdict = ln[len(head):].split("**")[0]
                assert verdict in (HOLDS, FAILS, MIXED)
                assert " — " in ln and any(c.isdigit() for c in ln.split(" — ")[1])


def test_committed_report_has_the_same_claim_lines(generated):
    """docs/paper-reproduction.md is written by the command; its verdict lines cannot drift from the code."""
    assert DOCS.is_file(), "run `iwip-fmu compare` to write docs/paper-reproduction.md"
    committed = DOCS.read_text()
    assert "Quick configuration" not in committed, "the committed report must come from the full command"
    assert verdict_lines(committed) == verdict_lines((generated / "paper-reproduction.md").read_text())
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
            assert stw["pushes"][i]["settling_by_tol"][tol] < do["pushes"][i]["settling_by_tol"][tol]
    stw, do = pair(data, "levant-acceleration", timing)
    for i in PUSHES:
        for tol in ("0.0005", "0.002", "0.005"):
            assert do["pushes"][i]["settling_by_tol"][tol] < stw["pushes"][i]["settling_by_tol"][tol]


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
    for i in PUSHES:  # the printed gains: DO-STW's peak is larger (the counter-swing), about twice STW's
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
        assert stw["pushes"][i]["dtau_std"] < do["pushes"][i]["dtau_std"] < 1.05 * stw["pushes"][i]["dtau_std"]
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


def test_paper_timing_and_equal_timing_share_the_stw_run(data):
    for preset in PRESETS_COMPARED:
        assert metrics(data, preset, "paper", "STW") == metrics(data, preset, "equal", "STW")


def test_printed_readings_fall(data):
    amb = data["ambiguities"]
    for scheme in SCHEMES:
        assert amb[f"printed-gains-acceleration|{scheme}"]["fell_at"] < 1.0
        for preset in PRESETS_COMPARED:
            for variant in ("eq22-printed", "eq28-printed"):
                assert amb[f"{variant}|{preset}|{scheme}"]["fell_at"] < 5.0


def test_robustness_and_bisection_rows(data):
    rob = data["robustness"]["encoder-noise"]
    for preset in PRESETS_COMPARED:
        for scheme in SCHEMES:
            m = rob[preset]["metrics"][scheme]
            assert m["fell_at"] is None and m["final_abs_theta1"] < 2e-3
    for preset in PRESETS_COMPARED:
        for scheme in SCHEMES:
            b = data["bisection"][f"{preset}|{scheme}"]
            assert b["largest_recovered"] >= 0.5  # the default push is recoverable
            assert b["smallest_failed"] > b["largest_recovered"]
            assert all(t["recovered"] == (t["magnitude"] <= b["largest_recovered"]) for t in b["tried"])


# --------------------------------------------------------------------------- determinism


def test_rerun_gives_identical_numbers(data, fmu_dir):
    """Fresh FMU instances, same numbers to the last bit (the velocity noise is seeded)."""
    r = Runner(fmu_dir)
    cases = [
        ("main", "paper-torque|equal|DO-STW", main_case("paper-torque", "DO-STW", "equal")),
        ("main", "levant-acceleration|paper|STW", main_case("levant-acceleration", "STW", "paper")),
    ]
    for kind, key, case in cases:
        again = json.loads(json.dumps(_jsonable(r.run(case).metrics)))
        assert again == data[kind][key]["metrics"]
    for scheme in SCHEMES:
        case = main_case("levant-acceleration", scheme, "equal", encoder_cpr=4096, noise_std=0.002, seed=1)
        again = json.loads(json.dumps(_jsonable(r.run(case).metrics)))
        assert again == data["robustness"]["encoder-noise"]["levant-acceleration"]["metrics"][scheme]
    other = json.loads(json.dumps(_jsonable(r.run(main_case("levant-acceleration", "STW", "equal", encoder_cpr=4096,
                                                                   noise_std=0.002, seed=2)).metrics)))
    assert other != data["robustness"]["encoder-noise"]["levant-acceleration"]["metrics"]["STW"]


# --------------------------------------------------------------------------- metric and verdict helpers


def test_hysteresis_crossings():
    import numpy as np

    t = np.linspace(0, 1, 1001)
    assert hysteresis_crossings(np.sin(2 * np.pi * 3 * t), 0.1) == 5
    assert hysteresis_crossings(1e-5 * np.sin(2 * np.pi * 50 * t), 1e-4) == 0  # chatter inside the band
    assert hysteresis_crossings(np.array([1.0, 0.05, -0.05, 0.05, -1.0]), 0.1) == 1
    assert hysteresis_crossings(np.array([]), 0.1) == 0


def _push(settle, peak, dstd=0.01, cross=2, ratio=0.5, d1=0.1, d2=0.0, t=10.0):
    return {"time": t, "settling_time": settle, "peak_abs_theta1": peak, "ise_theta1": peak ** 2, "crossings_theta1": cross,
            "crossings_dtheta1": cross, "swing_ratio": ratio, "swing_along": 1.0, "swing_against": ratio, "dtau_std": dstd,
            "tau_tv": 10 * dstd, "peak_abs_d1_hat": d1, "peak_d1_hat_at": t + 0.05, "peak_abs_d2_hat": d2, "peak_d2_hat_at": t + 0.05}


def test_claim_verdicts_rules():
    stw = {"fell_at": None, "dtau_std": 0.02, "d1_hat_quiet": 1e-6, "d2_hat_quiet": 1e-17,
           "pushes": [_push(None, 0.01), _push(5.0, 0.01, t=20.5)]}
    do = {"fell_at": None, "dtau_std": 0.01, "d1_hat_quiet": 1e-6, "d2_hat_quiet": 1e-17,
          "pushes": [_push(2.0, 0.02, dstd=0.005, ratio=0.4), _push(6.0, 0.005, dstd=0.02, cross=3, d2=1e-16, t=20.5)]}
    v = claim_verdicts(stw, do)
    assert v["C1"]["verdict"] == MIXED and v["C1"]["per_push"] == [True, False]  # None = not settled = worst
    assert v["C2"]["per_push"] == [True, False]  # (2, 0.4) < (2, 0.5); (3, .) > (2, .)
    assert v["C3"]["per_push"] == [False, True]
    assert v["C4"]["per_push"] == [True, False]
    assert v["C5a"]["verdict"] == HOLDS
    assert v["C5b"]["verdict"] == FAILS  # 1e-16 N.m is rounding, below the 1e-6 N.m floor
    fallen = dict(do, fell_at=1.2)
    assert {x["verdict"] for x in claim_verdicts(stw, fallen).values()} == {NA}
