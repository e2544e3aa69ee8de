"""The campaign's results table, binning, and the largest-recoverable-push readings.

:func:`build_table` rebuilds ``results.parquet`` / ``results.csv`` from the journal;
:func:`summarize` gives the per-variant success rates (overall, per axis value or bin) and
the largest recoverable push per bin in two readings, :func:`recoverable_push` (isotonic
fit, >= 50 %) and :func:`largest_recoverable` (worst case); see docs/campaigns.md.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from iwip_fmu.fileio import atomic_write, jsonable

from .campaign import DERIVED_COLUMNS, ID_COLUMNS, RESULT_COLUMNS, Campaign, Case
from .journal import read_journal

#: Columns with at most this many distinct values (or ``bins``, if more) are not binned.
MAX_DISTINCT = 12


def build_table(out: str | Path, cases: list[Case], journal: dict[int, dict] | None = None):
    """The results table from the journal (finished cases of ``cases``, case order);
    written as ``results.parquet`` and ``results.csv`` in ``out``."""
    import pandas as pd

    out = Path(out)
    journal = read_journal(out) if journal is None else journal
    rows = [
        journal[c.case]["row"]
        for c in cases
        if c.case in journal and journal[c.case].get("key") == c.key
    ]
    first = (
        list(ID_COLUMNS)
        + [k for k in (cases[0].inputs if cases else {})]
        + list(DERIVED_COLUMNS)
        + list(RESULT_COLUMNS)
    )
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    order = [c for c in first if c in cols] + sorted(c for c in cols if c not in first)
    df = pd.DataFrame(rows, columns=order)
    for c in df.columns:  # mixed Python types (e.g. choice of strings and numbers) -> strings
        if df[c].dtype == object:
            types = {
                type(v)
                for v in df[c]
                if v is not None and not (isinstance(v, float) and math.isnan(v))
            }
            if len(types) > 1 and not types <= {int, float}:
                df[c] = df[c].map(lambda v: None if v is None else str(v))
    if "success" in df:
        df["success"] = df["success"].fillna(False).astype(bool)
    atomic_write(out / "results.parquet", lambda p: df.to_parquet(p, index=False))
    atomic_write(out / "results.csv", lambda p: df.to_csv(p, index=False))
    return df


def bin_column(s, nbins: int):
    """``(labels, order, categorical)`` of a column: ``labels`` per row (the value, or the
    centre of its equal-width bin), ``order`` the ordered ``(label, centre)`` list, and whether
    the column is categorical. A column with at most ``max(nbins, MAX_DISTINCT)`` distinct
    values (or a non-numeric one) keeps its values."""
    import pandas as pd

    vals = s.dropna()
    uniq = sorted(vals.unique(), key=lambda v: (str(type(v)), v))
    numeric = pd.api.types.is_numeric_dtype(s) and not pd.api.types.is_bool_dtype(s)
    if not numeric or len(uniq) <= max(nbins, MAX_DISTINCT):
        return s, [(u, u) for u in uniq], not numeric
    lo, hi = float(vals.min()), float(vals.max())
    edges = np.linspace(lo, hi, nbins + 1)
    idx = np.clip(np.searchsorted(edges, s.to_numpy(dtype=float), side="right") - 1, 0, nbins - 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    lab = pd.Series(centres[idx], index=s.index).where(s.notna())
    return lab, [(c, c) for c in centres], False


def largest_recoverable(push, success) -> tuple[float | None, bool]:
    """(largest push below the smallest unsuccessful push among the successes, is a lower bound)."""
    push = np.asarray(push, dtype=float)
    success = np.asarray(success, dtype=bool)
    ok = np.isfinite(push)
    push, success = push[ok], success[ok]
    if push.size == 0 or not success.any():
        return None, False
    fails = push[~success]
    if fails.size == 0:
        return float(push[success].max()), True
    below = push[success & (push < fails.min())]
    return (float(below.max()) if below.size else None), False


def pav_nonincreasing(y) -> np.ndarray:
    """Least-squares non-increasing fit of ``y`` (pool adjacent violators)."""
    vals: list[float] = []
    wts: list[float] = []
    for v in y:
        vals.append(float(v))
        wts.append(1.0)
        while len(vals) > 1 and vals[-2] < vals[-1]:
            w = wts[-2] + wts[-1]
            vals[-2:] = [(vals[-2] * wts[-2] + vals[-1] * wts[-1]) / w]
            wts[-2:] = [w]
    return np.repeat(vals, np.asarray(wts, dtype=int))


def recoverable_push(push, success, level: float = 0.5) -> tuple[float | None, bool]:
    """(largest push recovered in at least ``level`` of the cases, is a lower bound).

    The success rate as a function of the push is estimated by isotonic (non-increasing)
    regression of the success flags sorted by push; the result is the largest push tried
    whose estimated rate is >= ``level`` (a lower bound when that is the largest push tried).
    """
    push = np.asarray(push, dtype=float)
    success = np.asarray(success, dtype=float)
    ok = np.isfinite(push)
    push, success = push[ok], success[ok]
    if push.size == 0:
        return None, False
    order = np.lexsort((-success, push))  # ties: successes first (the fit pools them anyway)
    x, fit = push[order], pav_nonincreasing(success[order])
    good = np.flatnonzero(fit >= level - 1e-12)
    if good.size == 0:
        return None, False
    return float(x[good[-1]]), bool(good[-1] == x.size - 1)


def _push_by_bin(g, push: str, column, nb: int) -> list[dict]:
    lab, order, _cat = bin_column(column, nb)
    glab = lab[g.index]
    rows = []
    for val, _ in order:
        sel = glab == val
        best, lower = largest_recoverable(g[push][sel], g["success"][sel])
        p50, lower50 = recoverable_push(g[push][sel], g["success"][sel])
        rows.append(
            {
                "value": jsonable(val),
                "n": int(sel.sum()),
                "largest_recoverable_push": best,
                "lower_bound": lower,
                "push_recovered_in_half": p50,
                "push_recovered_in_half_lower_bound": lower50,
            }
        )
    return rows


def summarize(camp: Campaign, df) -> dict:
    """Per-variant success rates, per-axis rates and the largest recoverable push per bin
    (``{"n_cases", "schemes": {variant name: ...}}``; the key keeps its first name)."""
    out: dict[str, Any] = {"n_cases": int(len(df)), "schemes": {}}
    if not len(df):
        return out
    nb = camp.summary["bins"]
    for name in [v.name for v in camp.variants]:
        g = df[df["scheme"] == name]
        e: dict[str, Any] = {
            "n": int(len(g)),
            "success_rate": float(g["success"].mean()) if len(g) else None,
            "failed": int((g["status"] != "ok").sum()),
        }
        axes = {}
        for a in camp.axes:
            if a.name not in df:
                continue
            lab, order, _cat = bin_column(df[a.name], nb)
            glab = lab[g.index]
            axes[a.name] = [
                {
                    "value": jsonable(v),
                    "n": int((glab == v).sum()),
                    "success_rate": float(g["success"][glab == v].mean())
                    if (glab == v).any()
                    else None,
                }
                for v, _ in order
            ]
        e["by_axis"] = axes
        push = camp.summary["push"]
        if push in df:
            lp = {v: _push_by_bin(g, push, df[v], nb) for v in camp.summary["versus"] if v in df}
            lp_all = largest_recoverable(g[push], g["success"])
            p50_all = recoverable_push(g[push], g["success"])
            e["largest_recoverable_push"] = {
                "overall": lp_all[0],
                "overall_lower_bound": lp_all[1],
                "overall_recovered_in_half": p50_all[0],
                "versus": lp,
            }
        out["schemes"][name] = e
    return out


def write_summary(out: str | Path, camp: Campaign, df, missing: list[int]) -> dict:
    """Write ``out/summary.json`` (:func:`summarize` plus completeness) and return it."""
    s = summarize(camp, df)
    s = {"campaign": camp.source, "complete": not missing, "missing": len(missing), **s}
    atomic_write(Path(out) / "summary.json", json.dumps(jsonable(s), indent=2) + "\n")
    return s
