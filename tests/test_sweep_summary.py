"""The campaign summary: largest recoverable push (worst case and isotonic >= 50 %), the PAV
fit, binning of continuous columns, and the summary of a table built from a journal."""

from __future__ import annotations

import importlib
import os

import numpy as np
import pytest

_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def _dep(name: str):
    """Skip without the optional package ``name``, except under CI=true, where it must be installed."""
    return importlib.import_module(name) if _CI else pytest.importorskip(name)


pd = _dep("pandas")
_dep("pyarrow")

from iwip_fmu.orchestration.studies.sweep import (  # noqa: E402
    bin_column,
    build_table,
    campaign_from_dict,  # noqa: E402
    largest_recoverable,
    pav_nonincreasing,
    recoverable_push,
    summarize,
    write_entry,
)

pytestmark = pytest.mark.core


def test_largest_recoverable_push_definition():
    # successes below the smallest failing push count; a success above a failure does not
    assert largest_recoverable([0.1, 0.2, 0.3, 0.4, 0.5], [True, True, False, True, False]) == (
        0.2,
        False,
    )
    assert largest_recoverable([0.1, 0.2], [True, True]) == (0.2, True)
    assert largest_recoverable([0.1, 0.2], [False, True]) == (None, False)
    # recovered in half the cases: isotonic fit of success on push
    assert recoverable_push([0.1, 0.2, 0.3, 0.4, 0.5], [1, 1, 0, 1, 0]) == (0.4, False)
    assert recoverable_push([0.1, 0.2], [1, 1]) == (0.2, True)
    assert recoverable_push([0.1, 0.2], [0, 0]) == (None, False)
    assert recoverable_push([np.nan, 0.1], [1, 1]) == (
        0.1,
        True,
    )  # a case without a push is left out


def test_pav_is_the_least_squares_nonincreasing_fit():
    y = np.array([1, 0, 1, 1, 0, 0, 1, 0], dtype=float)
    fit = pav_nonincreasing(y)
    assert np.all(np.diff(fit) <= 1e-15) and fit.sum() == pytest.approx(
        y.sum()
    )  # monotone, mean kept
    np.testing.assert_allclose(fit, [1, 2 / 3, 2 / 3, 2 / 3, 1 / 3, 1 / 3, 1 / 3, 0])
    np.testing.assert_array_equal(
        pav_nonincreasing([3.0, 2.0, 1.0]), [3.0, 2.0, 1.0]
    )  # already monotone


def test_bin_column_keeps_few_values_and_bins_many():
    few = pd.Series([0, 10, 20, 10, 0])
    lab, order, cat = bin_column(few, 3)
    assert list(lab) == [0, 10, 20, 10, 0] and [v for v, _ in order] == [0, 10, 20] and not cat
    many = pd.Series(np.linspace(0.0, 1.0, 40))
    lab, order, cat = bin_column(many, 4)
    assert [c for _, c in order] == pytest.approx([0.125, 0.375, 0.625, 0.875]) and not cat
    assert lab.iloc[0] == pytest.approx(0.125) and lab.iloc[-1] == pytest.approx(
        0.875
    )  # the top edge is in the last bin
    assert (lab.value_counts() == 10).all()
    _lab, order, cat = bin_column(pd.Series(["a", "b", "a"]), 3)
    assert cat and [v for v, _ in order] == ["a", "b"]


def test_summary_of_a_journaled_table(tmp_path):
    """A journal written by hand -> the table (case order, success as bool) and the summary's
    per-variant rates and push readings."""
    d = {
        "base": "paper_dostw",
        "seed": 1,
        "scheme": [{"name": "A"}, {"name": "B"}],
        "axis": [{"name": "push.magnitude", "values": [1.0, 2.0, 3.0]}],
        "summary": {"versus": ["push_magnitude"]},
    }
    camp = campaign_from_dict(d, source=str(tmp_path / "s.toml"), base_dir=tmp_path)
    cases = camp.cases()
    ok = {
        0: True,
        1: True,
        2: True,
        3: False,
        4: False,
        5: False,
    }  # A recovers 1 and 2 N.m, B only 1 N.m
    for c in reversed(cases):
        write_entry(
            tmp_path, c.case, c.key, {**c.row_inputs(), "status": "ok", "success": ok[c.case]}, "w"
        )
    df = build_table(tmp_path, cases)
    assert list(df["case"]) == list(range(6)) and df["success"].dtype == bool
    assert (tmp_path / "results.parquet").is_file() and len(
        pd.read_csv(tmp_path / "results.csv")
    ) == 6
    s = summarize(camp, df)
    a, b = s["schemes"]["A"], s["schemes"]["B"]
    assert a["success_rate"] == pytest.approx(2 / 3) and b["success_rate"] == pytest.approx(1 / 3)
    # push_impulse = magnitude x 0.05 s of the strongest of the base scenario's two pushes
    assert a["largest_recoverable_push"]["overall"] == pytest.approx(2.0 * 0.05)
    assert b["largest_recoverable_push"]["overall"] == pytest.approx(1.0 * 0.05)
    assert [r["success_rate"] for r in a["by_axis"]["push.magnitude"]] == [1.0, 1.0, 0.0]
