"""Running a campaign: one case (:func:`~iwip_fmu.orchestration.studies.sweep.runner.run_case`, on a worker or in-process) and the whole
campaign on Dask (:func:`~iwip_fmu.orchestration.studies.sweep.runner.run_campaign`: missing cases only, journaled as they finish, then
the table, summary and figures rebuilt). See docs/campaigns.md, "Execution and resume".
"""

from __future__ import annotations

import json
import logging
import os
import socket
import sys
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from iwip_fmu.fileio import atomic_write, jsonable

from ...master.bundle import bundle_master, fmu_bundle
from ...master.snapshot import branches_of
from ...metrics import recovery
from ...scenario import Scenario
from ...ssp import SystemStructure
from .campaign import Campaign, Case, load_campaign
from .figures import write_figures
from .journal import out_lock, read_journal, write_entry
from .summary import build_table, write_summary
from .targets import CampaignError


def _flatten(prefix: str, x: Any, out: dict) -> None:
    if isinstance(x, dict):
        for k, v in x.items():
            _flatten(f"{prefix}.{k}", v, out)
    elif isinstance(x, (list, tuple)):
        for i, v in enumerate(x, 1):
            _flatten(f"{prefix}.{i}", v, out)
    elif isinstance(x, np.generic):
        out[prefix] = x.item()
    else:
        out[prefix] = x


def last_event_time(scenario: Scenario, t0: float = 0.0) -> float:
    """End of the scenario's last event (pulse end, change time); ``t0`` without events."""
    ends = [p.start + p.duration for p in scenario.pulses] + [c.time for c in scenario.changes]
    return max(ends) if ends else t0


def success_of(results: dict, scenario: Scenario, tol: float, hold: float) -> dict:
    """``success``, ``recovery_time`` and ``peak_abs_theta1_after_last_event`` of a completed run.

    The reference time is the end of the last event (:func:`last_event_time`; the first
    sample without events); success: ``|theta1|`` < tol from some time on (the return) to the
    end, and the end is at least ``hold`` seconds after that return
    (:func:`iwip_fmu.orchestration.metrics.recovery`).
    """
    t = np.asarray(results["time"], dtype=float)
    r = recovery(t, results["plant.theta1"], last_event_time(scenario, float(t[0])), tol, hold)
    return {
        "success": r.success,
        "recovery_time": r.recovery_time,
        "peak_abs_theta1_after_last_event": r.peak,
    }


def run_case(spec: dict, bundle: dict) -> dict:
    """Run one case (on a worker process or in-process); never raises for a failing case.

    ``spec``: ``{"case", "key", "scenario" (Scenario, system None), "tol", "hold"}``.
    The FMUs come from ``bundle`` (``iwip_fmu.orchestration.studies.sweep.fmu_bundle``), written once per process folder and
    loaded once per process (``iwip_fmu.orchestration.studies.sweep.bundle_master``).
    """
    row: dict[str, Any] = {
        "case": spec["case"],
        "status": "ok",
        "success": False,
        "recovery_time": None,
        "peak_abs_theta1_after_last_event": None,
        "error": None,
    }
    t0, c0 = _time.perf_counter(), _time.thread_time()
    try:
        master = bundle_master(bundle)
        sc = spec["scenario"]
        res = branches_of(master).run(sc, out_dir=None, progress=False, figure=False)
        row.update(success_of(res.results, sc, spec["tol"], spec["hold"]))
        m = {k: v for k, v in res.metrics.items() if k not in ("scenario", "status", "error")}
        flat: dict[str, Any] = {}
        _flatten("metrics", m, flat)
        row.update(flat)
    except Exception as e:  # a failing case is a row, never a lost case
        row.update(
            status="failed", success=False, error=f"{type(e).__name__}: {e}".splitlines()[0][:2000]
        )
    row["wall_time"] = _time.perf_counter() - t0
    row["cpu_time"] = _time.thread_time() - c0
    row["_worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return row


@dataclass
class SweepResult:
    """What :func:`run_campaign` returns."""

    table: Any  # pandas.DataFrame of the finished cases, in case order
    out_dir: Path
    ran: list[int]  # cases run in this call
    skipped: list[int]  # cases found finished in the journal
    missing: list[int]  # cases still without a result (interrupted, limit)
    wall_time: float = 0.0
    figures: list[Path] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return not self.missing


def make_client(workers: int, scheduler: str | None = None):
    """``(client, cluster)``: a client of ``scheduler``, or of a new local cluster of
    ``workers`` single-threaded processes (``cluster`` None when connecting)."""
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="30s"), None
    # Dask's default queuing (about one case ahead per worker) is kept on purpose: a worker
    # that dies marks every case queued on it as suspicious (KilledWorker after
    # distributed.scheduler.allowed-failures deaths), so deep per-worker queues would let one
    # crashing case take innocent ones down with it.
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=logging.ERROR,
    )
    return Client(cluster), cluster


def run_campaign(
    campaign: Campaign | str | Path,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    client=None,
    ssd: SystemStructure | str | Path | None = None,
    fmu_dir: str | Path | None = None,
    limit: int | None = None,
    progress: bool | None = None,
    figures: bool = True,
    retry_failed: bool = False,
    on_result: Callable[[dict], None] | None = None,
) -> SweepResult:
    """Run a campaign's missing cases and rebuild its table, summary and figures in ``out``.

    Parameters
    ----------
    workers : int, optional
        Local Dask worker processes (default: the CPU count); 0 runs the cases serially in
        this process (same function, same FMU bundle).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``); its workers need this
        package installed. Overrides ``workers``.
    client : distributed.Client, optional
        An existing client to use (not closed).
    limit : int, optional
        Run at most this many missing cases, then stop (as an interruption would).
    retry_failed : bool
        Rerun the cases whose journal entry has status ``failed``.
    on_result : callable, optional
        Called with each finished row (after it is journaled).
    """
    t_start = _time.perf_counter()
    camp = campaign if isinstance(campaign, Campaign) else load_campaign(campaign)
    out = Path(out)
    (out / "journal").mkdir(parents=True, exist_ok=True)
    with out_lock(out):
        bundle = fmu_bundle(ssd if ssd is not None else camp.structure, fmu_dir)
        cases = camp.cases(bundle["id"])
        atomic_write(
            out / "campaign.json",
            json.dumps(
                jsonable(
                    {
                        "campaign": camp.source,
                        "description": camp.description,
                        "n_cases": len(cases),
                        "fmu_id": bundle["id"],
                        "seed": camp.seed,
                        "samples": camp.samples,
                        "schemes": [v.name for v in camp.variants],
                        "axes": [a.name for a in camp.axes],
                        "success_tol": camp.success_tol,
                        "success_hold": camp.success_hold,
                    }
                ),
                indent=2,
            )
            + "\n",
        )
        journal = read_journal(out)

        def finished(c: Case) -> bool:
            e = journal.get(c.case)
            if e is None or e.get("key") != c.key:
                return False
            st = e["row"].get("status")
            return st == "ok" or (st == "failed" and not retry_failed)

        skipped = [c.case for c in cases if finished(c)]
        todo = [c for c in cases if not finished(c)]
        if limit is not None:
            todo = todo[: max(0, int(limit))]
        ran: list[int] = []
        by_id = {c.case: c for c in cases}

        def record(row: dict) -> None:
            c = by_id[row["case"]]
            worker = row.pop("_worker", None)
            full = {**c.row_inputs(), **row}
            write_entry(out, c.case, c.key, full, worker)
            journal[c.case] = {"key": c.key, "row": full}
            ran.append(c.case)
            if on_result is not None:
                on_result(full)

        bar = (
            _progress_bar(camp, len(cases), len(skipped))
            if todo and (progress if progress is not None else sys.stderr.isatty())
            else None
        )
        specs = [
            {
                "case": c.case,
                "key": c.key,
                "scenario": c.scenario,
                "tol": camp.success_tol,
                "hold": camp.success_hold,
            }
            for c in todo
        ]
        try:
            if todo and workers == 0 and client is None and not scheduler:
                n_fail = 0
                for s in specs:
                    row = run_case(s, bundle)
                    record(row)
                    n_fail += row["status"] != "ok"
                    _tick(bar, n_fail)
            elif todo:
                _run_on_dask(
                    specs, bundle, record, bar, workers or os.cpu_count() or 1, scheduler, client
                )
        finally:
            if bar is not None:
                bar.close()
        missing = [
            c.case
            for c in cases
            if c.case not in journal
            or journal[c.case].get("key") != c.key
            or journal[c.case]["row"].get("status") == "crashed"
        ]
        table = build_table(out, cases, journal)
        figs: list[Path] = []
        write_summary(out, camp, table, missing)
        if figures and len(table):
            try:
                figs = write_figures(out, camp, table)
            except Exception as e:  # the figures are a summary; never lose the table over them
                print(
                    f"iwip-fmu sweep: warning: figures not written: {type(e).__name__}: {e}",
                    file=sys.stderr,
                )
        return SweepResult(table, out, ran, skipped, missing, _time.perf_counter() - t_start, figs)


def _progress_bar(camp: Campaign, total: int, initial: int):
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        unit="case",
        desc=camp.name,
        file=sys.stderr,
        dynamic_ncols=True,
        mininterval=0.5,
    )


def _tick(bar, n_fail: int) -> None:
    if bar is not None:
        bar.update(1)
        bar.set_postfix(failed=n_fail, refresh=False)


def _run_on_dask(
    specs: list[dict], bundle: dict, record, bar, workers: int, scheduler: str | None, client
) -> int:
    from distributed import CancelledError, KilledWorker, as_completed

    own = client is None
    cluster = None
    if own:
        client, cluster = make_client(workers, scheduler)
    n_fail = 0
    futs = []
    try:
        # one future for the whole bundle (a dict passed directly would be scattered per key)
        [bundle_f] = client.scatter([bundle], broadcast=True, hash=False)
        futs = [
            client.submit(
                run_case, s, bundle_f, key=f"iwip-case-{s['case']}-{s['key']}", pure=False
            )
            for s in specs
        ]
        case_of = {f.key: s["case"] for f, s in zip(futs, specs)}
        for fut in as_completed(futs):
            try:
                row = fut.result()
            except KilledWorker as e:  # the case killed its worker(s): a row, rerun on resume
                row = {
                    "case": case_of[fut.key],
                    "status": "crashed",
                    "success": False,
                    "error": f"KilledWorker: the worker running this case died ({e})"[:2000],
                }
            except CancelledError as e:
                raise CampaignError(
                    f"the Dask cluster cancelled the remaining cases ({e}); "
                    "the finished ones are journaled, rerun with the same --out to resume"
                ) from None
            record(row)
            n_fail += row["status"] != "ok"
            fut.release()
            _tick(bar, n_fail)
    finally:
        try:
            client.cancel(futs)
        except Exception:
            pass
        if own:
            for closing in (client, cluster):
                if closing is not None:
                    try:
                        closing.close(timeout=10)
                    except Exception:
                        pass
    return n_fail
