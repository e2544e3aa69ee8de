"""Closed-loop performance metrics of a run (pure NumPy, reusable on any result dict).

:func:`compute_metrics` accepts the master's component-qualified columns
(``plant.theta1``, ``plant.dtheta2``, ``controller.tau``) and also the reference
simulation's bare names (``theta1``, ``dtheta2``, ``tau``). :func:`settling_time` and
:func:`recovery` are the one implementation of "``|y|`` returns below tol after t0 and stays
there to the end", used by compute_metrics, the sweep's success criterion and compare.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: Upright tolerance on ``|theta1|`` [rad] for settling and the final check.
UPRIGHT_TOL = 1e-3

_ALIASES = {
    "time": ("time",),
    "theta1": ("plant.theta1", "theta1"),
    "dtheta2": ("plant.dtheta2", "dtheta2"),
    "tau": ("controller.tau", "tau", "plant.tau"),
}


def _col(results: dict, what: str) -> np.ndarray | None:
    for k in _ALIASES[what]:
        if k in results:
            return np.asarray(results[k], dtype=float)
    return None


def _trapezoid(y: np.ndarray, x: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x)))


def _f(x) -> float:
    return float(x)


#: Slack on ``t >= t0`` [s], so that a sample at t0 written with rounding error counts as after t0.
T0_SLACK = 1e-12


def _return_index(
    t: np.ndarray, a: np.ndarray, t0: float, tol: float, slack: float
) -> tuple[np.ndarray, int | None]:
    """(indices of the samples at or after ``t0``, index of the return below ``tol`` or None).

    The return is the first sample from which ``a`` stays below ``tol`` to the end; a NaN
    sample counts as not below.
    """
    idx = np.flatnonzero(t >= t0 - slack)
    if idx.size == 0 or not a[-1] < tol:
        return idx, None
    outside = np.flatnonzero(~(a[idx] < tol))
    return idx, int(idx[0] if outside.size == 0 else idx[outside[-1] + 1])


def settling_time(t, y, t0: float, tol: float, *, slack: float = T0_SLACK) -> float | None:
    """Time after ``t0`` from which ``|y|`` stays below ``tol`` up to the last sample [s].

    Only the samples with ``t >= t0 - slack`` count. Returns ``t[k] - t0`` for the first such
    sample ``k`` from which ``|y| < tol`` holds to the end (NaN counts as not below), or None
    when ``|y|`` at the last sample is not below ``tol`` or no sample lies after ``t0``.
    """
    t = np.asarray(t, dtype=float)
    _idx, k = _return_index(t, np.abs(np.asarray(y, dtype=float)), t0, tol, slack)
    return None if k is None else _f(t[k]) - t0


class Recovery(NamedTuple):
    """What :func:`recovery` returns."""

    success: bool  #: returned below tol and stayed there for at least ``hold`` seconds to the end
    recovery_time: float | None  #: time from t0 to the return [s] (None unless success)
    peak: float | None  #: peak ``|y|`` over the samples after t0 (None if there are none)


def recovery(t, y, t0: float, tol: float, hold: float, *, slack: float = T0_SLACK) -> Recovery:
    """Success of a recovery after ``t0``: ``|y|`` returns below ``tol`` and stays below it to
    the end, and the end is at least ``hold`` seconds after that return (the DFKI robustness
    benchmark's convention; :func:`settling_time` gives the return).
    """
    t = np.asarray(t, dtype=float)
    a = np.abs(np.asarray(y, dtype=float))
    idx, k = _return_index(t, a, t0, tol, slack)
    if idx.size == 0:
        return Recovery(False, None, None)
    peak = float(a[idx].max())
    if k is None:
        return Recovery(False, None, peak)
    t_ret = float(t[k])
    ok = float(t[-1]) - t_ret >= hold - 1e-9
    return Recovery(bool(ok), (t_ret - t0) if ok else None, peak)


def compute_metrics(
    results: dict[str, np.ndarray], event_times=(), tol: float = UPRIGHT_TOL
) -> dict:
    """Metrics of a run.

    Parameters
    ----------
    results : dict
        ``{column: array}`` with at least ``time`` and theta1; tau and dtheta2 if present.
    event_times : sequence of float
        Times of the disturbance events [s] (pulse starts, changes).
    tol : float
        Upright tolerance on ``|theta1|`` [rad].

    Returns
    -------
    dict
        ``peak_abs_theta1_after_event``: ``[{"time", "peak_abs_theta1", "at"}]``, the peak
        over ``[t_event, next event)`` (to the end for the last one) [rad];
        ``settling_time``: time after the last event (after 0 without events) from which
        ``|theta1|`` stays below ``tol`` to the end [s] (None if it does not settle);
        ``settled_at``: the absolute time of that [s];
        ``ise_theta1``: integral of theta1^2 dt (trapezoidal) [rad^2 s];
        ``peak_abs_theta1``, ``final_abs_theta1`` [rad], ``upright``: final ``|theta1|`` < tol;
        ``tau_rms``, ``tau_peak_abs`` [N.m], ``tau_total_variation``: sum ``|delta tau|`` [N.m],
        ``dtau_std``: standard deviation of the per-step change of tau [N.m];
        ``final_dtheta2``, ``peak_abs_dtheta2``: wheel speed [rad/s];
        ``t_end``, ``n_samples``.
    """
    t = _col(results, "time")
    th = _col(results, "theta1")
    if t is None or th is None or len(t) == 0:
        raise KeyError("compute_metrics needs 'time' and 'plant.theta1' (or 'theta1') columns")
    a = np.abs(th)
    ev = sorted(float(e) for e in event_times)
    out: dict = {"t_end": _f(t[-1]), "n_samples": int(len(t))}
    peaks = []
    for i, te in enumerate(ev):
        t1 = ev[i + 1] if i + 1 < len(ev) else np.inf
        sel = (t >= te - 1e-12) & (t < t1 - 1e-12)
        if sel.any():
            j = np.flatnonzero(sel)[np.argmax(a[sel])]
            peaks.append({"time": te, "peak_abs_theta1": _f(a[j]), "at": _f(t[j])})
        else:
            peaks.append({"time": te, "peak_abs_theta1": None, "at": None})
    out["peak_abs_theta1_after_event"] = peaks
    t_ref = ev[-1] if ev else float(t[0])
    _idx, k = _return_index(t, a, t_ref, tol, T0_SLACK)
    settled_at = None if k is None else _f(t[k])
    out["settling_time"] = None if settled_at is None else settled_at - t_ref
    out["settled_at"] = settled_at
    out["settling_reference_time"] = t_ref
    out["ise_theta1"] = _f(_trapezoid(th * th, t)) if len(t) > 1 else 0.0
    out["peak_abs_theta1"] = _f(a.max())
    out["final_abs_theta1"] = _f(a[-1])
    out["upright"] = bool(a[-1] < tol)
    tau = _col(results, "tau")
    if tau is not None:
        d = np.diff(tau)
        out["tau_rms"] = _f(np.sqrt(np.mean(tau * tau)))
        out["tau_peak_abs"] = _f(np.abs(tau).max())
        out["tau_total_variation"] = _f(np.abs(d).sum()) if d.size else 0.0
        out["dtau_std"] = _f(d.std()) if d.size else 0.0
    w = _col(results, "dtheta2")
    if w is not None:
        out["final_dtheta2"] = _f(w[-1])
        out["peak_abs_dtheta2"] = _f(np.abs(w).max())
    return out
