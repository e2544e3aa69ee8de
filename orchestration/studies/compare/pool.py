"""Worker processes for the sensitivity, robustness and bisection runs.

Why a process pool here and not the sweep's Dask runner: the comparison is part of the base
install (Dask is the optional ``[sweep]`` extra), its units of work are heterogeneous (a
pair of cases, or a bisection whose next magnitude depends on the last run) and it runs on
one host. The workers do load their FMUs as the sweep's do: the coordinator reads the FMU
bundle once (:func:`~iwip_fmu.orchestration.master.bundle.fmu_bundle`) and each
spawned worker writes it once and loads its own master from it
(:func:`~iwip_fmu.orchestration.master.bundle.bundle_master`), so no ctypes object
crosses a process boundary. Every run is independent and deterministic, so the numbers do
not depend on the number of workers.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any

from ...master.bundle import bundle_master, fmu_bundle
from .runner import Runner, bisect_push

#: A unit of work: ``("cases", (Case, ...))`` -> list of metrics, or
#: ``("bisect", preset, variant, iterations)`` -> :func:`~iwip_fmu.orchestration.studies.compare.runner.bisect_push`'s dict.
Task = tuple

_WORKER: Runner | None = None


def run_task(runner: Runner, task: Task) -> tuple[Any, int, float]:
    """Run one task on ``runner``: (result, runs made, simulated seconds)."""
    n0, s0 = runner.n_runs, runner.sim_seconds
    if task[0] == "cases":
        res: Any = [runner.run(c).metrics for c in task[1]]
    elif task[0] == "bisect":
        res = bisect_push(runner, *task[1:])
    else:
        raise ValueError(f"unknown task kind {task[0]!r}")
    return res, runner.n_runs - n0, runner.sim_seconds - s0


def _init_worker(bundle: dict) -> None:
    global _WORKER
    _WORKER = Runner(master=bundle_master(bundle))


def _worker_task(task: Task) -> tuple[Any, int, float]:
    return run_task(_WORKER, task)


class WorkerPool:
    """``jobs`` spawned worker processes, each with its own :class:`~iwip_fmu.orchestration.studies.compare.runner.Runner` on the FMUs of
    ``fmu_dir`` (sent as a bundle; a context manager: leaving it cancels what has not started)."""

    def __init__(self, jobs: int, fmu_dir: str | Path | None):
        self._ex = ProcessPoolExecutor(
            jobs,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
            initargs=(fmu_bundle(None, fmu_dir),),
        )

    def submit(self, task: Task) -> Future:
        """Queue ``task``; the future gives :func:`run_task`'s triple."""
        return self._ex.submit(_worker_task, task)

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self._ex.shutdown(wait=True, cancel_futures=True)
