"""``iwip-fmu compare [--out DIR] [--quick]``: STW vs DO-STW through the master, Sec. V of the paper.

Runs the STW controller alone and the disturbance-observer-based STW (DO-STW) on the same
push scenario through the fmpy master, for each gain preset that stabilises
(``paper-torque``, ``levant-acceleration``), with the paper's timing (pushes at 10 s /
20.5 s for STW, 10.5 s / 21 s for DO-STW) and with equal timing (both at 10 s / 20.5 s).
It writes:

* ``<out>/figures/fig{3,4,5}_<preset>_<timing>.png``: the paper's Figs. 3-5 with both
  schemes overlaid;
* ``<out>/paper-reproduction.md``: the metrics tables, the figures, a verdict with numbers
  for each claim of Sec. V, the paper's ambiguities with the readings chosen and how the
  verdicts move when each reading is changed (sensitivity), robustness rows (model
  mismatch, encoder quantisation and noise, measurement delay) and the largest recoverable
  push per scheme and preset (bisection);
* ``<out>/paper-reproduction.json``: every number of the report.

Every run is deterministic (the velocity noise is seeded), so re-running gives identical
numbers; ``--quick`` keeps the main comparison (hence the claim lines) and the figures and
trims the sensitivity, robustness and bisection parts (for tests).

Claims and their metrics (defined once here, evaluated per preset and timing):

C1 faster convergence
    settling time after each push: the time from the push start after which |theta1| stays
    below 1e-3 rad up to the end of the push window (``WINDOW`` = 9 s; "not settled" if it
    is above at the window's end). DO-STW better iff strictly shorter.
C2 fewer oscillations
    per push window, the pair (number of zero crossings of theta1 counted with a
    hysteresis of +-1e-4 rad, swing ratio = largest excursion against the push direction /
    largest excursion along it, both measured from theta1 at the push start), compared
    lexicographically; DO-STW better iff smaller.
C3 better rejection
    peak |theta1| in each push window; DO-STW better iff strictly smaller.
C4 smoother control input
    standard deviation of the per-step torque change (std of diff(tau), the smoothness
    criterion of the DFKI double-pendulum leaderboard) in each push window; DO-STW better
    iff strictly smaller.
C5 d_hat peaks at the pushes (d1_hat and d2_hat separately, DO-STW run)
    the peak of |d_hat| in [t_push, t_push + 1 s) occurs no later than 0.1 s after the
    push ends and is at least 10 times the largest |d_hat| over the quiet part of the run
    (t >= 5 s outside [t_push, t_push + 2 s)) and at least 1e-6 N.m.

A claim HOLDS when DO-STW is better at every push, DOES NOT HOLD when it is better at
none, and is MIXED otherwise (C5: holds at every push / at none / mixed).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from iwip_fmu.model.params import DEFAULT


#: The presets that stabilise the loop (README, "Gain presets").
PRESETS_COMPARED = ("paper-torque", "levant-acceleration")
SCHEMES = ("STW", "DO-STW")
#: Push start times per timing and scheme [s].
TIMINGS: dict[str, dict[str, tuple[float, ...]]] = {
    "paper": {"STW": (10.0, 20.5), "DO-STW": (10.5, 21.0)},
    "equal": {"STW": (10.0, 20.5), "DO-STW": (10.0, 20.5)},
}
TIMING_LABEL = {"paper": "paper timing", "equal": "equal timing"}
#: The default push (our reading: the paper gives neither magnitude nor duration).
PUSH_MAGNITUDE = 0.5  # [N.m] on plant.d1 (the pendulum body)
PUSH_DURATION = 0.05  # [s]
THETA1_0 = 0.05  # initial tilt [rad]
STOP_TIME = 30.0
STEP = 1e-3
#: Length of the per-push analysis window [s]: 9 s fits after every push of both timings.
WINDOW = 9.0
#: d_hat peak window after a push start [s], quiet-level exclusion after a push [s],
#: start of the quiet part [s], required peak/quiet ratio, allowed peak lag after the push end [s].
DHAT_PEAK_WINDOW, DHAT_EXCLUDE, DHAT_QUIET_FROM, DHAT_RATIO, DHAT_LAG = 1.0, 2.0, 5.0, 10.0, 0.1
#: Smallest d_hat peak that counts [N.m] (far above rounding, far below any push).
DHAT_FLOOR = 1e-6
#: Upright tolerance for settling [rad]; hysteresis for zero crossings [rad], [rad/s].
SETTLE_TOL, HYST_THETA1, HYST_DTHETA1 = 1e-3, 1e-4, 1e-3
#: Other settling tolerances reported for C1 (same runs) [rad].
SETTLE_TOLS_EXTRA = (5e-4, 2e-3, 5e-3)
#: Fallen: |theta1| >= pi/2 (the body horizontal).
FALL_ANGLE = math.pi / 2
#: Largest-push bisection: single push at 10 s, run to 20 s; recovered iff never fallen and
#: |theta1| < RECOVER_TOL over the last RECOVER_LAST seconds.
BISECT_PUSH_AT, BISECT_STOP, RECOVER_TOL, RECOVER_LAST = 10.0, 20.0, 0.02, 1.0
BISECT_START, BISECT_MAX = 0.5, 64.0

COLUMNS = ("time", "plant.theta1", "plant.dtheta1", "plant.dtheta2", "controller.tau",
           "observer.d1_hat", "observer.d2_hat", "plant.d1")

CLAIMS = (
    ("C1", "faster convergence"),
    ("C2", "fewer oscillations"),
    ("C3", "better rejection"),
    ("C4", "smoother control input"),
    ("C5a", "d1_hat peaks at the pushes"),
    ("C5b", "d2_hat peaks at the pushes"),
)
CLAIM_TEXT = {
    "C1": "\"we can observe a faster convergence\"",
    "C2": "\"more oscillations are shown in case of the STW controller\"",
    "C3": "\"better external disturbance rejection of the proposed approach\"",
    "C4": "\"the control input signal of the proposed approach is more smoother\"",
    "C5a": "\"the effect of the punctual disturbances ... by the two peaks in the evolution of the estimated disturbances\" (d1_hat)",
    "C5b": "the same, for d2_hat",
}
HOLDS, FAILS, MIXED, NA = "HOLDS", "DOES NOT HOLD", "MIXED", "NOT ASSESSABLE"


# --------------------------------------------------------------------------- cases


@dataclass(frozen=True)
class Case:
    """One closed-loop run: a preset, a scheme and everything the sensitivity varies.

    ``variant`` other than ``""`` runs the monolithic reference loop with a controller
    implementing the paper's printed (22) (``"eq22-printed"``) or (28) (``"eq28-printed"``),
    which the FMUs do not implement; everything else runs through the master.
    """

    preset: str
    observer: bool
    times: tuple[float, ...] = (10.0, 20.5)
    magnitude: float = PUSH_MAGNITUDE
    duration: float = PUSH_DURATION
    step: float = STEP
    stop_time: float = STOP_TIME
    theta1_0: float = THETA1_0
    alpha1: float | None = None
    reading: str | None = None
    model_scale: float = 1.0
    encoder_cpr: int = 0
    noise_std: float = 0.0
    seed: int = 0
    delay_steps: int = 0
    phi: float = 5.0
    variant: str = ""

    @property
    def scheme(self) -> str:
        return "DO-STW" if self.observer else "STW"

    def label(self) -> str:
        parts = [self.preset, self.scheme, "pushes " + "/".join(f"{t:g}" for t in self.times) + " s",
                 f"{self.magnitude:g} N.m x {1e3 * self.duration:g} ms", f"h = {1e3 * self.step:g} ms"]
        for name, default in (("alpha1", None), ("reading", None), ("model_scale", 1.0), ("encoder_cpr", 0),
                              ("noise_std", 0.0), ("delay_steps", 0), ("phi", 5.0), ("variant", "")):
            v = getattr(self, name)
            if v != default:
                parts.append(f"{name} = {v}")
        return ", ".join(parts)

    def scenario_dict(self) -> dict:
        """The scenario as the dict of a TOML file (:meth:`iwip_fmu.orchestration.Scenario.from_dict`)."""
        plant: dict[str, Any] = {"theta1_0": self.theta1_0}
        if self.encoder_cpr:
            plant["encoder_cpr"] = int(self.encoder_cpr)
        if self.noise_std:
            plant.update(noise_std=float(self.noise_std), seed=int(self.seed))
        if self.delay_steps:
            plant["delay_steps"] = int(self.delay_steps)
        ctrl: dict[str, Any] = {"preset": self.preset, "use_observer": bool(self.observer)}
        if self.alpha1 is not None:
            ctrl["alpha1"] = float(self.alpha1)
        if self.reading is not None:
            ctrl["reading"] = self.reading
        obs: dict[str, Any] = {"phi": float(self.phi)}
        if self.model_scale != 1.0:
            model = {k: v for k, v in DEFAULT.scaled(self.model_scale).as_dict().items() if k != "g"}
            ctrl.update(model)
            obs.update(model)
        return {
            "description": self.label(),
            "simulation": {"stop_time": self.stop_time, "step": self.step, "scheme": "gauss-seidel"},
            "plant": plant,
            "controller": ctrl,
            "observer": obs,
            "pulse": [{"target": "plant.d1", "start": t, "duration": self.duration, "magnitude": self.magnitude}
                      for t in self.times],
        }


def main_case(preset: str, scheme: str, timing: str, **changes) -> Case:
    """The default scenario of ``preset``/``scheme`` with ``timing``'s push times."""
    obs = scheme == "DO-STW"
    return replace(Case(preset, obs, TIMINGS[timing][scheme]), **changes)


@dataclass
class RunOutcome:
    """Results (subset of columns) and metrics of one :class:`Case`."""

    case: Case
    results: dict[str, np.ndarray] | None
    metrics: dict
    error: str = ""


class Runner:
    """Runs :class:`Case` objects through one cached master (or the reference for variants)."""

    def __init__(self, fmu_dir: str | Path | None = None):
        from ..master import get_master

        self.fmu_dir = fmu_dir
        self.master = get_master(None, fmu_dir)
        self.interface = self.master.interface()
        self.n_runs = 0
        self.sim_seconds = 0.0
        self._cache: dict[Case, RunOutcome] = {}

    def run(self, case: Case, keep: bool = False) -> RunOutcome:
        """Run ``case`` (once: outcomes are cached per case); ``keep`` the result arrays."""
        hit = self._cache.get(case)
        if hit is not None and (hit.results is not None or not keep or hit.error):
            return hit
        out = self._run(case, keep)
        self._cache[case] = out
        return out

    def _run(self, case: Case, keep: bool) -> RunOutcome:
        from ..master import CosimError
        from ..scenario import Scenario

        self.n_runs += 1
        self.sim_seconds += case.stop_time
        if case.variant:
            res = _variant_results(case)
            err = ""
        else:
            sc = Scenario.from_dict(case.scenario_dict(), source=f"compare: {case.label()}", interface=self.interface)
            try:
                r = self.master.run(sc, out_dir=None, progress=False, figure=False)
                res, err = r.results, ""
            except CosimError as e:  # non-finite outputs count as a fall at the failing time
                res, err = None, str(e)
        if res is None:
            m = {"fell_at": _error_time(err), "error": err, "recovered": False}
            return RunOutcome(case, None, m, err)
        res = {k: np.asarray(res[k]) for k in COLUMNS if k in res}
        m = run_metrics(res, case)
        return RunOutcome(case, res if keep else None, m)


def _error_time(err: str) -> float | None:
    import re

    mt = re.search(r"at t = ([0-9.eE+-]+) s", err)
    return float(mt.group(1)) if mt else None


# --------------------------------------------------------------------------- printed-equation variants


def _variant_results(case: Case) -> dict[str, np.ndarray]:
    """The reference loop (Gauss-Seidel, :mod:`iwip_fmu.reference` semantics) with the paper's
    printed (22) or (28) in the controller; stops one sample after the pendulum falls."""
    from iwip_fmu.model.controller import STWController, alpha_beta, strict_feedback, super_twisting
    from iwip_fmu.reference import simulate

    from ..reference_adapter import to_loop_config
    from ..scenario import STATIC_INTERFACE, Scenario

    variant = case.variant
    if variant not in ("eq22-printed", "eq28-printed"):
        raise ValueError(f"unknown variant {variant!r}")

    class PrintedController(STWController):
        def step(self, theta1, dtheta1, dtheta2, d1_hat, d2_hat, h):
            c = self.cfg
            p, g = c.params, c.gains
            if not c.use_observer:
                d1_hat = d2_hat = 0.0
            z1, _, _ = strict_feedback(theta1, dtheta1, dtheta2, p)
            dz1 = p.m0 * p.g * math.sin(theta1) + d1_hat
            th1d = -math.atan(z1)
            # (22) as printed: +dz1/(1+z1^2); corrected: -dz1/(1+z1^2)
            dth1d = (dz1 if variant == "eq22-printed" else -dz1) / (1.0 + z1 * z1)
            if variant == "eq28-printed":  # (28) as printed: both terms the angle error
                sigma = (th1d - theta1) + g.alpha1 * (th1d - theta1)
            else:
                sigma = (dth1d - dtheta1) + g.alpha1 * (th1d - theta1)
            v, self.w = super_twisting(sigma, self.w, g.k1, g.k2, h)
            alpha, beta = alpha_beta(theta1, p, d1_hat, d2_hat)
            return (alpha * v if g.reading == "acceleration" else v) + beta

    sc = Scenario.from_dict(replace(case, variant="").scenario_dict(), source=f"compare: {case.label()}",
                            interface=STATIC_INTERFACE)
    r = simulate(to_loop_config(sc), controller_cls=PrintedController, fall_angle=FALL_ANGLE)
    names = {"time": "time", "plant.theta1": "theta1", "plant.dtheta1": "dtheta1", "plant.dtheta2": "dtheta2",
             "controller.tau": "tau", "observer.d1_hat": "d1_hat", "observer.d2_hat": "d2_hat", "plant.d1": "d1"}
    return {c: r[names[c]] for c in COLUMNS}


# --------------------------------------------------------------------------- metrics


def hysteresis_crossings(x: np.ndarray, band: float) -> int:
    """Zero crossings of ``x`` counted with hysteresis: sign changes of the samples with |x| > band."""
    s = np.sign(x[np.abs(x) > band])
    return int(np.count_nonzero(np.diff(s))) if s.size > 1 else 0


def _window(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    return (t >= t0 - 1e-9) & (t < t1 - 1e-9)


def _settling(t: np.ndarray, a: np.ndarray, t0: float, tol: float) -> float | None:
    """Time after ``t0`` from which ``a`` (over the given samples) stays below ``tol``; None if not at the end."""
    if a.size == 0 or a[-1] >= tol:
        return None
    above = np.flatnonzero(a >= tol)
    return 0.0 if above.size == 0 else float(t[above[-1] + 1] - t0)


def run_metrics(res: dict[str, np.ndarray], case: Case) -> dict:
    """Whole-run metrics (:func:`iwip_fmu.orchestration.metrics.compute_metrics`) plus per-push metrics.

    Per push ``i`` (window ``[t_i, t_i + WINDOW)``, shortened at the next push or the end):
    ``peak_abs_theta1``, ``peak_at``, ``settling_time``, ``ise_theta1``,
    ``crossings_theta1`` (hysteresis ``HYST_THETA1``), ``crossings_dtheta1``
    (``HYST_DTHETA1``), ``swing_ratio``, ``dtau_std``, ``tau_tv``, ``peak_abs_d1_hat``,
    ``peak_abs_d2_hat`` and their times (in ``[t_i, t_i + DHAT_PEAK_WINDOW)``).
    Run-level: ``fell_at`` (first time |theta1| >= pi/2, or None), ``d1_hat_quiet``,
    ``d2_hat_quiet``, ``recovered`` (bisection criterion).
    """
    from ..metrics import compute_metrics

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
        t_end = min(t0 + WINDOW, times[i + 1] if i + 1 < len(times) else np.inf, float(t[-1]) + 1e-6)
        sel = _window(t, t0, t_end)
        if not sel.any():
            pushes.append({"time": t0})
            continue
        tt, x, ax = t[sel], th[sel], a[sel]
        j = int(np.argmax(ax))
        rel = sgn * (x - x[0])  # excursions relative to theta1 at the push start, along the push positive
        along, against = float(max(rel.max(), 0.0)), float(max((-rel).max(), 0.0))
        d = np.diff(tau[sel])
        p = {"time": t0, "window": float(t_end - t0), "peak_abs_theta1": float(ax[j]), "peak_at": float(tt[j]),
             "settling_time": _settling(tt, ax, t0, SETTLE_TOL),
             "settling_by_tol": {f"{tol:g}": _settling(tt, ax, t0, tol) for tol in SETTLE_TOLS_EXTRA},
             "ise_theta1": float(np.sum(0.5 * (x[1:] ** 2 + x[:-1] ** 2) * np.diff(tt))),
             "crossings_theta1": hysteresis_crossings(x, HYST_THETA1),
             "crossings_dtheta1": hysteresis_crossings(w1[sel], HYST_DTHETA1),
             "swing_along": along, "swing_against": against,
             "swing_ratio": against / along if along > 0 else None,
             "dtau_std": float(d.std()) if d.size else 0.0,
             "tau_tv": float(np.abs(d).sum())}
        pk = _window(t, t0, t0 + DHAT_PEAK_WINDOW)
        for name in ("d1_hat", "d2_hat"):
            col = res.get(f"observer.{name}")
            if col is not None and pk.any():
                v = np.abs(col[pk])
                jj = int(np.argmax(v))
                p[f"peak_abs_{name}"] = float(v[jj])
                p[f"peak_{name}_at"] = float(t[pk][jj])
        pushes.append(p)
    m["pushes"] = pushes
    quiet = t >= DHAT_QUIET_FROM - 1e-9
    for t0 in times:
        quiet &= ~_window(t, t0, t0 + DHAT_EXCLUDE)
    for name in ("d1_hat", "d2_hat"):
        col = res.get(f"observer.{name}")
        m[f"{name}_quiet"] = float(np.abs(col[quiet]).max()) if col is not None and quiet.any() else None
    last = t >= t[-1] - RECOVER_LAST - 1e-9
    m["recovered"] = bool(m["fell_at"] is None and np.all(np.isfinite(th)) and float(a[last].max()) < RECOVER_TOL
                          and abs(float(t[-1]) - case.stop_time) < 1e-6)
    m["final_window_abs_theta1"] = float(a[last].max())
    return m


# --------------------------------------------------------------------------- claims


def _lt(a, b) -> bool:
    """a strictly better (smaller) than b, None meaning infinitely bad."""
    if a is None:
        return False
    return b is None or a < b


def claim_verdicts(stw: dict, do: dict, duration: float = PUSH_DURATION) -> dict[str, dict]:
    """``{claim id: {"verdict", "per_push": [bool], "detail": str}}`` from the two schemes' metrics."""
    out: dict[str, dict] = {}
    if stw.get("fell_at") is not None or do.get("fell_at") is not None or "pushes" not in stw or "pushes" not in do:
        for cid, _ in CLAIMS:
            out[cid] = {"verdict": NA, "per_push": [], "detail": f"STW falls at {_t(stw.get('fell_at'))}, DO-STW falls at {_t(do.get('fell_at'))}"}
        return out
    ps, pd = stw["pushes"], do["pushes"]
    n = min(len(ps), len(pd))

    def verdict(flags: list[bool]) -> str:
        return HOLDS if flags and all(flags) else (FAILS if not any(flags) else MIXED)

    def fmt_pushes(f) -> str:
        return "; ".join(f"push {i + 1}: {f(pd[i], ps[i])}" for i in range(n))

    flags = [_lt(pd[i]["settling_time"], ps[i]["settling_time"]) for i in range(n)]
    out["C1"] = {"verdict": verdict(flags), "per_push": flags,
                 "detail": "settling time to |θ1| < 1e-3 rad within 9 s of the push, DO-STW vs STW: "
                           + fmt_pushes(lambda d, s: f"{_s(d['settling_time'])} vs {_s(s['settling_time'])}")}
    def osc(p):
        return (p["crossings_theta1"], p["swing_ratio"] if p["swing_ratio"] is not None else math.inf)
    flags = [osc(pd[i]) < osc(ps[i]) for i in range(n)]
    out["C2"] = {"verdict": verdict(flags), "per_push": flags,
                 "detail": "(zero crossings of θ1 with ±1e-4 rad hysteresis, swing ratio against/along the push) in the 9 s after the push, DO-STW vs STW: "
                           + fmt_pushes(lambda d, s: f"({d['crossings_theta1']}, {_g(d['swing_ratio'], 3)}) vs ({s['crossings_theta1']}, {_g(s['swing_ratio'], 3)})")
                           + "; θ̇1 crossings (±1e-3 rad/s): " + fmt_pushes(lambda d, s: f"{d['crossings_dtheta1']} vs {s['crossings_dtheta1']}")}
    flags = [pd[i]["peak_abs_theta1"] < ps[i]["peak_abs_theta1"] for i in range(n)]
    out["C3"] = {"verdict": verdict(flags), "per_push": flags,
                 "detail": "peak |θ1| after the push [rad], DO-STW vs STW: "
                           + fmt_pushes(lambda d, s: f"{_g(d['peak_abs_theta1'])} vs {_g(s['peak_abs_theta1'])}")
                           + "; ISE of θ1 in the 9 s window [rad²·s]: "
                           + fmt_pushes(lambda d, s: f"{_g(d['ise_theta1'])} vs {_g(s['ise_theta1'])}")}
    flags = [pd[i]["dtau_std"] < ps[i]["dtau_std"] for i in range(n)]
    out["C4"] = {"verdict": verdict(flags), "per_push": flags,
                 "detail": "std of Δτ per step in the 9 s window [N·m], DO-STW vs STW: "
                           + fmt_pushes(lambda d, s: f"{_g(d['dtau_std'])} vs {_g(s['dtau_std'])}")
                           + "; total variation of τ [N·m]: "
                           + fmt_pushes(lambda d, s: f"{_g(d['tau_tv'])} vs {_g(s['tau_tv'])}")
                           + f"; whole run std Δτ {_g(do.get('dtau_std'))} vs {_g(stw.get('dtau_std'))}"}
    for cid, name in (("C5a", "d1_hat"), ("C5b", "d2_hat")):
        quiet = do.get(f"{name}_quiet") or 0.0
        flags = []
        for i in range(n):
            p = pd[i]
            pk, at = p.get(f"peak_abs_{name}"), p.get(f"peak_{name}_at")
            flags.append(pk is not None and pk >= DHAT_RATIO * quiet and pk >= DHAT_FLOOR
                         and at <= p["time"] + duration + DHAT_LAG + 1e-9)
        out[cid] = {"verdict": verdict(flags), "per_push": flags,
                    "detail": f"DO-STW peak |{name}| in the 1 s after the push [N·m] (time): "
                              + "; ".join(f"push {i + 1}: {_g(pd[i].get(f'peak_abs_{name}'))} at {_g(pd[i].get(f'peak_{name}_at'), 5)} s"
                                          for i in range(n))
                              + f"; quiet level (t ≥ 5 s, outside 2 s after the pushes) {_g(quiet)} N·m; criterion: peak ≥ 10 × quiet and ≥ 1e-6 N·m, "
                              f"≤ 0.1 s after the push ends"}
    return out


# --------------------------------------------------------------------------- formatting


def _g(x, n: int = 4) -> str:
    if x is None:
        return "—"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    x = float(x)
    if not math.isfinite(x):
        return str(x)
    if x == 0.0:
        return "0"
    return f"{x:.{n}g}"


def _s(x) -> str:
    return f"> {WINDOW:g} s (not settled)" if x is None else f"{_g(x)} s"


def _t(x) -> str:
    return "—" if x is None else f"t = {_g(x)} s"


def claim_line(cid: str, name: str, preset: str, timing: str, v: dict) -> str:
    """The report line of one verdict (the test compares these lines with the committed report)."""
    return f"- **{cid} {name}** · {preset} · {TIMING_LABEL[timing]}: **{v['verdict']}** — {v['detail']}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"] + ["| " + " | ".join(r) + " |" for r in rows]


# --------------------------------------------------------------------------- figures


def plot_figures(runs: dict[str, RunOutcome], preset: str, timing: str, fig_dir: Path) -> list[Path]:
    """Figs. 3-5 for one preset and timing, STW and DO-STW overlaid; returns the PNG paths."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    specs = (
        ("fig3", "Fig. 3", (("plant.theta1", r"pendulum angle $\theta_1$ [rad]"), ("plant.dtheta1", r"pendulum rate $\dot\theta_1$ [rad/s]"))),
        ("fig4", "Fig. 4", (("plant.dtheta2", r"wheel rate $\dot\theta_2$ [rad/s]"), ("controller.tau", r"torque $\tau$ [N m]"))),
        ("fig5", "Fig. 5", (("observer.d1_hat", r"$\hat d_1$ [N m]"), ("observer.d2_hat", r"$\hat d_2$ [N m]"))),
    )
    style = {"STW": dict(color="tab:blue", lw=0.8), "DO-STW": dict(color="tab:red", lw=0.8)}
    paths = []
    for key, title, panels in specs:
        fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 5.2))
        for ax, (col, ylabel) in zip(axes, panels):
            for scheme in SCHEMES:
                r = runs[scheme]
                if r.results is None:
                    continue
                lab = scheme
                if key == "fig5" and scheme == "STW":
                    lab = "STW (observer runs, estimates unused)"
                ax.plot(r.results["time"], r.results[col], label=lab, **style[scheme],
                        ls="--" if key == "fig5" and scheme == "STW" else "-")
                for tp in r.case.times:
                    ax.axvspan(tp, tp + r.case.duration, color=style[scheme]["color"], alpha=0.25, lw=0)
            ax.set_ylabel(ylabel)
            ax.grid(True, lw=0.3)
        axes[0].legend(fontsize=8, loc="upper right")
        axes[-1].set_xlabel("time [s]")
        fig.suptitle(f"{title} (simulated): {preset}, {TIMING_LABEL[timing]}; push {PUSH_MAGNITUDE:g} N·m × "
                     f"{1e3 * PUSH_DURATION:g} ms on the body (shaded)", fontsize=9)
        fig.tight_layout()
        p = fig_dir / f"{key}_{preset}_{timing}.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)
    return paths


# --------------------------------------------------------------------------- the comparison


@dataclass
class CompareConfig:
    """What :func:`run_compare_study` runs; ``quick`` trims everything but the main comparison."""

    quick: bool = False
    fmu_dir: Path | None = None
    figures: bool = True
    jobs: int = 1


def _sensitivity_variants(quick: bool) -> list[tuple[str, str, dict]]:
    """(key, description, Case changes); alpha1 changes are factors of the preset's alpha1."""
    v = [
        ("mag-x0.5", "push magnitude × 0.5 (0.25 N·m)", {"magnitude": 0.5 * PUSH_MAGNITUDE}),
        ("mag-x2", "push magnitude × 2 (1 N·m)", {"magnitude": 2.0 * PUSH_MAGNITUDE}),
        ("dur-20ms", "push duration 20 ms", {"duration": 0.02}),
        ("dur-100ms", "push duration 100 ms", {"duration": 0.1}),
        ("h-0.5ms", "sample time 0.5 ms", {"step": 0.5e-3}),
        ("h-2ms", "sample time 2 ms", {"step": 2e-3}),
        ("alpha1-x0.5", "α1 × 0.5 (0.05 / 0.5 s⁻¹)", {"alpha1": 0.5}),
        ("alpha1-x2", "α1 × 2 (0.2 / 2 s⁻¹)", {"alpha1": 2.0}),
        ("phi-x4", "observer gain φ × 4 (L1 = diag(20, 20); not ambiguous, probes the mechanism)", {"phi": 20.0}),
    ]
    if quick:
        v = [x for x in v if x[0] in ("mag-x2",)]
    return v


def _robustness_variants(quick: bool) -> list[tuple[str, str, dict]]:
    v = [
        ("model+20", "controller and observer model +20 % (every Table I parameter but g)", {"model_scale": 1.2}),
        ("model-20", "controller and observer model −20 %", {"model_scale": 0.8}),
        ("encoder-noise", "encoder 4096 counts/rev on both angles + velocity noise 0.002 rad/s (seed 1)",
         {"encoder_cpr": 4096, "noise_std": 0.002, "seed": 1}),
        ("delay-1", "one extra step of measurement delay (plant delay_steps = 1)", {"delay_steps": 1}),
    ]
    if quick:
        v = [x for x in v if x[0] in ("encoder-noise",)]
    return v


def _bisect(runner: Runner, preset: str, scheme: str, iterations: int) -> dict:
    """Largest recoverable push magnitude (single push at 10 s, run to 20 s)."""
    base = Case(preset, scheme == "DO-STW", (BISECT_PUSH_AT,), stop_time=BISECT_STOP)
    tried: list[dict] = []

    def ok(mag: float) -> bool:
        o = runner.run(replace(base, magnitude=mag))
        m = o.metrics
        tried.append({"magnitude": mag, "recovered": m["recovered"], "fell_at": m.get("fell_at"),
                      "peak_abs_theta1": m.get("peak_abs_theta1"), "peak_abs_dtheta2": m.get("peak_abs_dtheta2"),
                      "tau_peak_abs": m.get("tau_peak_abs"), "final_window_abs_theta1": m.get("final_window_abs_theta1")})
        return bool(m["recovered"])

    lo, hi = 0.0, BISECT_START
    while hi <= BISECT_MAX and ok(hi):
        lo, hi = hi, 2.0 * hi
    if hi > BISECT_MAX:
        return {"largest_recovered": lo, "smallest_failed": None, "tried": tried}
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    best = next((x for x in tried if x["magnitude"] == lo), None)
    return {"largest_recovered": lo, "smallest_failed": hi, "at_largest": best, "tried": tried}


_WORKER: Runner | None = None


def _init_worker(fmu_dir) -> None:
    global _WORKER
    _WORKER = Runner(fmu_dir)


def _task(task: tuple) -> tuple[Any, int, float]:
    """One unit of work (in a worker process or in-process): a list of cases, or one bisection."""
    r = _WORKER
    n0, s0 = r.n_runs, r.sim_seconds
    if task[0] == "cases":
        res: Any = [r.run(c).metrics for c in task[1]]
    else:
        res = _bisect(r, *task[1:])
    return res, r.n_runs - n0, r.sim_seconds - s0


def _plan(quick: bool) -> list[tuple[str, str, str, tuple]]:
    """(section, key, preset-or-scheme key, task) for everything after the main comparison."""
    from iwip_fmu.model.controller import PRESETS

    plan = []
    for section, variants in (("sensitivity", _sensitivity_variants(quick)), ("robustness", _robustness_variants(quick))):
        for key, _desc, changes in variants:
            for preset in PRESETS_COMPARED:
                ch = dict(changes)
                if "alpha1" in ch:
                    ch["alpha1"] = ch["alpha1"] * PRESETS[preset].alpha1
                plan.append((section, key, preset, ("cases", tuple(main_case(preset, s, "equal", **ch) for s in SCHEMES))))
    iters = 2 if quick else 7
    for preset in PRESETS_COMPARED:
        for scheme in SCHEMES:
            plan.append(("bisection", f"{preset}|{scheme}", "", ("bisect", preset, scheme, iters)))
    return plan


def run_compare_study(cfg: CompareConfig, log=None) -> dict:
    """Run everything and return the report data (:func:`write_report` writes it).

    With ``cfg.jobs > 1`` the sensitivity, robustness and bisection runs go to that many
    worker processes (spawned, each with its own master) while this process runs the main
    comparison; every run is independent and deterministic, so the numbers do not depend
    on ``jobs``.
    """
    t_start = time.perf_counter()
    say = log or (lambda s: None)
    global _WORKER
    runner = Runner(cfg.fmu_dir)
    plan = _plan(cfg.quick)
    pool = futures = None
    if cfg.jobs > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(cfg.jobs, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_init_worker, initargs=(cfg.fmu_dir,))
        futures = [pool.submit(_task, item[3]) for item in plan]
    data: dict[str, Any] = {"quick": cfg.quick, "main": {}, "claims": {}, "sensitivity": {}, "robustness": {},
                            "bisection": {}, "ambiguities": {}}
    try:
        outcomes: dict[tuple[str, str, str], RunOutcome] = {}
        # -- main comparison
        for preset in PRESETS_COMPARED:
            for timing in TIMINGS:
                for scheme in SCHEMES:
                    o = runner.run(main_case(preset, scheme, timing), keep=True)
                    outcomes[(preset, timing, scheme)] = o
                    data["main"][f"{preset}|{timing}|{scheme}"] = {"case": asdict(o.case), "metrics": o.metrics}
                v = claim_verdicts(outcomes[(preset, timing, "STW")].metrics, outcomes[(preset, timing, "DO-STW")].metrics)
                data["claims"][f"{preset}|{timing}"] = v
            say(f"main comparison: {preset} done")
        data["_outcomes"] = outcomes
        # -- ambiguities that cannot be run as a comparison: they fall
        amb: dict[str, Any] = {}
        for preset in PRESETS_COMPARED:
            for scheme in SCHEMES:
                for variant in ("eq22-printed", "eq28-printed"):
                    o = runner.run(main_case(preset, scheme, "equal", variant=variant))
                    amb[f"{variant}|{preset}|{scheme}"] = {"fell_at": o.metrics.get("fell_at")}
        for scheme in SCHEMES:
            o = runner.run(main_case("paper-torque", scheme, "equal", reading="acceleration", stop_time=5.0, times=()))
            amb[f"printed-gains-acceleration|{scheme}"] = {"fell_at": o.metrics.get("fell_at"), "error": o.error,
                                                         "peak_abs_theta1": o.metrics.get("peak_abs_theta1")}
        data["ambiguities"] = amb
        say("printed-equation variants done")
        # -- sensitivity, robustness (equal timing), largest recoverable push
        n_runs, sim_s = runner.n_runs, runner.sim_seconds
        if futures is None:
            _WORKER = runner
            results = []
            for item in plan:
                results.append(_task(item[3]))
                say(f"{item[0]} {item[1]} {item[2]} done")
            n_runs, sim_s = runner.n_runs, runner.sim_seconds
        else:
            results = []
            for item, f in zip(plan, futures):
                results.append(f.result())
                say(f"{item[0]} {item[1]} {item[2]} done")
            n_runs += sum(r[1] for r in results)
            sim_s += sum(r[2] for r in results)
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    descs = {k: d for k, d, _ in _sensitivity_variants(cfg.quick) + _robustness_variants(cfg.quick)}
    for (section, key, preset, task), (res, _, _) in zip(plan, results):
        if section == "bisection":
            data["bisection"][key] = res
            continue
        ms = dict(zip(SCHEMES, res))
        entry = data[section].setdefault(key, {"description": descs[key]})
        c0 = task[1][0]
        changes = {k: v for k, v in asdict(c0).items() if k not in ("preset", "observer", "times") and v != getattr(Case(c0.preset, False), k)}
        entry[preset] = {"changes": changes, "metrics": ms, "claims": claim_verdicts(ms["STW"], ms["DO-STW"], c0.duration)}
    data["n_runs"] = n_runs
    data["simulated_seconds"] = sim_s
    data["jobs"] = cfg.jobs
    data["run_time"] = time.perf_counter() - t_start
    return data


# --------------------------------------------------------------------------- the report


def c1_tolerance_rows(data: dict) -> list[list[str]]:
    """C1 re-evaluated on the same runs with other settling tolerances: [preset, timing, tol, verdict, numbers]."""
    rows = []
    for preset in PRESETS_COMPARED:
        for timing in TIMINGS:
            ps, pd = (data["main"][f"{preset}|{timing}|{s}"]["metrics"]["pushes"] for s in SCHEMES)
            for tol in (SETTLE_TOLS_EXTRA[0], SETTLE_TOL) + SETTLE_TOLS_EXTRA[1:]:
                key = f"{tol:g}"

                def st(p):
                    return p["settling_time"] if tol == SETTLE_TOL else p["settling_by_tol"][key]
                flags = [_lt(st(d), st(s_)) for d, s_ in zip(pd, ps)]
                v = HOLDS if all(flags) else (FAILS if not any(flags) else MIXED)
                rows.append([preset, timing, key + (" (default)" if tol == SETTLE_TOL else ""), v,
                             "; ".join(f"{_s2(st(d))} vs {_s2(st(s_))}" for d, s_ in zip(pd, ps))])
    return rows


def _claims_lines(data: dict) -> list[str]:
    lines = []
    for cid, name in CLAIMS:
        lines.append(f"### {cid}: {name}")
        lines.append("")
        lines.append(f"Paper: {CLAIM_TEXT[cid]}.")
        lines.append("")
        for preset in PRESETS_COMPARED:
            for timing in TIMINGS:
                lines.append(claim_line(cid, name, preset, timing, data["claims"][f"{preset}|{timing}"][cid]))
        lines.append("")
        if cid == "C1":
            lines += ["C1 depends on the settling tolerance; the same runs with other tolerances "
                      "(settling time after push 1; push 2 [s], DO-STW vs STW):", ""]
            lines += _table(["preset", "timing", "tolerance [rad]", "C1", "DO-STW vs STW"], c1_tolerance_rows(data))
            lines.append("")
    return lines


def verdict_lines(text: str) -> list[str]:
    """The claim verdict lines of a report (what must not drift between code and docs)."""
    return [ln for ln in text.splitlines() if ln.startswith("- **C") and " · " in ln]


def _main_tables(data: dict) -> list[str]:
    lines = ["Per push (window of 9 s from the push start; d̂ peaks in the first second):", ""]
    hdr = ["preset", "timing", "scheme", "push", "peak \\|θ1\\| [rad]", "settling [s]", "ISE θ1 [rad²·s]",
           "θ1 crossings", "swing ratio", "θ̇1 crossings", "std Δτ [N·m]", "TV τ [N·m]", "peak \\|d̂1\\| [N·m]", "peak \\|d̂2\\| [N·m]"]
    rows = []
    for preset in PRESETS_COMPARED:
        for timing in TIMINGS:
            for scheme in SCHEMES:
                m = data["main"][f"{preset}|{timing}|{scheme}"]["metrics"]
                for i, p in enumerate(m["pushes"]):
                    rows.append([preset, timing, scheme, f"{i + 1} ({p['time']:g} s)", _g(p["peak_abs_theta1"]),
                                 _g(p["settling_time"]) if p["settling_time"] is not None else f"> {WINDOW:g}",
                                 _g(p["ise_theta1"]), _g(p["crossings_theta1"]), _g(p["swing_ratio"], 3),
                                 _g(p["crossings_dtheta1"]), _g(p["dtau_std"]), _g(p["tau_tv"]),
                                 _g(p.get("peak_abs_d1_hat")), _g(p.get("peak_abs_d2_hat"))])
    lines += _table(hdr, rows)
    lines += ["", "Whole run (0–30 s):", ""]
    hdr = ["preset", "timing", "scheme", "settling after the last push [s]", "ISE θ1 [rad²·s]", "RMS τ [N·m]",
           "peak \\|τ\\| [N·m]", "std Δτ [N·m]", "TV τ [N·m]", "peak \\|θ̇2\\| [rad/s]", "final θ̇2 [rad/s]", "final \\|θ1\\| [rad]"]
    rows = []
    for preset in PRESETS_COMPARED:
        for timing in TIMINGS:
            for scheme in SCHEMES:
                m = data["main"][f"{preset}|{timing}|{scheme}"]["metrics"]
                rows.append([preset, timing, scheme, _g(m["settling_time"]), _g(m["ise_theta1"]), _g(m["tau_rms"]),
                             _g(m["tau_peak_abs"]), _g(m["dtau_std"]), _g(m["tau_total_variation"]),
                             _g(m["peak_abs_dtheta2"]), _g(m["final_dtheta2"]), _g(m["final_abs_theta1"])])
    amb = data.get("ambiguities", {})
    for scheme in SCHEMES:
        e = amb.get(f"printed-gains-acceleration|{scheme}")
        if e is not None:
            rows.append(["printed gains, acceleration reading", "(no push)", scheme, f"falls at t = {_g(e['fell_at'])} s"]
                        + ["—"] * (len(hdr) - 4))
    lines += _table(hdr, rows)
    acc = [f"{s} falls at t = {_g(amb[f'printed-gains-acceleration|{s}']['fell_at'])} s"
           for s in SCHEMES if f"printed-gains-acceleration|{s}" in amb]
    if acc:
        lines += ["", "The printed gains K1 = 1.2, K2 = 0.15, α1 = 0.1 in the **acceleration** reading do not stabilise: "
                  + ", ".join(acc) + " (|θ1| ≥ π/2, from θ1(0) = 0.05 rad before any push); they are not compared."]
    return lines


def _verdict_cells(claims: dict, ref: dict) -> list[str]:
    cells = []
    for cid, _ in CLAIMS:
        v = claims[cid]["verdict"]
        flip = v != ref[cid]["verdict"]
        short = {HOLDS: "holds", FAILS: "no", MIXED: "mixed", NA: "n/a"}[v]
        cells.append(f"**{short} ⚑**" if flip else short)
    return cells


def _variant_rows(section: dict, data: dict, kind: str) -> tuple[list[str], list[str], dict]:
    """Verdict table and numbers table of the sensitivity or robustness section; flip counts."""
    hdr = ["variant", "preset"] + [cid for cid, _ in CLAIMS]
    rows, num_rows = [], []
    flips: dict[str, int] = {cid: 0 for cid, _ in CLAIMS}
    for key, entry in section.items():
        for preset in PRESETS_COMPARED:
            e = entry[preset]
            ref = data["claims"][f"{preset}|equal"]
            cells = _verdict_cells(e["claims"], ref)
            for (cid, _), c in zip(CLAIMS, cells):
                flips[cid] += "⚑" in c
            rows.append([entry["description"], preset] + cells)
            ms = e["metrics"]
            s, d = ms["STW"], ms["DO-STW"]

            def pp(m, k, i=0):
                ps = m.get("pushes") or []
                return ps[i].get(k) if len(ps) > i else None

            def fell(m):
                return f"falls at {_g(m['fell_at'])} s" if m.get("fell_at") is not None else ""
            num_rows.append([entry["description"], preset,
                             f"{_g(pp(d, 'peak_abs_theta1'))} / {_g(pp(s, 'peak_abs_theta1'))}",
                             f"{_s2(pp(d, 'settling_time'))} / {_s2(pp(s, 'settling_time'))}",
                             f"({_g(pp(d, 'crossings_theta1'))}, {_g(pp(d, 'swing_ratio'), 3)}) / ({_g(pp(s, 'crossings_theta1'))}, {_g(pp(s, 'swing_ratio'), 3)})",
                             f"{_g(pp(d, 'dtau_std'))} / {_g(pp(s, 'dtau_std'))}",
                             f"{_g(pp(d, 'peak_abs_d1_hat'))} ({_g(pp(d, 'peak_d1_hat_at'), 5)} s) / "
                             f"{_g(pp(d, 'peak_abs_d2_hat'))} ({_g(pp(d, 'peak_d2_hat_at'), 5)} s); quiet "
                             f"{_g(d.get('d1_hat_quiet'), 2)} / {_g(d.get('d2_hat_quiet'), 2)}",
                             f"{_g(d.get('final_abs_theta1'))} / {_g(s.get('final_abs_theta1'))}",
                             (fell(d) + " " + fell(s)).strip() or "—"])
    num_hdr = ["variant", "preset", "peak \\|θ1\\| push 1 [rad] DO / STW", "settling push 1 [s] DO / STW",
               "(θ1 crossings, swing) push 1 DO / STW", "std Δτ push 1 [N·m] DO / STW",
               "DO peak \\|d̂1\\| / \\|d̂2\\| push 1 [N·m] (time)", "final \\|θ1\\| [rad] DO / STW", "falls"]
    return _table(hdr, rows), _table(num_hdr, num_rows), flips


def _s2(x) -> str:
    return f"> {WINDOW:g}" if x is None else _g(x)


def _preset(name: str):
    from iwip_fmu.model.controller import PRESETS

    return PRESETS[name]


def _flip_summary(data: dict, keys) -> str:
    """Verdict flips (vs nominal equal timing) over the given sensitivity rows, as one phrase."""
    present = [k for k in keys if k in data["sensitivity"]]
    if not present:
        return "not run in this configuration"
    flips = []
    for k in present:
        for preset in PRESETS_COMPARED:
            ref = data["claims"][f"{preset}|equal"]
            for cid, _ in CLAIMS:
                v = data["sensitivity"][k][preset]["claims"][cid]["verdict"]
                if v != ref[cid]["verdict"]:
                    flips.append(f"{cid} {ref[cid]['verdict']} → {v} ({preset}, {data['sensitivity'][k]['description']})")
    return (f"{len(flips)} verdict flip(s) in {len(present) * len(PRESETS_COMPARED) * len(CLAIMS)} verdicts"
            + (": " + "; ".join(flips) if flips else ""))


def _preset_diff(data: dict) -> str:
    out = []
    for timing in TIMINGS:
        a, b = (data["claims"][f"{p}|{timing}"] for p in PRESETS_COMPARED)
        d = [f"{cid} ({a[cid]['verdict']} vs {b[cid]['verdict']})" for cid, _ in CLAIMS if a[cid]["verdict"] != b[cid]["verdict"]]
        out.append(f"{TIMING_LABEL[timing]}: " + (", ".join(d) if d else "none"))
    return f"{PRESETS_COMPARED[0]} vs {PRESETS_COMPARED[1]}, " + "; ".join(out)


def _timing_diff(data: dict) -> str:
    out = []
    for preset in PRESETS_COMPARED:
        a, b = data["claims"][f"{preset}|paper"], data["claims"][f"{preset}|equal"]
        d = [f"{cid} ({a[cid]['verdict']} vs {b[cid]['verdict']})" for cid, _ in CLAIMS if a[cid]["verdict"] != b[cid]["verdict"]]
        out.append(f"{preset}: " + (", ".join(d) if d else "none"))
    return "; ".join(out)


def render_report(data: dict, figures: dict[str, list[str]]) -> str:
    """The Markdown report (``docs/paper-reproduction.md``)."""
    L: list[str] = []
    L += ["# Paper reproduction: STW vs DO-STW on the IWIP (Sec. V, Figs. 3–5)", "",
          "<!-- Generated by `iwip-fmu compare` (orchestration/compare.py). Do not edit by hand: "
          "tests/test_compare.py checks that the claim verdict lines match a fresh run. -->", ""]
    if data["quick"]:
        L += ["> **Quick configuration** (`--quick`): the main comparison and the claim verdicts are complete; "
              "the sensitivity, robustness and bisection sections are reduced.", ""]
    L += [f"Generated by `iwip-fmu compare{' --quick' if data['quick'] else ''}`: {data['n_runs']} closed-loop runs "
          f"({data['simulated_seconds']:g} simulated seconds) through the fmpy master (`iwip_fmu.orchestration.master`) "
          f"in {data['run_time']:.0f} s of wall time with {data.get('jobs', 1)} worker process(es) (plus {data.get('figure_time', 0.0):.0f} s for the figures). Every number below comes from those runs; the noise is seeded, "
          "so re-running gives the same numbers. The same numbers are in `paper-reproduction.json`.", ""]
    L += ["## Set-up", "",
          f"- Plant (12) with Table I parameters, RK4 at the communication step h = 1 ms; Gauss-Seidel coupling "
          "plant → observer → controller (`orchestration/SystemStructure.ssd`).",
          f"- Initial tilt θ1(0) = {THETA1_0:g} rad, at rest; 30 s runs.",
          f"- Two pushes on the pendulum body (`plant.d1`), each {PUSH_MAGNITUDE:g} N·m for {1e3 * PUSH_DURATION:g} ms "
          "(the paper gives neither the magnitude nor the duration).",
          "- **paper timing**: STW pushed at 10 s and 20.5 s, DO-STW at 10.5 s and 21 s, as in Sec. V; "
          "**equal timing**: both at 10 s and 20.5 s (the fair comparison; the sensitivity and robustness rows use it).",
          "- STW = controller with `use_observer = false` (the observer still runs and is recorded; its estimates are not used); "
          "DO-STW = `use_observer = true`, L1 = diag(5, 5).",
          "- Presets (`iwip_fmu.model.controller.PRESETS`, README): `paper-torque` = the printed K1 = 1.2, K2 = 0.15, α1 = 0.1 with "
          "the STW output read as a torque; `levant-acceleration` = STW output read as the wheel acceleration "
          f"u = θ̈2 with Levant's gains (k1 = {_g(_preset('levant-acceleration').k1)}, k2 = {_g(_preset('levant-acceleration').k2)}, "
          f"α1 = {_g(_preset('levant-acceleration').alpha1)}). The printed gains in the acceleration reading fall "
          "(see *Ambiguities*), so they are not compared.",
          "- Per-push metrics use the 9 s after each push start (9 s fits after every push in both timings); "
          "settling = time after the push from which |θ1| stays below 1e-3 rad to the end of that window.",
          ""]
    L += ["## Claims of Sec. V and whether they hold in simulation", "",
          "Metric definitions (the same rules are in the module docstring of `orchestration/compare.py`):", "",
          "- **C1 faster convergence**: settling time after each push (shorter is better).",
          "- **C2 fewer oscillations**: per push, the pair (zero crossings of θ1 counted with a ±1e-4 rad hysteresis, "
          "swing ratio = largest excursion against the push direction ÷ largest excursion along it, both from θ1 at the push start), compared "
          "lexicographically (fewer crossings first, then the smaller counter-swing); θ̇1 crossings (±1e-3 rad/s) are listed too.",
          "- **C3 better rejection**: peak |θ1| after each push (smaller is better); ISE of θ1 over the window listed too.",
          "- **C4 smoother control input**: std of Δτ per step over the window (smaller is better); total variation listed too.",
          "- **C5 d̂ peaks at the pushes** (d̂1 and d̂2 separately, DO-STW run): the peak of |d̂| in the second after the push "
          "comes ≤ 0.1 s after the push ends, is ≥ 10× the largest |d̂| over the quiet part of the run "
          "(t ≥ 5 s, outside the 2 s after each push) and ≥ 1e-6 N·m (above rounding).",
          "",
          f"A claim **{HOLDS}** if DO-STW is better at both pushes, **{FAILS}** if at neither, **{MIXED}** otherwise.", ""]
    L += _claims_lines(data)
    L += ["## Metrics", ""]
    L += _main_tables(data)
    L += [""]
    L += ["## Figures", "", "Both schemes overlaid; the pushes are shaded (blue STW, red DO-STW). "
          "In Fig. 5 the STW curves are the estimates of the observer running alongside, not used by the controller.", ""]
    for key, paths in figures.items():
        preset, timing = key.split("|")
        L.append(f"**{preset}, {TIMING_LABEL[timing]}**")
        L.append("")
        for p, title in zip(paths, ("Fig. 3: θ1 and θ̇1", "Fig. 4: θ̇2 and τ", "Fig. 5: d̂1 and d̂2")):
            L.append(f"![{title} — {preset}, {TIMING_LABEL[timing]}]({p})")
        L.append("")
    # -- ambiguities
    amb = data["ambiguities"]
    L += ["## Ambiguities of the paper, readings chosen and their effect", ""]
    rows = []
    e22 = "; ".join(f"{p} {s}: falls at {_g(amb[f'eq22-printed|{p}|{s}']['fell_at'])} s" for p in PRESETS_COMPARED for s in SCHEMES)
    e28 = "; ".join(f"{p} {s}: falls at {_g(amb[f'eq28-printed|{p}|{s}']['fell_at'])} s" for p in PRESETS_COMPARED for s in SCHEMES)
    acc = "; ".join(f"{s}: falls at {_g(amb[f'printed-gains-acceleration|{s}']['fell_at'])} s" for s in SCHEMES)
    rows.append(["(22) printed θ̇1d = +m0 g sin z2 /(1+z1²)", "θ̇1d = −ż1/(1+z1²), the derivative of (21)",
                 f"printed sign (reference loop, same sampling): {e22} — no comparison possible, the verdicts cannot be assessed"])
    rows.append(["(28) printed σ = (θ1d − θ1) + α1(θ1d − θ1)", "σ = (θ̇1d − θ̇1) + α1(θ1d − θ1) (the text below (28) names θ̇1d)",
                 f"as printed (reference loop): {e28} — relative degree 2, the STW cannot hold σ = 0; verdicts cannot be assessed"])
    rows.append(["units of K1 = 1.2, K2 = 0.15", "two presets: `paper-torque` (torque reading) and `levant-acceleration`",
                 f"printed gains in the acceleration reading (master, 5 s runs): {acc}. Verdicts that differ between the two "
                 f"stabilising presets: {_preset_diff(data)}"])
    rows.append(["push magnitude and duration (not given)", f"{PUSH_MAGNITUDE:g} N·m for {1e3 * PUSH_DURATION:g} ms on the body",
                 "×0.5 / ×2 and 20 / 100 ms (*Sensitivity*): " + _flip_summary(data, ("mag-x0.5", "mag-x2", "dur-20ms", "dur-100ms"))])
    rows.append(["sample time (not given)", "1 ms, STW integral by forward Euler", "0.5 / 2 ms (*Sensitivity*): " + _flip_summary(data, ("h-0.5ms", "h-2ms"))])
    rows.append(["α1 = 0.1 for which units", "α1 of the preset (0.1 s⁻¹ paper-torque, 1 s⁻¹ levant)", "×0.5 / ×2 (*Sensitivity*): " + _flip_summary(data, ("alpha1-x0.5", "alpha1-x2"))])
    rows.append(["push times differ between the schemes (10/20.5 vs 10.5/21 s)", "both: paper timing and equal timing",
                 "verdicts that differ between paper and equal timing: " + _timing_diff(data)])
    rows.append(["(11), (13) write I1, (12) writes I", "the same inertia I = m l² + M L² + i1", "—"])
    rows.append(["observer accelerations by \"numerical derivation\"", "backward difference of the measured velocities over one sample; "
                 "first-order filter discretised exactly", "—"])
    L += _table(["paper", "reading chosen", "effect of the alternative"], rows)
    L += [""]
    # -- sensitivity
    L += ["## Sensitivity of the verdicts (equal timing)", "",
          "Each row reruns the equal-timing comparison with one reading changed; a verdict that differs from the "
          "nominal equal-timing verdict of the same preset is marked **⚑** (flip). holds = HOLDS, no = DOES NOT HOLD.", ""]
    vt, nt, flips = _variant_rows(data["sensitivity"], data, "sensitivity")
    nominal = [["nominal (equal timing)", p] + [{HOLDS: "holds", FAILS: "no", MIXED: "mixed", NA: "n/a"}[data["claims"][f"{p}|equal"][c]["verdict"]]
                                                for c, _ in CLAIMS] for p in PRESETS_COMPARED]
    L += vt[:2] + ["| " + " | ".join(r) + " |" for r in nominal] + vt[2:]
    L += ["", "Numbers behind the rows (push 1; DO-STW / STW):", ""] + nt + [""]
    n_rows = len(data["sensitivity"]) * len(PRESETS_COMPARED)
    L += [f"Flips per claim over the {n_rows} sensitivity rows: "
          + ", ".join(f"{cid} {flips[cid]}" for cid, _ in CLAIMS) + ".", ""]
    # -- robustness
    L += ["## Robustness (equal timing)", "",
          "The same comparison with non-ideal conditions; ⚑ marks a verdict differing from the nominal one. "
          "With the encoder and the delay the recorded θ1 is the measured (quantised, delayed) angle "
          "(the quantum 2π/4096 = 1.53e-3 rad exceeds the 1e-3 rad settling tolerance: a quantised angle below "
          "the tolerance is exactly 0).", ""]
    vt, nt, rflips = _variant_rows(data["robustness"], data, "robustness")
    L += vt[:2] + ["| " + " | ".join(r) + " |" for r in nominal] + vt[2:]
    L += ["", "Numbers behind the rows (push 1; DO-STW / STW):", ""] + nt + [""]
    # -- bisection
    L += ["### Largest recoverable push", "",
          f"One push of {1e3 * PUSH_DURATION:g} ms on the body at {BISECT_PUSH_AT:g} s (after the recovery from the initial tilt), "
          f"run to {BISECT_STOP:g} s; *recovered* = |θ1| never reaches π/2 and stays below {RECOVER_TOL:g} rad over the last "
          f"{RECOVER_LAST:g} s. Magnitudes doubled from {BISECT_START:g} N·m until a failure, then bisected "
          f"({2 if data['quick'] else 7} steps). No torque or wheel-speed limit is modelled, so the wheel speed at the "
          "largest recovered push is listed.", ""]
    rows = []
    for preset in PRESETS_COMPARED:
        for scheme in SCHEMES:
            b = data["bisection"][f"{preset}|{scheme}"]
            at = b.get("at_largest") or {}
            rows.append([preset, scheme, _g(b["largest_recovered"]), _g(b["smallest_failed"]),
                         _g(b["largest_recovered"] * PUSH_DURATION), _g(at.get("peak_abs_theta1")),
                         _g(at.get("peak_abs_dtheta2")), _g(at.get("tau_peak_abs"))])
    L += _table(["preset", "scheme", "largest recovered [N·m]", "smallest failed [N·m]", "impulse [N·m·s]",
                 "peak \\|θ1\\| there [rad]", "peak \\|θ̇2\\| there [rad/s]", "peak \\|τ\\| there [N·m]"], rows)
    L += [""]
    L += _discussion(data)
    # -- summary
    L += ["## Summary", ""]
    for preset in PRESETS_COMPARED:
        for timing in TIMINGS:
            c = data["claims"][f"{preset}|{timing}"]
            L.append(f"- {preset}, {TIMING_LABEL[timing]}: " + ", ".join(f"{cid} {c[cid]['verdict']}" for cid, _ in CLAIMS) + ".")
    L.append(f"- Sensitivity flips per claim: " + ", ".join(f"{cid} {flips[cid]}" for cid, _ in CLAIMS)
             + f" (of {n_rows}); robustness flips: " + ", ".join(f"{cid} {rflips[cid]}" for cid, _ in CLAIMS)
             + f" (of {len(data['robustness']) * len(PRESETS_COMPARED)}).")
    tol = [r for r in c1_tolerance_rows(data) if r[1] == "equal"]
    L.append("- C1 against the settling tolerance (equal timing): " + "; ".join(
        f"{p}: " + ", ".join(f"{r[2].split()[0]} rad {r[3]}" for r in tol if r[0] == p) for p in PRESETS_COMPARED) + ".")
    bis = "; ".join(f"{p} {s} {_g(data['bisection'][f'{p}|{s}']['largest_recovered'])} N·m" for p in PRESETS_COMPARED for s in SCHEMES)
    L.append(f"- Largest recoverable push: {bis}.")
    L.append("")
    return "\n".join(L)


def _discussion(data: dict) -> list[str]:
    """Observations drawn from the numbers (each sentence conditional on what the numbers show)."""
    L = ["## Reading of the results", ""]
    sens = data["sensitivity"]
    rob = data["robustness"]
    for preset in PRESETS_COMPARED:
        ms = {s: data["main"][f"{preset}|equal|{s}"]["metrics"] for s in SCHEMES}
        ps, pd = ms["STW"]["pushes"][0], ms["DO-STW"]["pushes"][0]
        m11 = DEFAULT.I + DEFAULT.i2
        txt = (f"- **{preset}** (equal timing, push 1): measured from θ1 at the push start, θ1 moves "
               f"{_g(pd['swing_along'])} rad along the push and {_g(pd['swing_against'])} rad against it with DO-STW "
               f"(STW: {_g(ps['swing_along'])} / {_g(ps['swing_against'])} rad). d̂1 peaks at "
               f"{_g(pd.get('peak_abs_d1_hat'))} N·m at {_g(pd.get('peak_d1_hat_at'), 5)} s, the end of the push "
               f"(0.5 N·m × (1 − e^(−φ·50 ms)) = {_g(PUSH_MAGNITUDE * -math.expm1(-5.0 * PUSH_DURATION))} N·m for φ = 5 s⁻¹), "
               "and decays as e^(−φt) after the push has ended. The push is unmatched (it acts on the unactuated body): "
               "d̂1 reaches the controller only through ż1 in θ̇1d (22) and through β (10), scaled there by "
               f"i2/(I + i2) = {_g(DEFAULT.i2 / m11, 3)}.")
        e = sens.get("phi-x4", {}).get(preset)
        if e and e["metrics"]["DO-STW"].get("pushes"):
            r4 = e["metrics"]["DO-STW"]["pushes"][0]
            lower = r4["swing_against"] < pd["swing_against"]
            txt += (f" If the estimate's lag behind the push drove the counter-swing, a faster observer would shrink it: with "
                    f"φ = 20 s⁻¹ the DO-STW counter-swing is {_g(r4['swing_against'])} rad (nominal {_g(pd['swing_against'])} rad) "
                    f"and its peak |θ1| {_g(r4['peak_abs_theta1'])} rad (nominal {_g(pd['peak_abs_theta1'])} rad): "
                    + ("it shrinks, consistent with that reading." if lower else
                       "it grows, so the lag is not the cause (the faster observer's larger estimate comes with a larger counter-swing)."))
        L.append(txt)
    d2 = max((data["main"][f"{p}|{t}|DO-STW"]["metrics"]["pushes"][i].get("peak_abs_d2_hat") or 0.0)
             for p in PRESETS_COMPARED for t in TIMINGS for i in range(2))
    txt = (f"- d̂2 stays at rounding level (at most {_g(d2)} N·m) in the nominal runs: the push acts on the body and the "
           "observer's model equals the plant, so the wheel row of (30) measures no disturbance. The paper speaks of peaks "
           "\"in the evolution of the estimated disturbances\" (Fig. 5 plots both d̂1 and d̂2); in simulation a d̂2 response "
           "to a push on the body needs a model error:")
    parts = []
    for key in ("model+20", "model-20", "encoder-noise"):
        if key in rob:
            for preset in PRESETS_COMPARED:
                pp_ = rob[key][preset]["metrics"]["DO-STW"].get("pushes") or []
                if pp_:
                    parts.append(f"{key} {preset}: peak |d̂2| {_g(pp_[0].get('peak_abs_d2_hat'))} N·m "
                                 f"(C5b {rob[key][preset]['claims']['C5b']['verdict']})")
    L.append(txt + " " + ("; ".join(parts) if parts else "(no robustness rows in this configuration)") + ".")
    L.append("")
    return L


def write_report(data: dict, out: Path, figures: bool = True) -> tuple[Path, list[Path]]:
    """Write the figures, the Markdown report and the JSON into ``out``; return (report, figures)."""
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    fig_dir = out / "figures"
    figs: dict[str, list[str]] = {}
    written: list[Path] = []
    outcomes = data["_outcomes"]
    if figures:
        for preset in PRESETS_COMPARED:
            for timing in TIMINGS:
                runs = {s: outcomes[(preset, timing, s)] for s in SCHEMES}
                paths = plot_figures(runs, preset, timing, fig_dir)
                written += paths
                figs[f"{preset}|{timing}"] = [str(p.relative_to(out)) for p in paths]
    data["figure_time"] = time.perf_counter() - t0
    report = out / "paper-reproduction.md"
    report.write_text(render_report(data, figs))
    js = {k: v for k, v in data.items() if not k.startswith("_")}
    (out / "paper-reproduction.json").write_text(json.dumps(_jsonable(js), indent=1, sort_keys=True) + "\n")
    return report, written


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


# --------------------------------------------------------------------------- CLI


def add_compare_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``iwip-fmu compare``."""
    p.add_argument("--out", type=Path, default=None,
                   help="output folder for paper-reproduction.md/.json and figures/ (default: out/compare/)")
    p.add_argument("--quick", action="store_true",
                   help="main comparison and figures in full, reduced sensitivity/robustness/bisection (for tests)")
    p.add_argument("--fmu-dir", type=Path, default=None, help="folder holding the FMUs (default: fmus/build/, built if missing)")
    p.add_argument("--jobs", "-j", type=int, default=None,
                   help="worker processes for the sensitivity/robustness/bisection runs (default: min(2, CPUs)); "
                        "the numbers do not depend on it")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing but errors")


def run_compare(args: argparse.Namespace) -> int:
    """Run the comparison and write the report; return 0."""
    from ..fmus import ensure_fmus

    ensure_fmus(None, args.fmu_dir)
    out = args.out if args.out is not None else Path("out") / "compare"
    log = None if args.quiet else (lambda s: print(f"iwip-fmu compare: {s}", file=sys.stderr))
    import os

    jobs = args.jobs if args.jobs is not None else min(2, os.cpu_count() or 1)
    data = run_compare_study(CompareConfig(quick=args.quick, fmu_dir=args.fmu_dir, jobs=max(1, jobs)), log=log)
    report, figs = write_report(data, out)
    if not args.quiet:
        for ln in verdict_lines(report.read_text()):
            print(ln.split(" — ")[0].replace("**", ""))
        print(f"report: {report} ({len(figs)} figures in {out / 'figures'}); {data['n_runs']} runs in {data['run_time']:.1f} s")
    return 0
