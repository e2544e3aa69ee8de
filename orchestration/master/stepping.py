"""The step loop of a run: natively (:mod:`iwip_fmu.host.native`) or a generated Python step.

Both do the same per macro step ``k`` (same bits, same error messages): record row ``k``
(``t_k = k * h`` in ``sig[0]``), then per FMU gather its inputs from the signal vector, one
set-reals call, the step, one get-reals call straight into the signal vector and a
finiteness check. Gauss-Seidel interleaves these per FMU in the master's order; Jacobi
gathers every input first, then steps every FMU, then reads every output. Events, flushes,
the progress bar and the pacer are handled between native segments (or per step in Python).

``stepper`` (``Master(stepper=...)``, ``run(stepper=...)``, ``iwip-fmu run --stepper``):

* ``"native"`` -- the compiled loop; :class:`iwip_fmu.host.native.NativeUnavailable` if it is not built;
* ``"python"`` -- the generated Python step;
* ``"auto"`` (default) -- native if available, else Python with one warning naming why.
"""

from __future__ import annotations

import ctypes
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from iwip_fmu.fmi_names import Call
from iwip_fmu.host.cosim import CosimError, Instance
from iwip_fmu.host.native import NativeUnavailable, library, unit_array

__all__ = ["STEPPERS", "resolve_stepper", "python_step", "run_python", "run_native", "fmt_t"]

#: Values of the ``stepper`` option.
STEPPERS = ("auto", "native", "python")

_warned: list[str] = []


def fmt_t(t: float) -> str:
    """A time for messages: ``0`` or ``1.234``."""
    return f"{t:.6g}" if t == 0 else f"{t:.3f}"


def resolve_stepper(stepper: str) -> tuple[str, Any]:
    """``(kind, native library or None)`` for the option value ``stepper``.

    Raises ValueError for an unknown value and :exc:`~iwip_fmu.host.native.NativeUnavailable` (naming why) when
    ``"native"`` is asked for but cannot be used; ``"auto"`` then warns once per process.
    """
    if stepper not in STEPPERS:
        raise ValueError(f"stepper must be one of {', '.join(STEPPERS)}; got {stepper!r}")
    if stepper == "python":
        return "python", None
    try:
        return "native", library()
    except NativeUnavailable as e:
        if stepper == "native":
            raise NativeUnavailable(
                f"stepper 'native' requested, but the native stepper is unavailable: {e}"
            ) from None
        if not _warned:
            _warned.append(str(e))
            warnings.warn(
                f"iwip-fmu: the native stepper is unavailable ({e}); using the Python step "
                "(same results, slower)",
                RuntimeWarning,
                stacklevel=3,
            )
        return "python", None


def python_step(
    units: list[Instance], gauss_seidel: bool, sig, h: float, fail: Callable, check: Callable
):
    """Generate the macro-step function ``step(t)`` for ``units`` in stepping order.

    The per-step work is unrolled into straight-line code over prebuilt ctypes buffers
    (no allocation per step); a failing status calls ``fail(unit, call, t, status)``, a
    NaN/inf output (``s - s != 0`` on the sum of the outputs) ``check(unit, t)``, which
    raise :exc:`~iwip_fmu.host.loading.CosimError`.
    """
    env: dict[str, Any] = {
        "sig": sig,
        "h": h,
        "fail": fail,
        "check": check,
        "SET_REAL": Call.SET_REAL,
        "DO_STEP": Call.DO_STEP,
        "GET_REAL": Call.GET_REAL,
    }
    gather, stepping, reading = [], [], []
    for i, u in enumerate(units):
        env.update(
            {
                f"c{i}": ctypes.c_void_p(u.component),
                f"sr{i}": u.setReal,
                f"ds{i}": u.doStep,
                f"gr{i}": u.getReal,
                f"iv{i}": u.in_vr,
                f"ib{i}": u.in_buf,
                f"ov{i}": u.out_vr,
                f"o{i}": u.out_view,
                f"u{i}": u,
            }
        )
        g = [f"ib{i}[{j}] = sig[{si}]" for j, si in u.gather]
        st = []
        # the call shapes are the adapter's (FMI 3.0: nValues after the values, DoStep's
        # out-arguments and terminate flag: iwip_fmu.host.fmi3.Fmi3Instance)
        values_call, step_outs = u.VALUES_CALL, u.step_outs()
        if u.n_in:
            call = values_call.format(f=f"sr{i}", c=f"c{i}", vr=f"iv{i}", n=u.n_in, buf=f"ib{i}")
            st += [f"st = {call}", f"if st > 1: fail(u{i}, SET_REAL, t, st)"]
        step = u.STEP_CALL.format(f=f"ds{i}", c=f"c{i}", outs=f"so{i}")
        if step_outs is not None:
            outs, term = step_outs
            env.update({f"so{i}": outs, f"te{i}": term})
            st += [
                f"st = {step}",
                f"if st > 1 or te{i}.value: fail(u{i}, DO_STEP, t, st, "
                f"'' if st > 1 else 'the FMU asked to terminate the simulation')",
            ]
        else:
            st += [f"st = {step}", f"if st > 1: fail(u{i}, DO_STEP, t, st)"]
        rd = []
        if u.n_out:
            call = values_call.format(f=f"gr{i}", c=f"c{i}", vr=f"ov{i}", n=u.n_out, buf=f"o{i}")
            rd += [
                f"st = {call}",
                f"if st > 1: fail(u{i}, GET_REAL, t, st)",
                "s = " + " + ".join(f"o{i}[{j}]" for j in range(u.n_out)),
                f"if s - s != 0.0: check(u{i}, t)",
            ]
        gather.append(g)
        stepping.append(st)
        reading.append(rd)
    body: list[str] = []
    if gauss_seidel:
        for g, st, rd in zip(gather, stepping, reading):
            body += g + st + rd
    else:
        for part in (gather, stepping, reading):
            for lines in part:
                body += lines
    names = ", ".join(env)
    src = (
        f"def _make({names}):\n    def step(t):\n"
        + "".join(f"        {ln}\n" for ln in body or ["pass"])
        + "    return step\n"
    )
    ns: dict[str, Any] = {}
    exec(compile(src, "<iwip-master-step>", "exec"), ns)
    return ns["_make"](**env)


class LoopState:
    """What a loop needs from its run and leaves behind (``nrec``: rows recorded).

    ``data`` is the run's row buffer (:class:`iwip_fmu.orchestration.results.recorder.Recorder`):
    row ``k`` goes to ``data[k - base]``; ``flush(k)`` takes the rows before ``k`` and returns
    the new ``base``. A loop runs steps ``start..n-1`` (``start`` > 0: a run continued from a
    saved system, :mod:`iwip_fmu.orchestration.master.snapshot`; rows before ``start`` are
    already recorded)."""

    __slots__ = (
        "order",
        "gs",
        "sig",
        "data",
        "h",
        "n",
        "chunk",
        "apply_events",
        "flush",
        "bar",
        "wait",
        "fail",
        "check",
        "names",
        "nrec",
        "base",
        "start",
    )

    def __init__(self, **kw):
        self.nrec = self.base = self.start = 0
        for k, v in kw.items():
            setattr(self, k, v)
        self.nrec = self.start

    def first_flush(self) -> int:
        """The first flush point of the loop: the first multiple of ``chunk`` > 0 and >= ``start``."""
        return self.chunk * max(1, -(-self.start // self.chunk))


def run_python(s: LoopState, bp, next_bp: int) -> int:
    """Steps ``start..n-1`` with the generated step; returns the next breakpoint. ``s.nrec`` =
    rows recorded (also when a step raises: row ``k`` of the failing step is recorded)."""
    order, sig, data, h, n, chunk = s.order, s.sig, s.data, s.h, s.n, s.chunk
    apply_events, flush, bar, wait = s.apply_events, s.flush, s.bar, s.wait
    sig_np = np.frombuffer(sig, dtype=np.float64)
    step = python_step(order, s.gs, sig, h, s.fail, s.check)
    next_flush = s.first_flush()
    nrec = s.start
    base = s.base
    try:
        for k in range(s.start, n):
            if wait is not None:
                wait(k)
            if k == next_bp:
                apply_events(k)
                next_bp = next(bp)
            t = k * h
            sig[0] = t
            data[k - base] = sig_np
            nrec = k + 1
            if k == next_flush:
                base = flush(k)
                next_flush += chunk
                if bar is not None:
                    bar.update(chunk)
            try:
                step(t)
            except CosimError:
                raise
            except Exception as e:  # e.g. ctypes refusing an argument: name the step
                raise CosimError(
                    f"{s.names}: step at t = {fmt_t(t)} s failed: {type(e).__name__}: {e}"
                ) from e
    finally:
        s.nrec, s.base = nrec, base
    return next_bp


def run_native(s: LoopState, lib, bp, next_bp: int) -> int:
    """Steps ``start..n-1`` in ``iwip_run``, in segments between the event breakpoints and the
    flush points (events and flushes in Python, as in :func:`run_python`); with a pacer
    (``s.wait``) one step at a time, ``wait(k)`` first. Returns the next breakpoint; a
    failing step raises as the generated step does (``s.nrec`` = rows recorded). The GIL is
    held during a segment (up to ``chunk`` steps): other Python threads wait that long."""
    order, sig, data, h, n, chunk = s.order, s.sig, s.data, s.h, s.n, s.chunk
    apply_events, flush, bar, wait = s.apply_events, s.flush, s.bar, s.wait
    units, keep = unit_array(order)
    fail = (ctypes.c_int * 3)()
    sig_p, data0, ncol = ctypes.addressof(sig), data.ctypes.data, data.shape[1]
    gs = 1 if s.gs else 0
    next_flush = s.first_flush()
    k = s.nrec = s.start
    base = s.base
    data_p = (data0 - 8 * ncol * base) % (1 << 64)  # row k at data[k - base]
    while k < n:
        if wait is not None:
            wait(k)
        if k == next_bp:
            apply_events(k)
            next_bp = next(bp)
        if k == next_flush:
            base = s.base = flush(k)
            data_p = (data0 - 8 * ncol * base) % (1 << 64)  # C: data + k * ncol, wrapping
            next_flush += chunk
            if bar is not None:
                bar.update(chunk)
        stop = min(n, next_bp, next_flush) if wait is None else k + 1
        r = lib.iwip_run(units, len(order), gs, sig_p, ncol, data_p, k, stop, h, fail)
        if r != stop:  # step r failed: row r is recorded
            s.nrec = r + 1
            t = r * h
            inst = order[fail[0]]
            if fail[1] == 3:
                s.check(inst, t)
                raise CosimError(
                    f"{inst.name}: {inst.name_of(Call.DO_STEP)} at t = {fmt_t(t)} s returned a non-finite output"
                )
            if fail[1] == 4:
                s.fail(inst, Call.DO_STEP, t, fail[2], "the FMU asked to terminate the simulation")
            s.fail(inst, (Call.SET_REAL, Call.DO_STEP, Call.GET_REAL)[fail[1]], t, fail[2])
        k = stop
        s.nrec = k
    del keep
    return next_bp
