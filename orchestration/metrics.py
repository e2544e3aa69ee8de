"""Closed-loop performance metrics of a run (pure NumPy, reusable on any result dict).

:func:`compute_metrics` accepts the master's component-qualified columns
(``plant.theta1``, ``plant.dtheta2``, ``controller.tau``) and also the reference
simulation's bare names (``theta1``, ``dtheta2``, ``tau``).
"""
from __future__ import annotations

import numpy as np

#: Upright tolerance on |theta1| [rad] for settling and the final check.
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


def compute_metrics(results: dict[str, np.ndarray], event_times=(), tol: float = UPRIGHT_TOL) -> dict:
    """Metrics of a run.

    Parameters
    ----------
    results : dict
        ``{column: array}`` with at least ``time`` and theta1; tau and dtheta2 if present.
    event_times : sequence of float
        Times of the disturbance events [s] (pulse starts, changes).
    tol : float
        Upright tolerance on |theta1| [rad].

    Returns
    -------
    dict
        ``peak_abs_theta1_after_event``: ``[{"time", "peak_abs_theta1", "at"}]``, the peak
        over ``[t_event, next event)`` (to the end for the last one) [rad];
        ``settling_time``: time after the last event (after 0 without events) from which
        |theta1| stays below ``tol`` to the end [s] (None if it does not settle);
        ``settled_at``: the absolute time of that [s];
        ``ise_theta1``: integral of theta1^2 dt (trapezoidal) [rad^2 s];
        ``peak_abs_theta1``, ``final_abs_theta1`` [rad], ``upright``: final |theta1| < tol;
        ``tau_rms``, ``tau_peak_abs`` [N.m], ``tau_total_variation``: sum |delta tau| [N.m],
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
    after = t >= t_ref - 1e-12
    idx = np.flatnonzero(after)
    settled_at = None
    if idx.size and a[-1] < tol:
        above = idx[a[idx] >= tol]
        settled_at = _f(t[idx[0]]) if above.size == 0 else _f(t[above[-1] + 1])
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
