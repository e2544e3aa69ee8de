"""Per-push metrics of one comparison run, on top of :func:`iwip_fmu.orchestration.metrics.compute_metrics`.

Settling uses the one :func:`iwip_fmu.orchestration.metrics.settling_time`.
"""

from __future__ import annotations

import numpy as np

from ...metrics import compute_metrics, settling_time
from .cases import (
    DHAT_EXCLUDE,
    DHAT_PEAK_WINDOW,
    DHAT_QUIET_FROM,
    FALL_ANGLE,
    HYST_DTHETA1,
    HYST_THETA1,
    RECOVER_LAST,
    RECOVER_TOL,
    SETTLE_TOL,
    SETTLE_TOLS_EXTRA,
    WINDOW,
    Case,
)

#: Slack on the window bounds [s] (times are ``k h``; a push start on the grid is inside).
WINDOW_SLACK = 1e-9


def hysteresis_crossings(x: np.ndarray, band: float) -> int:
    """Zero crossings of ``x`` counted with hysteresis: sign changes of the samples with ``|x|`` > band."""
    s = np.sign(x[np.abs(x) > band])
    return int(np.count_nonzero(np.diff(s))) if s.size > 1 else 0


def in_window(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Mask of the samples in ``[t0, t1)`` (bounds with :data:`WINDOW_SLACK`)."""
    return (t >= t0 - WINDOW_SLACK) & (t < t1 - WINDOW_SLACK)


def run_metrics(res: dict[str, np.ndarray], case: Case) -> dict:
    """Whole-run metrics (:func:`iwip_fmu.orchestration.metrics.compute_metrics`) plus per-push metrics.

    Per push ``i`` (window ``[t_i, t_i + WINDOW)``, shortened at the next push or the end):
    ``peak_abs_theta1``, ``peak_at``, ``settling_time`` (within the window; None if not
    below ``SETTLE_TOL`` at its end), ``ise_theta1``,
    ``crossings_theta1`` (hysteresis ``HYST_THETA1``), ``crossings_dtheta1``
    (``HYST_DTHETA1``), ``swing_ratio``, ``dtau_std``, ``tau_tv``, ``peak_abs_d1_hat``,
    ``peak_abs_d2_hat`` and their times (in ``[t_i, t_i + DHAT_PEAK_WINDOW)``).
    Run-level: ``fell_at`` (first time ``|theta1|`` >= pi/2, or None), ``d1_hat_quiet``,
    ``d2_hat_quiet``, ``recovered`` (bisection criterion).
    """
    t = res["time"]
    th = res["plant.theta1"]
    w1 = res["plant.dtheta1"]
    tau = res["controller.tau"]
    a = np.abs(th)
    m = compute_metrics(res, list(case.times))
    fell = np.flatnonzero(a >= FALL_ANGLE)
    m["fell_at"] = float(t[fell[0]]) if fell.size else None
    times = list(case.times)
    sgn = 1.0 if case.magnitude >= 0 else -1.0
    pushes = []
    for i, t0 in enumerate(times):
        t_end = min(
            t0 + WINDOW, times[i + 1] if i + 1 < len(times) else np.inf, float(t[-1]) + 1e-6
        )
        sel = in_window(t, t0, t_end)
        if not sel.any():
            pushes.append({"time": t0})
            continue
        tt, x, ax = t[sel], th[sel], a[sel]
        j = int(np.argmax(ax))
        rel = sgn * (
            x - x[0]
        )  # excursions relative to theta1 at the push start, along the push positive
        along, against = float(max(rel.max(), 0.0)), float(max((-rel).max(), 0.0))
        d = np.diff(tau[sel])
        p = {
            "time": t0,
            "window": float(t_end - t0),
            "peak_abs_theta1": float(ax[j]),
            "peak_at": float(tt[j]),
            "settling_time": settling_time(tt, ax, t0, SETTLE_TOL, slack=WINDOW_SLACK),
            "settling_by_tol": {
                f"{tol:g}": settling_time(tt, ax, t0, tol, slack=WINDOW_SLACK)
                for tol in SETTLE_TOLS_EXTRA
            },
            "ise_theta1": float(np.sum(0.5 * (x[1:] ** 2 + x[:-1] ** 2) * np.diff(tt))),
            "crossings_theta1": hysteresis_crossings(x, HYST_THETA1),
            "crossings_dtheta1": hysteresis_crossings(w1[sel], HYST_DTHETA1),
            "swing_along": along,
            "swing_against": against,
            "swing_ratio": against / along if along > 0 else None,
            "dtau_std": float(d.std()) if d.size else 0.0,
            "tau_tv": float(np.abs(d).sum()),
        }
        pk = in_window(t, t0, t0 + DHAT_PEAK_WINDOW)
        for name in ("d1_hat", "d2_hat"):
            col = res.get(f"observer.{name}")
            if col is not None and pk.any():
                v = np.abs(col[pk])
                jj = int(np.argmax(v))
                p[f"peak_abs_{name}"] = float(v[jj])
                p[f"peak_{name}_at"] = float(t[pk][jj])
        pushes.append(p)
    m["pushes"] = pushes
    quiet = t >= DHAT_QUIET_FROM - WINDOW_SLACK
    for t0 in times:
        quiet &= ~in_window(t, t0, t0 + DHAT_EXCLUDE)
    for name in ("d1_hat", "d2_hat"):
        col = res.get(f"observer.{name}")
        m[f"{name}_quiet"] = (
            float(np.abs(col[quiet]).max()) if col is not None and quiet.any() else None
        )
    last = t >= t[-1] - RECOVER_LAST - WINDOW_SLACK
    m["recovered"] = bool(
        m["fell_at"] is None
        and np.all(np.isfinite(th))
        and float(a[last].max()) < RECOVER_TOL
        and abs(float(t[-1]) - case.stop_time) < 1e-6
    )
    m["final_window_abs_theta1"] = float(a[last].max())
    return m
