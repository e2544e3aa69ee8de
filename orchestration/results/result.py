"""What a run returns (:class:`~iwip_fmu.orchestration.results.result.RunResult`) and its ``metrics.json``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from iwip_fmu.fileio import jsonable

from ..metrics import compute_metrics
from ..scenario import Scenario

__all__ = ["RunResult", "run_metrics", "write_metrics"]


@dataclass
class RunResult:
    """What :func:`iwip_fmu.orchestration.master.run_scenario` and ``Master.run`` return.

    Attributes
    ----------
    results : dict or None
        ``{column: ndarray}``, the columns of ``results.csv`` (see ``Master.columns``); None
        for a run whose rows were only streamed to ``results.csv`` (``keep_results``).
    metrics : dict
        :func:`iwip_fmu.orchestration.metrics.compute_metrics` of the results, plus the run's
        scenario, scheme, step, stop time, status, ``recorder`` and ``stepper``.
    out_dir : Path or None
        Where ``results.csv``, ``metrics.json`` and ``figure.png`` were written.
    wall_time : float
        Seconds spent in the step loop.
    n_steps : int
        Communication steps taken.
    cpu_time : float
        CPU seconds of this process in the step loop (``time.process_time``).
    pacing : dict or None
        ``Pacer.stats().as_dict()`` of a paced (real-time) run, else None.
    recorder : str
        Who formatted ``results.csv``: ``"process"``, ``"inline"`` or ``"none"``.
    stepper : str
        Which step loop ran: ``"native"`` or ``"python"``.
    """

    results: dict[str, np.ndarray] | None
    metrics: dict
    out_dir: Path | None
    wall_time: float = 0.0
    n_steps: int = 0
    scenario: Scenario | None = None
    cpu_time: float = 0.0
    pacing: dict | None = None
    recorder: str = "none"
    stepper: str = "python"

    @property
    def us_per_step(self) -> float:
        """Wall-clock microseconds per macro step of the step loop."""
        return 1e6 * self.wall_time / max(self.n_steps, 1)


def run_metrics(
    sc: Scenario,
    results: dict[str, np.ndarray],
    error: BaseException | None,
    pacing: dict | None,
    recorder: str,
    stepper: str,
    summary: dict | None = None,
) -> dict[str, Any]:
    """The ``metrics.json`` content of a run of ``sc`` (``results`` possibly partial).

    ``summary``: the metrics accumulated while streaming
    (:class:`iwip_fmu.orchestration.results.recorder.StreamMetrics`) instead of
    :func:`iwip_fmu.orchestration.metrics.compute_metrics` of ``results``.
    """
    nrows = len(results.get("time", ()))
    try:
        if summary is not None:
            metrics = dict(summary)
        else:
            metrics = compute_metrics(results, sc.event_times) if nrows > 1 else {}
    except Exception as e:  # pragma: no cover - metrics must never hide the run's result
        metrics = {"error": f"metrics failed: {e}"}
    metrics = {
        "scenario": sc.name,
        "scheme": sc.scheme,
        "step": sc.step,
        "stop_time": sc.n_steps * sc.step,
        "status": "ok" if error is None else "failed",
        **metrics,
    }
    if error is not None:
        metrics["error"] = str(error)
    if pacing is not None:
        metrics["pacing"] = pacing
    metrics["recorder"] = recorder
    metrics["stepper"] = stepper
    return metrics


def write_metrics(out_dir: Path, metrics: dict) -> Path:
    """``out_dir/metrics.json`` (indented, non-finite floats as null)."""
    p = Path(out_dir) / "metrics.json"
    p.write_text(json.dumps(jsonable(metrics), indent=2) + "\n")
    return p
