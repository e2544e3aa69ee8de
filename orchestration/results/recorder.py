"""The rows of a run, recorded in memory independent of the run's length.

A :class:`Recorder` hands the step loops a row buffer and takes its rows back at each flush:
they go to ``results.csv`` (:class:`iwip_fmu.orchestration.results.csv.CsvSink`), into the
run's metrics (:class:`StreamMetrics`) and into a bounded trace for the figure. Two modes:

* ``keep=True`` -- the buffer holds every row of the run (``n + 1``), as
  :attr:`iwip_fmu.orchestration.results.result.RunResult.results` needs;
* ``keep=False`` -- a window of ``chunk + 1`` rows, rebased at each flush (:meth:`Recorder.flush`
  returns the new base: the loops write row ``k`` at ``k - base``); the metrics are
  accumulated flush by flush and the figure gets every ``stride``-th row (at most
  :data:`TRACE_ROWS`), so memory does not grow with the run.

:func:`check_output_folder` and :func:`check_memory` turn an impossible request (a folder
that cannot be written, in-memory results larger than the memory) into one-line errors
before the first step.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np

from iwip_fmu.errors import IwipError

from ..metrics import T0_SLACK, UPRIGHT_TOL
from .csv import CsvSink

__all__ = [
    "OutputError",
    "Recorder",
    "StreamMetrics",
    "TRACE_ROWS",
    "available_memory",
    "check_memory",
    "check_output_folder",
    "results_bytes",
]

#: Most rows of the trace kept for the figure of a streamed run.
TRACE_ROWS = 50_000


class OutputError(IwipError):
    """The run's output cannot be written or kept (named before the first step)."""


def check_output_folder(out: Path) -> None:
    """Create ``out`` and check a file can be created in it; :exc:`OutputError` otherwise."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as e:
        why = e.strerror or str(e)
        raise OutputError(f"output folder {out}: cannot be created or written: {why}") from None


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (``MemAvailable``), None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover
        return None


def results_bytes(n_rows: int, n_cols: int) -> int:
    """Memory of in-memory results: the row buffer and the per-column copies of ``RunResult``."""
    return 2 * 8 * n_rows * n_cols


def _gib(b: float) -> str:
    return f"{b / 2**30:.3g} GiB"


def check_memory(n_rows: int, n_cols: int, what: str) -> None:
    """:exc:`OutputError` if ``n_rows`` x ``n_cols`` in-memory results cannot fit."""
    need, have = results_bytes(n_rows, n_cols), available_memory()
    if have is not None and need > have:
        raise OutputError(
            f"{what}: {n_rows} rows x {n_cols} columns of in-memory results need {_gib(need)}, "
            f"{_gib(have)} available; write them to an output folder instead "
            "(keep_results=False streams them to results.csv)"
        )


def _pick(columns: list[str], names: tuple[str, ...]) -> int | None:
    for n in names:
        if n in columns:
            return columns.index(n)
    return None


class StreamMetrics:
    """:func:`iwip_fmu.orchestration.metrics.compute_metrics` accumulated over chunks of rows.

    The same keys and definitions; maxima, peaks, settling and final values are exact, the
    sums (``ise_theta1``, ``tau_rms``, ``tau_total_variation``, ``dtau_std``) are accumulated
    chunk by chunk (equal to the one-pass NumPy values to rounding).
    """

    def __init__(self, columns: list[str], event_times=(), tol: float = UPRIGHT_TOL):
        self.i_t = _pick(columns, ("time",))
        self.i_th = _pick(columns, ("plant.theta1", "theta1"))
        self.i_tau = _pick(columns, ("controller.tau", "tau", "plant.tau"))
        self.i_w = _pick(columns, ("plant.dtheta2", "dtheta2"))
        self.ev = sorted(float(e) for e in event_times)
        self.tol = tol
        self.n = 0
        self.peaks: list[list] = [[None, None] for _ in self.ev]  # [peak, at] per event
        self.t_ref: float | None = self.ev[-1] if self.ev else None
        self.seen_ref = False
        self.settled_at: float | None = None
        self.ise = 0.0
        self.peak_th = -math.inf
        self.last: np.ndarray | None = None  # the previous row (for differences)
        self.tau_sq = self.tau_tv = self.tau_peak = 0.0
        self.d_n, self.d_mean, self.d_m2 = 0, 0.0, 0.0
        self.w_peak = 0.0

    @staticmethod
    def _max(a: float, b: float) -> float:
        return math.nan if math.isnan(a) or math.isnan(b) else max(a, b)

    def add(self, rows: np.ndarray) -> None:
        """Take rows (the run's columns) in order."""
        if rows.shape[0] == 0 or self.i_t is None or self.i_th is None:
            self.n += rows.shape[0]
            return
        t, th = rows[:, self.i_t], rows[:, self.i_th]
        a = np.abs(th)
        if self.t_ref is None:
            self.t_ref = float(t[0])
        for i, te in enumerate(self.ev):
            t1 = self.ev[i + 1] if i + 1 < len(self.ev) else np.inf
            sel = (t >= te - 1e-12) & (t < t1 - 1e-12)
            if sel.any():
                j = np.flatnonzero(sel)[np.argmax(a[sel])]
                best = self.peaks[i][0]
                if best is None or (not math.isnan(best) and (math.isnan(a[j]) or a[j] > best)):
                    self.peaks[i] = [float(a[j]), float(t[j])]
        idx = np.flatnonzero(t >= self.t_ref - T0_SLACK)
        if idx.size:
            self.seen_ref = True
            out = np.flatnonzero(~(a[idx] < self.tol))
            if out.size:
                k = idx[out[-1]] + 1
                self.settled_at = float(t[k]) if k < len(t) else None
            elif self.settled_at is None:
                self.settled_at = float(t[idx[0]])
        prev = self.last
        tt = t if prev is None else np.concatenate(([prev[self.i_t]], t))
        yy = th if prev is None else np.concatenate(([prev[self.i_th]], th))
        if tt.size > 1:
            self.ise += float(np.sum(0.5 * (yy[1:] ** 2 + yy[:-1] ** 2) * np.diff(tt)))
        self.peak_th = self._max(self.peak_th, float(a.max()))
        if self.i_tau is not None:
            tau = rows[:, self.i_tau]
            self.tau_sq += float(np.sum(tau * tau))
            self.tau_peak = self._max(self.tau_peak, float(np.abs(tau).max()))
            full = tau if prev is None else np.concatenate(([prev[self.i_tau]], tau))
            d = np.diff(full)
            if d.size:
                self.tau_tv += float(np.abs(d).sum())
                m, n = float(d.mean()), d.size  # Chan et al.: combine (count, mean, M2)
                m2 = float(np.sum((d - m) ** 2))
                tot = self.d_n + n
                delta = m - self.d_mean
                self.d_m2 += m2 + delta * delta * self.d_n * n / tot
                self.d_mean += delta * n / tot
                self.d_n = tot
        if self.i_w is not None:
            self.w_peak = self._max(self.w_peak, float(np.abs(rows[:, self.i_w]).max()))
        self.n += rows.shape[0]
        self.last = rows[-1].copy()

    def result(self) -> dict:
        """The metrics of the rows taken (keys of ``compute_metrics``)."""
        if self.i_t is None or self.i_th is None or self.last is None:
            raise KeyError("compute_metrics needs 'time' and 'plant.theta1' (or 'theta1') columns")
        last = self.last
        a_end = abs(float(last[self.i_th]))
        out: dict = {"t_end": float(last[self.i_t]), "n_samples": int(self.n)}
        out["peak_abs_theta1_after_event"] = [
            {"time": te, "peak_abs_theta1": p, "at": at} for te, (p, at) in zip(self.ev, self.peaks)
        ]
        settled = self.settled_at if self.seen_ref and a_end < self.tol else None
        out["settling_time"] = None if settled is None else settled - self.t_ref
        out["settled_at"] = settled
        out["settling_reference_time"] = self.t_ref
        out["ise_theta1"] = self.ise if self.n > 1 else 0.0
        out["peak_abs_theta1"] = self.peak_th
        out["final_abs_theta1"] = a_end
        out["upright"] = bool(a_end < self.tol)
        if self.i_tau is not None:
            out["tau_rms"] = math.sqrt(self.tau_sq / self.n)
            out["tau_peak_abs"] = self.tau_peak
            out["tau_total_variation"] = self.tau_tv
            out["dtau_std"] = math.sqrt(self.d_m2 / self.d_n) if self.d_n else 0.0
        if self.i_w is not None:
            out["final_dtheta2"] = float(last[self.i_w])
            out["peak_abs_dtheta2"] = self.w_peak
        return out


class Recorder:
    """The row buffer of a run of ``n`` steps over ``columns`` (see the module docstring)."""

    def __init__(
        self,
        columns: list[str],
        n: int,
        chunk: int,
        keep: bool,
        csv: CsvSink | None = None,
        event_times=(),
        trace: bool = True,
    ):
        self.columns, self.keep, self.csv = columns, keep, csv
        self.data = np.empty((n + 1 if keep else min(n, chunk) + 1, len(columns)))
        self.base = 0  # the run's row at data[0]
        self.written = 0  # rows [0, written) flushed
        self.metrics = None if keep else StreamMetrics(columns, event_times)
        self.stride = 1 if keep else max(1, math.ceil((n + 1) / TRACE_ROWS))
        self.trace = trace and not keep  # the figure's rows of a streamed run
        self._trace: list[np.ndarray] = []

    def flush(self, upto: int) -> int:
        """Take rows ``[written, upto)``; returns the base of the buffer from now on."""
        a, b, base = self.written, upto, self.base
        if b <= a:
            return base
        if self.csv is not None:
            self.csv.write(self.data, a - base, b - base)
        self.written = b
        if self.keep:
            return base
        rows = self.data[a - base : b - base]
        self.metrics.add(rows)
        if self.trace:
            self._trace.append(rows[(-a) % self.stride :: self.stride].copy())
        if b - base < self.data.shape[0]:  # row b (if already recorded) to the front
            self.data[0] = self.data[b - base]
        self.base = b
        return b

    def close(self) -> None:
        """Every flushed row on disk (raises OSError if the writer failed)."""
        if self.csv is not None:
            self.csv.close(self.data, self.written - self.base if not self.keep else self.written)

    def results(self) -> dict[str, np.ndarray]:
        """``{column: values}`` of the rows flushed: all (``keep``) or the figure's trace (every
        ``stride``-th row; empty without ``trace``)."""
        if self.keep:
            return {c: self.data[: self.written, i].copy() for i, c in enumerate(self.columns)}
        rows = np.concatenate(self._trace) if self._trace else np.empty((0, len(self.columns)))
        return {c: rows[:, i] for i, c in enumerate(self.columns)}
