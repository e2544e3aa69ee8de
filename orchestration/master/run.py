"""One run of a scenario on a master's FMUs: instances, start values, initialisation, the
step loop (:mod:`~iwip_fmu.orchestration.master.stepping`), events
(:mod:`~iwip_fmu.orchestration.master.events`), recording (:mod:`~iwip_fmu.orchestration.results`),
teardown.

Row ``k`` of ``results.csv`` holds the outputs at ``t_k`` and the inputs applied over
``[t_k, t_k+1)`` (as in the reference); rows are flushed every ``chunk`` steps, so a failed
or interrupted run leaves everything before the failing step on disk (and the row of the
failing step, whose inputs caused it).

Memory: with ``keep_results=False`` the rows stream to ``results.csv`` through a window of
``chunk + 1`` rows and the metrics are accumulated as they go
(:class:`iwip_fmu.orchestration.results.recorder.Recorder`), so a run of any length runs in
constant memory; ``True`` keeps every row for :attr:`iwip_fmu.orchestration.results.result.RunResult.results`; ``None`` keeps them
when they fit in a quarter of the available memory. The output folder is created and
checked, and in-memory results are checked against the available memory, before the first
FMI call (:class:`iwip_fmu.orchestration.results.recorder.OutputError`).
"""

from __future__ import annotations

import ctypes
import math
import sys
import time as _time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from iwip_fmu.fmi_names import Call, setter_call
from iwip_fmu.host.cosim import (
    FATAL,
    OK,
    WARNING,
    CosimError,
    Instance,
    free_instance,
    instantiate,
    reset_instance,
    terminate_instance,
)

from ..figure import plot_results
from ..results.csv import CsvSink
from ..results.recorder import (
    Recorder,
    available_memory,
    check_memory,
    check_output_folder,
    results_bytes,
)
from ..results.result import RunResult, run_metrics, write_metrics
from ..scenario import Scenario
from .events import EventSchedule
from .stepping import LoopState, fmt_t, resolve_stepper, run_native, run_python

__all__ = ["start_values", "Run"]


def start_values(master, sc: Scenario) -> dict[str, dict[str, Any]]:
    """``{component: {variable: value}}`` set before initialisation in a run of ``sc`` on ``master``.

    The master's own (``h`` = the communication step for every component that has that
    parameter, the observer's ``tau_lag`` = 0 for Gauss-Seidel, 1 for Jacobi) under the
    scenario's ``start_values``.
    """
    vals: dict[str, dict[str, Any]] = {}
    for comp, f in master.fmus.items():
        d: dict[str, Any] = {}
        v = f.variables
        if "h" in v and v["h"].causality == "parameter":
            d["h"] = sc.step
        if "tau_lag" in v and v["tau_lag"].causality == "parameter":
            d["tau_lag"] = 0 if sc.scheme == "gauss-seidel" else 1
        d.update(sc.start_values.get(comp, {}))
        vals[comp] = d
    return vals


def _start(f, name: str) -> float:
    st = f.variables[name].start
    return float(st) if st not in (None, "") else 0.0


class Run:
    """One run of ``sc`` on ``master`` (a :class:`iwip_fmu.orchestration.master.Master`);
    :meth:`Run.execute` does it and returns the :class:`~iwip_fmu.orchestration.results.result.RunResult`.

    ``recorder``: ``"auto"``, ``"inline"``, ``"process"`` or ``"none"`` (see
    :mod:`iwip_fmu.orchestration.results.csv`); ``stepper``: see :mod:`~iwip_fmu.orchestration.master.stepping`;
    ``keep_results``: see the module docstring.
    """

    def __init__(
        self,
        master,
        sc: Scenario,
        out: Path | None,
        progress,
        chunk: int,
        figure: bool,
        pacer=None,
        recorder: str = "auto",
        stepper: str = "auto",
        keep_results: bool | None = None,
    ):
        self.m, self.sc, self.out, self.chunk, self.figure = (
            master,
            sc,
            out,
            max(1, int(chunk)),
            figure,
        )
        self.pacer, self.progress, self.recorder = pacer, progress, recorder
        self.stepper, self.native = resolve_stepper(stepper)
        self.instances: list[Instance] = []
        self.columns = master.columns(sc)
        self.col = {c: i for i, c in enumerate(self.columns)}
        self.csv: CsvSink | None = None
        self.keep_results = keep_results
        self.rec: Recorder | None = None
        self.by_name: dict[str, Instance] = {}

    # ---- FMI helpers
    def _instantiate(self, comp: str) -> Instance:
        """An idle instance from the master's pool after a reset, else a new one."""
        inst = self.m.pool.pop(comp, None)
        if inst is not None:
            if reset_instance(inst):
                self.instances.append(inst)
                return inst
            free_instance(inst)
        inst = instantiate(self.m.fmus[comp], comp)
        self.instances.append(inst)
        return inst

    def fail(
        self, inst: Instance, call: Call, t: float, status: int | None = None, detail: str = ""
    ) -> None:
        """Mark ``inst`` failed and raise :exc:`~iwip_fmu.host.loading.CosimError` naming it, ``call`` (by its name
        in ``inst``'s FMI version) and ``t``."""
        inst.failed = True
        if status == FATAL:
            inst.fatal = True
        st = (
            f" (status {inst.status_name(status)})"
            if status is not None and 0 <= status < 6
            else ""
        )
        msg = detail or inst.last_log() or "no log message"
        raise CosimError(f"{inst.name}: {inst.name_of(call)} failed at t = {fmt_t(t)} s: {msg}{st}")

    def check_finite(self, inst: Instance, t: float, after: Call = Call.DO_STEP) -> None:
        """Raise :exc:`~iwip_fmu.host.loading.CosimError` listing ``inst``'s non-finite outputs, if any."""
        bad = [
            f"{nm} = {inst.out_view[j]!r}"
            for j, nm in enumerate(inst.out_names)
            if not math.isfinite(inst.out_view[j])
        ]
        if bad:
            raise CosimError(
                f"{inst.name}: {inst.name_of(after)} at t = {fmt_t(t)} s returned a non-finite output: {', '.join(bad)}"
            )

    def _call(self, inst: Instance, call: Call, t: float, method, *args) -> None:
        """``method(*args)`` (an FMI call of ``inst``); a failing status raises via :meth:`Run.fail`."""
        try:
            st = method(*args)
        except Exception as e:  # ctypes or the FMU raised
            st, detail = None, f"{type(e).__name__}: {e}"
        if st is None:
            self.fail(inst, call, t, detail=detail)
        if st not in (OK, WARNING):
            self.fail(inst, call, t, st)

    def _set_value(self, inst: Instance, var: str, value: Any, t: float) -> None:
        call = setter_call(inst.fmu.variables[var].type)
        self._call(inst, call, t, inst.set_value, var, value)

    def _set_parameter(self, target: str, value: Any, t: float) -> None:
        comp, _, var = target.partition(".")
        self._set_value(self.by_name[comp], var, value, t)

    # ---- output files
    def _plan(self) -> Recorder:
        """The recorder of this run, after checking what it needs (before any FMI call)."""
        sc, n, ncol = self.sc, self.sc.n_steps, len(self.columns)
        keep = self.keep_results
        if keep is None:
            have = available_memory()
            keep = self.out is None or have is None or results_bytes(n + 1, ncol) <= have // 4
        if keep:
            check_memory(
                n + 1, ncol, f"{sc.name}: stop_time {n * sc.step:g} s at step {sc.step:g} s"
            )
        if self.out is not None:
            check_output_folder(self.out)
        ws = getattr(self.pacer, "wall_step", None) if self.pacer is not None else None
        if ws:  # flush in pieces that fit into a step's slack (~8 us a row)
            self.chunk = max(1, min(self.chunk, int(0.4 * ws / 8e-6)))
        trace = self.figure and self.out is not None
        return Recorder(self.columns, n, self.chunk, keep, None, sc.event_times, trace)

    def _open_csv(self) -> None:
        if self.out is None:
            return
        for name in ("results.csv", "metrics.json", "figure.png"):
            try:
                (self.out / name).unlink()
            except FileNotFoundError:
                pass
        if self.recorder != "none":
            self.csv = self.rec.csv = CsvSink(
                self.out / "results.csv", self.columns, self.recorder, rewind=self.rec.keep
            )

    def _prepare(self, comp: str, sig, starts: dict[str, dict[str, Any]]) -> Instance:
        """Instantiate ``comp``, prebuild its I/O buffers over ``sig``, set its start values."""
        m, sc, col = self.m, self.sc, self.col
        inst = self._instantiate(comp)
        self.by_name[comp] = inst
        f = inst.fmu
        outs, ins_free = m.layout(comp, sc)
        inputs = [
            x
            for x, v in f.variables.items()
            if v.causality == "input"
            and v.type == "Real"
            and (f"{comp}.{x}" in m.sources or f"{comp}.{x}" in col)
        ]
        inst.n_in = len(inputs)
        inst.in_vr = (ctypes.c_uint * max(1, len(inputs)))(
            *[f.variables[x].valueReference for x in inputs]
        )
        inst.in_buf = (ctypes.c_double * max(1, len(inputs)))()
        inst.gather = tuple(
            enumerate(col[m.sources.get(f"{comp}.{x}", f"{comp}.{x}")] for x in inputs)
        )
        inst.out_names = [o.partition(".")[2] for o in outs]
        inst.n_out = len(outs)
        inst.out_offset = col[outs[0]] if outs else 0
        inst.out_vr = (ctypes.c_uint * max(1, len(outs)))(
            *[f.variables[x].valueReference for x in inst.out_names]
        )
        inst.out_view = (
            (ctypes.c_double * len(outs)).from_buffer(sig, 8 * inst.out_offset)
            if outs
            else (ctypes.c_double * 1)()
        )
        # start values of recorded signals, then of event-driven inputs
        for o in outs:
            sig[col[o]] = _start(f, o.partition(".")[2])
        for i_ in ins_free:
            sig[col[i_]] = _start(f, i_.partition(".")[2])
        for var, val in starts.get(comp, {}).items():
            self._set_value(inst, var, val, 0.0)
        return inst

    def _initialize(self, sig, stop: float) -> None:
        """Set up the experiment .. exit initialisation mode in Gauss-Seidel order, each FMU on
        the outputs of the FMUs initialised before it."""
        for comp in self.m.order:
            inst = self.by_name[comp]
            self._call(inst, Call.SETUP, 0.0, inst.setup, 0.0, stop)
            self._call(inst, Call.ENTER_INIT, 0.0, inst.enter_init)
            inst.initialized = True
            for j, si in inst.gather:
                inst.in_buf[j] = sig[si]
            if inst.n_in:
                self._call(
                    inst, Call.SET_REAL, 0.0, inst.set_reals, inst.in_vr, inst.n_in, inst.in_buf
                )
            self._call(inst, Call.EXIT_INIT, 0.0, inst.exit_init)
            if inst.n_out:
                self._call(
                    inst, Call.GET_REAL, 0.0, inst.get_reals, inst.out_vr, inst.n_out, inst.out_view
                )
                self.check_finite(inst, 0.0, Call.EXIT_INIT)

    def schedule(self, sig) -> EventSchedule:
        """The run's event schedule over the signal vector ``sig``."""
        sc = self.sc
        return EventSchedule(sc, sc.step, sc.n_steps, sig, self.col, self._set_parameter)

    def begin(self, sig, stop: float) -> tuple[EventSchedule, Iterator[int], int, int]:
        """Before the loop: ``(schedule, breakpoint iterator, next breakpoint, first step)``,
        the events at step 0 applied and every FMU initialised (``_initialize``). A run
        continued from a saved system overrides this
        (:class:`iwip_fmu.orchestration.master.snapshot.ResumedRun`)."""
        events = self.schedule(sig)
        bp = events.iter()
        next_bp = next(bp)
        if next_bp == 0:
            events.apply(0)
            next_bp = next(bp)
        self._initialize(sig, stop)
        return events, bp, next_bp, 0

    # ---- the run
    def execute(self) -> RunResult:
        """Run; write the files; return the result or raise the run's error after writing them."""
        m, sc = self.m, self.sc
        h, n = sc.step, sc.n_steps
        stop = n * h
        ncol = len(self.columns)
        rec = self.rec = self._plan()
        sig = (ctypes.c_double * ncol)()  # the signal vector: time + every recorded variable
        sig_np = np.frombuffer(sig, dtype=np.float64)
        starts = start_values(m, sc)
        t_loop = c_loop = 0.0
        error: BaseException | None = None
        bar = None
        loop: LoopState | None = None
        nrec = 0
        try:
            self._open_csv()
            for comp in m.system.components:
                self._prepare(comp, sig, starts)
            events, bp, next_bp, k0 = self.begin(sig, stop)
            show = self.progress if self.progress is not None else n >= 10_000
            if show and sys.stderr.isatty():
                from tqdm import tqdm

                bar = tqdm(
                    total=n,
                    unit="step",
                    desc=sc.name,
                    file=sys.stderr,
                    leave=False,
                    mininterval=0.5,
                )
            loop = LoopState(
                order=[self.by_name[c] for c in m.order],
                gs=sc.scheme == "gauss-seidel",
                sig=sig,
                data=rec.data,
                h=h,
                n=n,
                chunk=self.chunk,
                apply_events=events.apply,
                flush=rec.flush,
                bar=bar,
                wait=self.pacer.wait if self.pacer is not None else None,
                fail=self.fail,
                check=self.check_finite,
                names=", ".join(m.order),
                start=k0,
                base=rec.base,
            )
            t0 = _time.perf_counter()
            c0 = _time.process_time()
            if self.native is not None:
                next_bp = run_native(loop, self.native, bp, next_bp)
            else:
                next_bp = run_python(loop, bp, next_bp)
            if n == next_bp:
                events.apply(n)
            sig[0] = n * h
            rec.data[n - rec.base] = sig_np
            nrec = n + 1
            t_loop = _time.perf_counter() - t0
            c_loop = _time.process_time() - c0
            rec.flush(n + 1)
        except BaseException as e:  # write what we have, then re-raise after teardown
            error = e
            if not isinstance(
                e, CosimError
            ):  # interrupted mid-call (Ctrl-C...): do not reuse the instances
                for inst in self.instances:
                    inst.failed = True
            # every recorded row is complete: row k holds the values at t_k, before the failing step
            nrec = max(nrec, loop.nrec if loop is not None else 0)
            try:
                rec.flush(nrec)
            except Exception:
                pass
        finally:
            if bar is not None:
                bar.close()
            self._teardown()
            if self.csv is not None:
                try:
                    rec.close()
                except OSError as e:
                    if error is None:
                        error = e
        return self._finish(error, t_loop, c_loop)

    def _finish(self, error: BaseException | None, t_loop: float, c_loop: float) -> RunResult:
        sc, rec = self.sc, self.rec
        results = rec.results()
        recorder = self.csv.mode if self.csv is not None else "none"
        pacing = self.pacer.stats().as_dict() if self.pacer is not None else None
        summary = None
        if rec.metrics is not None and rec.written > 1:
            try:
                summary = rec.metrics.result()
            except Exception as e:  # pragma: no cover - metrics must never hide the run's result
                summary = {"error": f"metrics failed: {e}"}
        metrics = run_metrics(sc, results, error, pacing, recorder, self.stepper, summary)
        if self.out is not None:
            write_metrics(self.out, metrics)
            if self.figure and rec.written > 1:
                try:
                    plot_results(results, self.out / "figure.png", title=sc.description or sc.name)
                except Exception:  # the figure is a convenience; never mask the run's outcome
                    if error is None:
                        raise
        if error is not None:
            raise error
        return RunResult(
            results if rec.keep else None,
            metrics,
            self.out,
            t_loop,
            sc.n_steps,
            sc,
            c_loop,
            pacing,
            recorder,
            self.stepper,
        )

    def _teardown(self) -> None:
        """Terminate every instance; healthy ones go back to the master's pool (reused after
        a reset by the next run), failed ones are freed."""
        for inst in reversed(self.instances):
            if inst.failed or inst.fatal or not self.m.reuse_instances:
                free_instance(inst)
                continue
            if terminate_instance(inst) and inst.name not in self.m.pool:
                self.m.pool[inst.name] = inst
            else:
                free_instance(inst)
        self.instances.clear()
