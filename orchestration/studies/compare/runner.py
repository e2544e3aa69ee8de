"""Running :class:`~iwip_fmu.orchestration.studies.compare.cases.Case` objects: through the master, or the reference loop for a printed reading.

:class:`Runner` caches one outcome per case; :func:`bisect_push` finds the largest
recoverable push of a preset and variant with it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np

from iwip_fmu.model.controller import STWController
from iwip_fmu.reference import simulate

from ...master import CosimError, Master, get_master
from ...master.snapshot import branches_of
from ...reference_adapter import to_loop_config
from ...scenario import STATIC_INTERFACE, Scenario
from .cases import (
    BISECT_MAX,
    BISECT_PUSH_AT,
    BISECT_START,
    BISECT_STOP,
    COLUMNS,
    FALL_ANGLE,
    PRINTED_READINGS,
    Case,
)
from .metrics import run_metrics

#: Master column -> reference column (:data:`iwip_fmu.reference.COLUMNS`).
_REFERENCE_NAMES = {
    "time": "time",
    "plant.theta1": "theta1",
    "plant.dtheta1": "dtheta1",
    "plant.dtheta2": "dtheta2",
    "controller.tau": "tau",
    "observer.d1_hat": "d1_hat",
    "observer.d2_hat": "d2_hat",
    "plant.d1": "d1",
}


@dataclass
class RunOutcome:
    """Results (subset of columns) and metrics of one :class:`~iwip_fmu.orchestration.studies.compare.cases.Case`."""

    case: Case
    results: dict[str, np.ndarray] | None
    metrics: dict
    error: str = ""


def printed_results(case: Case) -> dict[str, np.ndarray]:
    """The reference loop (Gauss-Seidel, :mod:`iwip_fmu.reference` semantics) with the paper's printed
    (22) or (28) injected into the controller (:data:`~iwip_fmu.orchestration.studies.compare.cases.PRINTED_READINGS`); stops one sample
    after the pendulum falls."""
    if case.printed not in PRINTED_READINGS:
        raise ValueError(
            f"unknown printed reading {case.printed!r}; expected one of {tuple(PRINTED_READINGS)}"
        )
    controller = partial(STWController, **PRINTED_READINGS[case.printed])
    sc = Scenario.from_dict(
        replace(case, printed="").scenario_dict(),
        source=f"compare: {case.label()}",
        interface=STATIC_INTERFACE,
    )
    r = simulate(to_loop_config(sc), controller_cls=controller, fall_angle=FALL_ANGLE)
    return {c: r[_REFERENCE_NAMES[c]] for c in COLUMNS}


def error_time(err: str) -> float | None:
    """The time named in a ``iwip_fmu.orchestration.master.CosimError`` message (``at t = X s``)."""
    mt = re.search(r"at t = ([0-9.eE+-]+) s", err)
    return float(mt.group(1)) if mt else None


class Runner:
    """Runs :class:`~iwip_fmu.orchestration.studies.compare.cases.Case` objects through one cached master (or the reference for printed readings).

    Parameters
    ----------
    fmu_dir : path, optional
        The FMUs (:func:`~iwip_fmu.orchestration.master.get_master`); ignored with ``master``.
    master : Master, optional
        The master to run on (e.g. a worker's, from the FMU bundle).
    """

    def __init__(self, fmu_dir: str | Path | None = None, *, master: Master | None = None):
        self.fmu_dir = fmu_dir
        self.master = master if master is not None else get_master(None, fmu_dir)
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
        self.n_runs += 1
        self.sim_seconds += case.stop_time
        if case.printed:
            res = printed_results(case)
            err = ""
        else:
            sc = Scenario.from_dict(
                case.scenario_dict(), source=f"compare: {case.label()}", interface=self.interface
            )
            try:
                r = branches_of(self.master).run(sc, out_dir=None, progress=False, figure=False)
                res, err = r.results, ""
            except CosimError as e:  # non-finite outputs count as a fall at the failing time
                res, err = None, str(e)
        if res is None:
            m = {"fell_at": error_time(err), "error": err, "recovered": False}
            return RunOutcome(case, None, m, err)
        res = {k: np.asarray(res[k]) for k in COLUMNS if k in res}
        m = run_metrics(res, case)
        return RunOutcome(case, res if keep else None, m)


def bisect_push(
    runner: Runner, preset: str, variant: str, iterations: int, base: Case | None = None
) -> dict:
    """Largest recoverable push magnitude (single push at 10 s, run to 20 s).

    Magnitudes doubled from ``BISECT_START`` until a failure (or above ``BISECT_MAX``),
    then ``iterations`` bisection steps. Returns ``largest_recovered``, ``smallest_failed``,
    ``at_largest`` (the metrics there) and every ``tried`` magnitude. ``base``: the case whose
    magnitude is varied (default: ``preset``/``variant``'s single push at 10 s, run to 20 s).
    """
    if base is None:
        base = Case(preset, variant == "DO-STW", (BISECT_PUSH_AT,), stop_time=BISECT_STOP)
    tried: list[dict] = []

    def ok(mag: float) -> bool:
        o = runner.run(replace(base, magnitude=mag))
        m = o.metrics
        tried.append(
            {
                "magnitude": mag,
                "recovered": m["recovered"],
                "fell_at": m.get("fell_at"),
                "peak_abs_theta1": m.get("peak_abs_theta1"),
                "peak_abs_dtheta2": m.get("peak_abs_dtheta2"),
                "tau_peak_abs": m.get("tau_peak_abs"),
                "final_window_abs_theta1": m.get("final_window_abs_theta1"),
            }
        )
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
