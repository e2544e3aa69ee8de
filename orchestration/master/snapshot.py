"""Saving a running system and continuing from it (issue 23 item 4).

A :class:`SystemSnapshot` is a run of a :class:`~iwip_fmu.orchestration.master.Master` frozen
at the start of macro step ``k`` (before the events of step ``k``): every FMU's serialized
FMU state (``fmi2GetFMUstate`` + ``fmi2SerializeFMUstate``, FMI 3.0 alike), the signal vector
(outputs at ``t_k``, held inputs), the event schedule's position (the step; the bases of the
event-driven inputs) and the rows ``0..k-1`` recorded so far. It is plain data (bytes and
NumPy arrays; picklable) and holds no FMU instance.

* :func:`save_run` runs a scenario from zero and saves snapshots at the given times (the run
  goes on to its end: its result is the run's result, unchanged);
* :func:`resume` continues a snapshot with a scenario that agrees with the saved one before
  step ``k`` (same step, scheme, stop time, start values, columns and the same events before
  ``k``; anything from ``k`` on may differ: pushes, changes). It instantiates (or reuses) the
  instances, deserializes and sets every state (the instances skip initialisation), replays
  the recorder over the saved rows (``results.csv`` gets them in the same chunks, the streamed
  metrics the same sums) and steps ``k..n-1``.

``results.csv`` and ``metrics.json`` of a resumed run are byte-identical to those of the same
scenario run from zero (tests/test_master_snapshot.py). :class:`Branches` does this
automatically for the studies: every run saves a snapshot at its first event, and a later
run whose prefix matches a saved one continues from the latest such snapshot instead of
re-simulating it (:func:`branches_of`: one per master).

The states are restored only into instances just instantiated or reset (a new simulation),
never into a running one, so the ``noSetFMUStatePriorToCurrentPoint = true`` the steppers pass
to ``DoStep`` still holds. Saving needs the rows in memory (``keep_results`` True, or None
resolving to True); continuing works with any recorder.
"""

from __future__ import annotations

import ctypes
import weakref
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from iwip_fmu.errors import IwipError
from iwip_fmu.fmi_names import Call
from iwip_fmu.host.cosim import Instance
from iwip_fmu.model.events import pulse_table

from ..results.csv import RECORDERS
from ..results.result import RunResult
from ..scenario import Scenario
from .events import EventSchedule
from .run import Run, start_values
from .stepping import STEPPERS

__all__ = [
    "SnapshotError",
    "SystemSnapshot",
    "prefix_key",
    "unsavable",
    "save_run",
    "resume",
    "Branches",
    "branches_of",
    "set_branching",
]


class SnapshotError(IwipError):
    """A snapshot cannot be taken, or does not fit the run it is to continue (one line)."""


@dataclass(frozen=True, eq=False)
class SystemSnapshot:
    """A saved system at the start of step ``step`` (see the module docstring)."""

    #: the step ``k`` the continued run starts with (its events not yet applied)
    step: int
    #: ``k * h`` [s]
    time: float
    #: :func:`prefix_key` of the saved run at ``step``
    key: tuple
    #: ``{component: serialized FMU state}``
    states: dict[str, bytes]
    #: the signal vector at the start of step ``k`` (time + every recorded variable)
    signals: np.ndarray
    #: the event schedule's bases of the event-driven inputs
    bases: dict[str, float]
    #: rows ``0..k-1`` of ``results.csv`` (the run's columns)
    rows: np.ndarray

    @property
    def nbytes(self) -> int:
        """Memory held: rows, signals and FMU states."""
        return self.rows.nbytes + self.signals.nbytes + sum(len(b) for b in self.states.values())


def _frozen(x: Any) -> Any:
    if isinstance(x, dict):
        return tuple(sorted((str(k), _frozen(v)) for k, v in x.items()))
    if isinstance(x, (list, tuple)):
        return tuple(_frozen(v) for v in x)
    return (type(x).__name__, repr(x))


def prefix_key(master, sc: Scenario, k: int) -> tuple:
    """What decides a run of ``sc`` on ``master`` before step ``k``: the FMUs (GUIDs), step,
    scheme, stop, columns, start values (:func:`iwip_fmu.orchestration.master.run.start_values`)
    and the pulses starting and changes happening before ``k`` (in scenario order). Two runs
    with equal keys are bit-identical up to the start of step ``k``."""
    h = sc.step
    pulses = tuple(p for p in pulse_table(list(sc.pulses), h) if p[1] < k)
    changes = tuple(
        (round(c.time / h), c.target, _frozen(c.value)) for c in sc.changes if round(c.time / h) < k
    )
    fmus = tuple((c, f.model_description.guid, str(f.path)) for c, f in master.fmus.items())
    return (
        fmus,
        repr(h),
        sc.scheme,
        sc.n_steps,
        tuple(master.columns(sc)),
        _frozen(start_values(master, sc)),
        _frozen(pulses),
        changes,
    )


def unsavable(master) -> str:
    """Why the system of ``master`` cannot be saved ("" if it can): a component whose FMU does
    not declare ``canGetAndSetFMUstate`` and ``canSerializeFMUstate`` (FMI 3.0: ``...FMUState``)."""
    for comp, f in master.fmus.items():
        cs = f.model_description.coSimulation
        if not (cs.canGetAndSetFMUstate and cs.canSerializeFMUstate):
            return (
                f"component {comp!r} ({f.path.name}) does not declare canGetAndSetFMUstate and "
                "canSerializeFMUstate: its state cannot be saved"
            )
    return ""


def _breakpoints(sc: Scenario) -> list[int]:
    """The steps ``0 < k < n`` at which ``sc`` has an event, ascending."""
    h, n = sc.step, sc.n_steps
    ks = {k for p in pulse_table(list(sc.pulses), h) for k in p[1:3]}
    ks |= {round(c.time / h) for c in sc.changes}
    return sorted(k for k in ks if 0 < k < n)


class _SavingSchedule(EventSchedule):
    """The run's schedule with the saving steps as extra breakpoints (saved before the events)."""

    def __init__(self, run: SavingRun, sig, save_at: list[int]):
        sc = run.sc
        super().__init__(sc, sc.step, sc.n_steps, sig, run.col, run.set_parameter)
        self.run, self.save_at = run, set(save_at)

    def iter(self):
        return iter(sorted(set(self.breakpoints) | self.save_at) + [self.n + 1])

    def apply(self, k: int) -> None:
        if k in self.save_at:
            self.run.save(k, self)
        if k in self.actions:
            super().apply(k)


class SavingRun(Run):
    """A :class:`~iwip_fmu.orchestration.master.run.Run` that saves a :class:`SystemSnapshot`
    at each step of ``save_at`` (``0 < k < n``) into ``snapshots``. ``strict`` False: a run
    that does not keep its rows, or whose FMUs cannot save their state (:func:`unsavable`),
    saves nothing instead of raising :class:`SnapshotError`."""

    def __init__(self, *args, save_at=(), strict: bool = True, **kw):
        super().__init__(*args, **kw)
        n = self.sc.n_steps
        bad = [k for k in save_at if not 0 < k < n]
        if bad:
            raise SnapshotError(
                f"{self.sc.name}: a snapshot can be saved at a step 0 < k < {n} only; got {bad[0]}"
            )
        self.save_at, self.strict = sorted(set(save_at)), strict
        why = unsavable(self.m) if self.save_at else ""
        if why and strict:
            raise SnapshotError(f"{self.sc.name}: {why}")
        if why:
            self.save_at = []
        self.snapshots: list[SystemSnapshot] = []

    def set_parameter(self, target: str, value: Any, t: float) -> None:
        """A change of a tunable parameter (the schedule's callback)."""
        self._set_parameter(target, value, t)

    def schedule(self, sig) -> EventSchedule:
        """The scenario's schedule, with the saving steps as breakpoints."""
        if not self.save_at:
            return super().schedule(sig)
        if not self.rec.keep:
            if self.strict:
                raise SnapshotError(
                    f"{self.sc.name}: saving a snapshot needs the run's rows in memory "
                    "(keep_results=True, or no output folder)"
                )
            return super().schedule(sig)
        return _SavingSchedule(self, sig, self.save_at)

    def save(self, k: int, events: EventSchedule) -> None:
        """Save the system at the start of step ``k`` (FMUs stepped to ``t_k``, row ``k`` not
        yet recorded)."""
        t = k * self.sc.step
        states = {}
        for comp in self.m.order:
            inst = self.by_name[comp]
            state = ctypes.c_void_p()
            self._call(inst, Call.GET_STATE, t, inst.get_state, state)
            try:
                blob = self._serialize(inst, state, t)
            finally:
                inst.free_state(state)
            states[comp] = blob
        sig = np.frombuffer(events.sig, dtype=np.float64).copy()
        self.snapshots.append(
            SystemSnapshot(
                step=k,
                time=t,
                key=prefix_key(self.m, self.sc, k),
                states=states,
                signals=sig,
                bases=dict(events.base),
                rows=self.rec.data[:k].copy(),
            )
        )

    def _serialize(self, inst: Instance, state, t: float) -> bytes:
        out: list[bytes] = []

        def call():
            st, blob = inst.serialize_state(state)
            out.append(blob)
            return st

        self._call(inst, Call.SERIALIZE, t, call)
        return out[0]


class ResumedRun(SavingRun):
    """A :class:`SavingRun` continuing ``snapshot`` (checked against the scenario first)."""

    def __init__(self, snapshot: SystemSnapshot, *args, **kw):
        super().__init__(*args, **kw)
        snap = self.snap = snapshot
        if any(k <= snap.step for k in self.save_at):
            raise SnapshotError(
                f"{self.sc.name}: a continued run saves after its start step {snap.step} only"
            )
        key = prefix_key(self.m, self.sc, snap.step)
        if key != snap.key:
            what = ("FMUs", "step", "scheme", "stop time", "columns", "start values", "pulses")
            diff = [w for w, a, b in zip(what + ("changes",), key, snap.key) if a != b]
            raise SnapshotError(
                f"{self.sc.name}: the snapshot at t = {snap.time:g} s does not fit this scenario: "
                f"its {', '.join(diff)} before that time differ"
            )

    def begin(self, sig, stop: float):
        """The saved system in place of the initialisation: FMU states, signals, schedule
        position, recorder (the saved rows replayed through it); returns the first step ``k``."""
        snap, k0 = self.snap, self.snap.step
        t = snap.time
        events = self.schedule(sig)
        for name in events.base:
            events.base[name] = snap.bases.get(name, float(snap.signals[self.col[name]]))
        np.frombuffer(sig, dtype=np.float64)[:] = snap.signals
        for comp in self.m.order:
            inst = self.by_name[comp]
            state = ctypes.c_void_p()
            blob = snap.states[comp]
            self._call(inst, Call.DESERIALIZE, t, inst.deserialize_state, blob, state)
            try:
                self._call(inst, Call.SET_STATE, t, inst.set_state, state)
            finally:
                inst.free_state(state)
            inst.initialized = True
        self._replay(snap.rows, k0)
        bp = events.iter()
        next_bp = next(bp)
        while next_bp < k0:
            next_bp = next(bp)
        return events, bp, next_bp, k0

    def _replay(self, rows: np.ndarray, k0: int) -> None:
        """Rows ``0..k0-1`` through the recorder with the flushes of a run from zero."""
        rec, chunk = self.rec, self.chunk
        pos = 0
        for j in range(chunk, k0, chunk):  # the loop records row j, then flushes at j
            rec.data[pos - rec.base : j + 1 - rec.base] = rows[pos : j + 1]
            pos = j + 1
            rec.flush(j)
        rec.data[pos - rec.base : k0 - rec.base] = rows[pos:k0]


def _prepare(master, sc: Scenario, options: dict) -> tuple:
    stepper = options.pop("stepper", None) or master.stepper
    recorder = options.pop("recorder", None) or master.recorder
    for name, value, allowed in (("stepper", stepper, STEPPERS), ("recorder", recorder, RECORDERS)):
        if value not in allowed:
            raise ValueError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")
    master.check_scenario(sc)
    return stepper, recorder


def _args(master, sc: Scenario, out_dir, options: dict) -> tuple:
    stepper, recorder = _prepare(master, sc, options)
    out = Path(out_dir) if out_dir is not None else None
    return (
        master,
        sc,
        out,
        options.get("progress", False),
        options.get("chunk", 1000),
        options.get("figure", True),
        options.get("pacer"),
        recorder,
        stepper,
        options.get("keep_results"),
    )


_OPTIONS = {"progress", "chunk", "figure", "pacer", "stepper", "recorder", "keep_results"}


def _check_options(options: dict) -> None:
    bad = sorted(set(options) - _OPTIONS)
    if bad:
        raise TypeError(f"unexpected run option {bad[0]!r}; expected one of {sorted(_OPTIONS)}")


def _steps(sc: Scenario, at) -> list[int]:
    return sorted({round(float(t) / sc.step) for t in at})


def save_run(
    master, scenario: Scenario, at, out_dir: str | Path | None = None, **options
) -> tuple[RunResult, list[SystemSnapshot]]:
    """Run ``scenario`` on ``master`` from zero (as
    :meth:`iwip_fmu.orchestration.master.Master.run` with the same ``options``), saving a
    snapshot at each time of ``at`` [s] (on the step grid, ``0 < t < stop_time``); returns
    the result and the snapshots in time order.

    Raises :class:`SnapshotError` when a time is off the run or the rows are not kept in
    memory; the run's own errors as :meth:`iwip_fmu.orchestration.master.Master.run` (the
    snapshots taken before are lost)."""
    _check_options(options)
    run = SavingRun(*_args(master, scenario, out_dir, options), save_at=_steps(scenario, at))
    return run.execute(), run.snapshots


def resume(
    master,
    snapshot: SystemSnapshot,
    scenario: Scenario,
    out_dir: str | Path | None = None,
    *,
    at=(),
    **options,
) -> tuple[RunResult, list[SystemSnapshot]]:
    """Continue ``snapshot`` on ``master`` with ``scenario`` (the whole scenario: it must agree
    with the saved one before the snapshot, see :func:`prefix_key`); saves new snapshots at
    the times ``at`` after it. The result (and ``results.csv``, ``metrics.json``) is that of
    ``scenario`` run from zero.

    Raises :class:`SnapshotError` naming what differs before the snapshot; an FMU refusing
    its state as a :class:`~iwip_fmu.host.loading.CosimError` naming the call."""
    _check_options(options)
    args = _args(master, scenario, out_dir, options)
    run = ResumedRun(snapshot, *args, save_at=_steps(scenario, at))
    return run.execute(), run.snapshots


_DEFAULT = {"enabled": True}


def set_branching(enabled: bool) -> bool:
    """Whether :class:`Branches` created from now on branch (default True); returns the old
    setting. Branching never changes a result; off re-runs every prefix (for measuring)."""
    old = _DEFAULT["enabled"]
    _DEFAULT["enabled"] = bool(enabled)
    return old


class Branches:
    """Runs scenarios on one master, continuing saved snapshots where a prefix was run before.

    :meth:`run` looks for the latest snapshot whose :func:`prefix_key` matches the scenario,
    continues it (else runs from zero), and saves a snapshot at the scenario's first event
    after that point; at most ``limit`` snapshots are kept (least recently used go first).
    ``enabled`` False: every run from zero (:meth:`iwip_fmu.orchestration.master.Master.run`).
    Statistics: ``n_resumed``, ``steps_skipped`` (macro steps not re-simulated).
    """

    def __init__(self, master, limit: int = 8, enabled: bool | None = None):
        self.master, self.limit = master, max(1, int(limit))
        self.enabled = _DEFAULT["enabled"] if enabled is None else bool(enabled)
        self.snapshots: OrderedDict[int, SystemSnapshot] = OrderedDict()
        self.n_resumed = self.steps_skipped = 0

    def find(self, sc: Scenario) -> SystemSnapshot | None:
        """The latest saved snapshot ``sc`` can continue, or None."""
        best = None
        keys: dict[int, tuple] = {}
        for snap in self.snapshots.values():
            if best is not None and snap.step <= best.step:
                continue
            key = keys.get(snap.step)
            if key is None:
                key = keys[snap.step] = prefix_key(self.master, sc, snap.step)
            if key == snap.key:
                best = snap
        return best

    def run(self, sc: Scenario, out_dir: str | Path | None = None, **options) -> RunResult:
        """Run ``sc`` (options as :meth:`iwip_fmu.orchestration.master.Master.run`); the result
        is that of a run from zero."""
        if not self.enabled or options.get("keep_results") is False or unsavable(self.master):
            return self.master.run(sc, out_dir, **options)
        _check_options(options)
        snap = self.find(sc)
        start = snap.step if snap is not None else 0
        save = [k for k in _breakpoints(sc) if k > start][:1]
        args = _args(self.master, sc, out_dir, dict(options))
        if snap is not None:
            self.snapshots.move_to_end(id(snap))
            run: SavingRun = ResumedRun(snap, *args, save_at=save, strict=False)
            self.n_resumed += 1
            self.steps_skipped += snap.step
        else:
            run = SavingRun(*args, save_at=save, strict=False)
        try:
            return run.execute()
        finally:
            for s in run.snapshots:
                self.snapshots[id(s)] = s
            while len(self.snapshots) > self.limit:
                self.snapshots.popitem(last=False)


_BRANCHES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def branches_of(master) -> Branches:
    """The :class:`Branches` of ``master`` (one per master, created on first use)."""
    b = _BRANCHES.get(master)
    if b is None:
        b = _BRANCHES[master] = Branches(master)
    return b
