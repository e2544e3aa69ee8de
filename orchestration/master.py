"""The co-simulation master: fmpy's low-level FMI 2.0 API wired by the SSP file.

Sampling semantics are those of :mod:`iwip_fmu.reference` (the two agree to rounding):

* **initialisation**, per FMU in Gauss-Seidel order: ``fmi2SetupExperiment``,
  ``fmi2EnterInitializationMode``, its inputs from the upstream outputs already
  initialised (others at their start values), ``fmi2ExitInitializationMode``, read its
  outputs. For the IWIP loop: the plant gives ``y0``, the observer resets with ``y0``
  (``d_hat = 0``), the controller computes ``tau0`` from ``y0`` and ``d_hat = 0``;
* **gauss-seidel**: per step the FMUs step in the order derived from the declared output
  dependencies (a topological sort of the direct-feedthrough graph: plant -> observer ->
  controller), each on the newest outputs of the FMUs before it;
* **jacobi**: every FMU steps on the outputs at ``t_k`` (all inputs gathered first);
* time is ``k * h`` from an integer step counter; events (pulses, changes) are mapped to
  steps once and applied before step ``k``'s inputs are set.

The observer's ``tau_lag`` is set from the scheme (0 Gauss-Seidel, 1 Jacobi) and the
controller's sample time ``h`` to the communication step, unless the scenario sets them.

Speed: the step loop runs natively (:data:`_CSTEP_SOURCE`, compiled once with the system C
compiler and loaded with ``ctypes.PyDLL``: the GIL stays held across the FMI calls, so the
pythonfmu FMUs' ``PyGILState_Ensure`` is cheap) in segments between event breakpoints and
flushes; ``IWIP_MASTER_NATIVE=0`` or no C compiler -> the generated Python step (same bits).
A ``pacer`` (:class:`iwip_fmu.orchestration.pacing.Pacer`) makes it wait for each step's absolute
deadline; its lateness statistics go into ``metrics.json`` (``"pacing"``).

Results: row ``k`` of ``results.csv`` holds the outputs at ``t_k`` and the inputs applied
over ``[t_k, t_k+1)`` (as in the reference); rows are flushed every ``chunk`` steps, so a
failed or interrupted run leaves everything before the failing step on disk.

Teardown: ``fmi2Terminate`` per instance after a run; healthy instances stay in the
master's pool and the next run reuses them after ``fmi2Reset`` (pythonfmu 0.7.0 compiles
the slave module on every ``fmi2Instantiate`` and never frees the class); failed ones get
``fmi2FreeInstance``. The shared libraries are never unloaded (fmpy's ``freeInstance``
dlcloses, fmpy #147; pythonfmu's embedded interpreter must be finalised before the C++
runtime, PythonFMU #222/#229, which :mod:`iwip_fmu.host.fmu` does at exit): a loaded FMU is
cached per process. :meth:`Master.close` frees the pool.
"""
from __future__ import annotations

import atexit
import ctypes
import json
import math
import os
import shutil
import struct
import subprocess
import sys
import threading
import time as _time
import weakref
import zipfile
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from iwip_fmu.model.events import pulse_table, pulse_value
from iwip_fmu.errors import IwipError

from .scenario import Interface, Scenario, ScenarioError, VarInfo
from .ssp import SSD_PATH, SspError, SystemStructure, read_ssd

# FMI 2.0 status codes
_OK, _WARNING, _DISCARD, _ERROR, _FATAL, _PENDING = range(6)
_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


class CosimError(IwipError):
    """An FMU failed during the run: the message names the instance, the FMI call and the time."""


class FmuLoadError(IwipError):
    """A ``.fmu`` is missing, corrupt or not a co-simulation FMU 2.0 (before any step)."""


# --------------------------------------------------------------------------- logging

# One process-wide logger callback, dispatched by componentEnvironment (a per-instance id):
# fmpy's native proxy (fmpy.logging.addLoggerProxy) keeps a single static Python target, so
# per-instance Python loggers behind it overwrite each other (and a freed one would be
# called). pythonfmu passes its messages preformatted, so no proxy is needed.
_LOGS: dict[int, deque] = {}
_NEXT_ENV = [1]
_LOGGER = None
_ALLOC = None
_FREE = None


def _log_callback(env, instance, status, category, message):  # pragma: no cover - called from C
    try:
        msg = message.decode("utf-8", "replace") if message else ""
        q = _LOGS.get(env or 0)
        if q is not None:
            q.append((status, msg))
    except Exception:
        pass


def _make_callbacks():
    """Callbacks struct with a fresh componentEnvironment id and its log queue."""
    global _LOGGER, _ALLOC, _FREE
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

    if _LOGGER is None:
        _LOGGER = fmi2CallbackLoggerTYPE(_log_callback)
        _ALLOC = fmi2CallbackAllocateMemoryTYPE(calloc)
        _FREE = fmi2CallbackFreeMemoryTYPE(free)
    cb = fmi2CallbackFunctions()
    cb.logger = _LOGGER
    cb.allocateMemory = _ALLOC
    cb.freeMemory = _FREE
    env = _NEXT_ENV[0]
    _NEXT_ENV[0] += 1
    cb.componentEnvironment = env
    q: deque = deque(maxlen=50)
    _LOGS[env] = q
    return cb, env, q


def _fmi_helpers():
    """:mod:`iwip_fmu.host.fmu` (shared extraction cache, atexit finalisation of the pythonfmu
    libraries, sys.path bookkeeping), or None if unavailable."""
    from iwip_fmu.host import fmu as fmi

    return fmi


# --------------------------------------------------------------------------- loading FMUs


@dataclass
class LoadedFMU:
    """An extracted FMU with its library loaded (cached per file for the process)."""

    path: Path
    model_description: Any
    unzip_dir: Path
    slave: Any  # fmpy.fmi2.FMU2Slave, library loaded, not instantiated through fmpy
    variables: dict[str, Any]
    stamp: tuple

    def interface(self) -> dict[str, VarInfo]:
        return {n: VarInfo(v.causality, v.variability, v.type) for n, v in self.variables.items()}

    def feedthrough(self) -> dict[str, set[str] | None]:
        """``{output: inputs it depends on}`` (None = all, attribute missing)."""
        md = self.model_description
        deps: dict[str, set[str] | None] = {}
        for u in md.outputs:
            deps[u.variable.name] = None if u.dependencies is None else {v.name for v in u.dependencies}
        for n, v in self.variables.items():
            if v.causality == "output" and n not in deps:
                deps[n] = None
        return deps


_FMU_CACHE: dict[Path, LoadedFMU] = {}
_LIVE_MASTERS: "weakref.WeakSet[Master]" = weakref.WeakSet()


def load_fmu(path: str | Path, component: str = "") -> LoadedFMU:
    """Read, extract and load an FMU (cached while its size and mtime do not change).

    Raises :class:`FmuLoadError` naming the component and file.
    """
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    p = Path(path).resolve()
    who = f"{component}: " if component else ""
    if not p.is_file():
        raise FmuLoadError(f"{who}{p}: FMU not found (build the FMUs with `iwip-fmu build` or pass --fmu-dir)")
    st = p.stat()
    stamp = (st.st_size, st.st_mtime_ns)
    hit = _FMU_CACHE.get(p)
    if hit is not None and hit.stamp == stamp:
        return hit
    try:
        md = read_model_description(str(p), validate=False)
    except Exception as e:
        raise FmuLoadError(f"{who}{p}: not a readable FMU: {e}") from None
    if not str(md.fmiVersion).startswith("2.") or md.coSimulation is None:
        raise FmuLoadError(f"{who}{p}: not an FMI 2.0 co-simulation FMU (fmiVersion {md.fmiVersion})")
    fmi = _fmi_helpers()
    try:
        # one extraction per file and process, shared with iwip_fmu.host.fmu: every new unzip
        # folder would map one more copy of pythonfmu's library with its own static state
        unzip = Path(fmi.shared_unzip_dir(p) if fmi is not None else extract(str(p)))
        slave = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip),
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName=component or None)
        if fmi is not None:  # keep the library mapped and finalise it at exit (PythonFMU #229)
            fmi.keep_loaded(slave.dll._name)
    except Exception as e:
        raise FmuLoadError(f"{who}{p}: cannot extract or load the FMU's library: {e}") from None
    lf = LoadedFMU(p, md, unzip, slave, {v.name: v for v in md.modelVariables}, stamp)
    _FMU_CACHE[p] = lf
    return lf


def interface_of_fmus(ssd: str | Path | None = None, fmu_dir: str | Path | None = None) -> Interface:
    """``{component: {variable: VarInfo}}`` from the modelDescriptions of the SSD's FMUs."""
    s = read_ssd(ssd or SSD_PATH)
    return {c: load_fmu(s.resolve_source(c, fmu_dir), c).interface() for c in s.components}


# --------------------------------------------------------------------------- the master


@dataclass
class RunResult:
    """What :func:`run_scenario` returns.

    Attributes
    ----------
    results : dict
        ``{column: ndarray}``, the columns of ``results.csv`` (see :attr:`Master.columns`).
    metrics : dict
        :func:`iwip_fmu.orchestration.metrics.compute_metrics` of the results.
    out_dir : Path or None
        Where ``results.csv``, ``metrics.json`` and ``figure.png`` were written.
    wall_time : float
        Seconds spent in the step loop.
    n_steps : int
    cpu_time : float
        CPU seconds of this process in the step loop (``time.process_time``).
    pacing : dict or None
        ``Pacer.stats().as_dict()`` of a paced (real-time) run, else None.
    """

    results: dict[str, np.ndarray]
    metrics: dict
    out_dir: Path | None
    wall_time: float = 0.0
    n_steps: int = 0
    scenario: Scenario | None = None
    cpu_time: float = 0.0
    pacing: dict | None = None

    @property
    def us_per_step(self) -> float:
        return 1e6 * self.wall_time / max(self.n_steps, 1)

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second of the step loop."""
        sc = self.scenario
        return (self.n_steps * sc.step / self.wall_time) if sc is not None and self.wall_time > 0 else float("nan")


class _Instance:
    """One instantiated FMU and its prebuilt buffers."""

    __slots__ = ("name", "fmu", "component", "callbacks", "env", "log", "doStep", "getReal", "setReal",
                 "in_vr", "in_buf", "n_in", "out_vr", "out_view", "n_out", "gather", "out_names",
                 "out_offset", "initialized", "fatal", "failed")

    def last_log(self) -> str:
        """The most recent Error message (else Warning-or-worse, else any), first line only.

        pythonfmu reports a Python exception as fmi2Fatal with a traceback; the adapters
        log their own one-line message with status Error just before, which is preferred.
        """
        for want in (lambda s: s == _ERROR, lambda s: s >= _WARNING, lambda s: True):
            msgs = [m for s, m in self.log if want(s) and m.strip()]
            if msgs:
                return msgs[-1].strip().splitlines()[0]
        return ""


def _new_instance(f: LoadedFMU, comp: str) -> _Instance:
    """fmi2Instantiate ``f`` as ``comp`` (loggingOn, our logger callbacks)."""
    from fmpy.fmi2 import fmi2CoSimulation, fmi2False, fmi2True

    inst = _Instance()
    inst.name, inst.fmu, inst.initialized, inst.fatal, inst.failed = comp, f, False, False, False
    inst.callbacks, inst.env, inst.log = _make_callbacks()
    rl = Path(f.unzip_dir, "resources").as_uri()
    fn = f.slave._functions
    try:
        c = fn["fmi2Instantiate"](comp.encode(), fmi2CoSimulation, f.model_description.guid.encode(), rl.encode(),
                                  ctypes.byref(inst.callbacks), fmi2False, fmi2True)
    except Exception as e:
        c, _ = None, inst.log.append((_FATAL, f"{type(e).__name__}: {e}"))
    if not c:
        _LOGS.pop(inst.env, None)
        m = inst.last_log()
        raise CosimError(f"{comp}: fmi2Instantiate failed ({f.path.name}){': ' + m if m else ''}")
    inst.component = c
    fmi = _fmi_helpers()
    if fmi is not None:
        fmi.instance_opened(str(f.unzip_dir))
    inst.doStep, inst.getReal, inst.setReal = fn["fmi2DoStep"], fn["fmi2GetReal"], fn["fmi2SetReal"]
    return inst


def _free_instance(inst: _Instance) -> None:
    """fmi2Terminate (if initialised and not failed) and fmi2FreeInstance, never dlclose.

    A fatal pythonfmu instance is freed without fmi2Terminate: the IWIP slaves keep the
    references pythonfmu releases twice (iwip_fmu.fmu.adapter), so freeing is safe. The
    resources folder each fmi2Instantiate puts on sys.path leaves it with the last
    instance of its unzip folder (bookkeeping shared with iwip_fmu.host.fmu).
    """
    if inst.component is None:
        return
    fn = inst.fmu.slave._functions
    try:
        if inst.initialized and not inst.fatal:
            fn["fmi2Terminate"](inst.component)
    except Exception:
        pass
    try:
        fn["fmi2FreeInstance"](inst.component)
    except Exception:
        pass
    inst.component = None
    _LOGS.pop(inst.env, None)
    fmi = _fmi_helpers()
    if fmi is not None:
        fmi.instance_freed(str(inst.fmu.unzip_dir))


def _fmt_t(t: float) -> str:
    return f"{t:.6g}" if t == 0 else f"{t:.3f}"


class Master:
    """A co-simulation of the components of an SSD, reusable across many runs.

    Parameters
    ----------
    ssd : path
        ``SystemStructure.ssd``, a folder holding it or an ``.ssp`` (default: the shipped one).
    fmu_dir : path, optional
        Folder in which ``resources/X.fmu`` resolves to ``X.fmu`` (default: next to the SSD
        if present there, else ``fmus/build``).

    Loading reads every modelDescription, checks every connection endpoint (exists,
    output -> input, Real) and derives the Gauss-Seidel order; all before any FMI call.
    :meth:`run` reuses idle instances after ``fmi2Reset`` (the libraries stay loaded).
    """

    def __init__(self, ssd: str | Path | None = None, fmu_dir: str | Path | None = None):
        self.system: SystemStructure = read_ssd(ssd or SSD_PATH)
        self.fmu_dir = fmu_dir
        self.fmus: dict[str, LoadedFMU] = {}
        for c in self.system.components:
            self.fmus[c] = load_fmu(self.system.resolve_source(c, fmu_dir), c)
        self._check_connections()
        self.order: list[str] = self._gauss_seidel_order()
        #: ``{input "comp.var": source "comp.var"}``
        self.sources: dict[str, str] = {c.end: c.start for c in self.system.connections}
        #: Reuse instances across runs (fmi2Reset) instead of fmi2FreeInstance/fmi2Instantiate:
        #: pythonfmu 0.7.0 compiles the slave module anew on every fmi2Instantiate and never
        #: releases the class (~8 kB per instance), fmi2Reset only re-creates the slave object.
        self.reuse_instances = True
        self._pool: dict[str, _Instance] = {}
        _LIVE_MASTERS.add(self)

    # ---- structure
    def interface(self) -> Interface:
        """``{component: {variable: VarInfo}}`` from the loaded modelDescriptions."""
        return {c: f.interface() for c, f in self.fmus.items()}

    def _check_connections(self) -> None:
        ssd = self.system.path
        for c in self.system.connections:
            for elem, var, want in ((c.start_element, c.start_connector, "output"), (c.end_element, c.end_connector, "input")):
                f = self.fmus[elem]
                v = f.variables.get(var)
                if v is None:
                    have = ", ".join(n for n, x in f.variables.items() if x.causality == want)
                    raise SspError(f"{ssd}: connection {c.start} -> {c.end}: component {elem!r} ({f.path.name}) "
                                   f"has no variable {var!r} (its {want}s: {have})")
                if v.causality != want:
                    raise SspError(f"{ssd}: connection {c.start} -> {c.end}: {elem}.{var} in {f.path.name} has causality "
                                   f"{v.causality!r}, expected {want!r} (connections go output -> input)")
                if v.type != "Real":
                    raise SspError(f"{ssd}: connection {c.start} -> {c.end}: {elem}.{var} in {f.path.name} is {v.type}, only Real connections are supported")
        for name, comp in self.system.components.items():
            f = self.fmus[name]
            for conn, kind in comp.connectors.items():
                v = f.variables.get(conn)
                if v is None:
                    raise SspError(f"{ssd}: component {name!r}: connector {conn!r} is not a variable of {f.path.name}")
                if kind in ("input", "output") and v.causality != kind:
                    raise SspError(f"{ssd}: component {name!r}: connector {conn!r} has kind {kind!r} but {f.path.name} declares causality {v.causality!r}")

    def _gauss_seidel_order(self) -> list[str]:
        """Topological sort of the direct-feedthrough graph (stable in SSD order)."""
        comps = list(self.system.components)
        edges: dict[str, set[str]] = {c: set() for c in comps}  # a -> b: b must step after a
        for c in self.system.connections:
            deps = self.fmus[c.end_element].feedthrough()
            if any(d is None or c.end_connector in d for d in deps.values()):
                if c.start_element != c.end_element:
                    edges[c.start_element].add(c.end_element)
        indeg = {c: 0 for c in comps}
        for a in comps:
            for b in edges[a]:
                indeg[b] += 1
        order, ready = [], [c for c in comps if indeg[c] == 0]
        while ready:
            a = ready.pop(0)
            order.append(a)
            for b in comps:
                if b in edges[a]:
                    indeg[b] -= 1
                    if indeg[b] == 0:
                        ready.append(b)
        if len(order) != len(comps):
            loop = [c for c in comps if c not in order]
            raise SspError(f"{self.system.path}: algebraic loop through {', '.join(loop)} (direct feedthrough both ways); "
                           "no Gauss-Seidel order exists")
        return order

    def columns(self, scenario: Scenario | None = None) -> list[str]:
        """Result columns: ``time``, then per component in SSD order: its connected outputs and
        the scenario's extra variables of that component (in the SSD's connector order, other
        extras after), then its unconnected (event-driven) inputs; every name is
        ``component.variable``."""
        return ["time"] + [n for c in self.system.components for n in self._layout(c, scenario)[0] + self._layout(c, scenario)[1]]

    def _layout(self, comp: str, scenario: Scenario | None) -> tuple[list[str], list[str]]:
        """(read variables: connected outputs + extras, unconnected inputs) as qualified names."""
        starts = {c.start for c in self.system.connections}
        ends = {c.end for c in self.system.connections}
        f = self.fmus[comp]
        declared = list(self.system.components[comp].connectors) or list(f.variables)
        extra = [e for e in (scenario.extra_outputs if scenario is not None else ()) if e.startswith(comp + ".")]
        ins = [f"{comp}.{n}" for n, v in f.variables.items() if v.causality == "input" and v.type == "Real" and f"{comp}.{n}" not in ends]
        want = starts | set(extra)
        outs = [f"{comp}.{n}" for n in declared if f"{comp}.{n}" in want and f"{comp}.{n}" not in ins]
        outs += [f"{comp}.{n}" for n, v in f.variables.items() if v.causality == "output" and f"{comp}.{n}" in starts and f"{comp}.{n}" not in outs]
        outs += [e for e in extra if e not in outs and e not in ins]
        return outs, ins

    # ---- running
    def run(self, scenario: Scenario, out_dir: str | Path | None = None, progress: bool | None = False,
            chunk: int = 1000, figure: bool = True, pacer=None) -> RunResult:
        """Run ``scenario``; write ``results.csv``, ``metrics.json`` and ``figure.png`` to ``out_dir``.

        Parameters
        ----------
        progress : bool or None
            Show a tqdm bar on stderr (only if stderr is a terminal); None = when the run
            has at least 10 000 steps.
        chunk : int
            Rows written (and flushed) at a time.
        pacer : iwip_fmu.orchestration.pacing.Pacer, optional
            Real-time pacing: ``pacer.wait(k)`` is called at the start of every step ``k``
            (absolute deadlines from the step counter, no drift); its statistics go into
            ``metrics["pacing"]`` (``metrics.json``) and :attr:`RunResult.pacing`.

        Raises
        ------
        ScenarioError
            The scenario names a variable the FMUs do not have (before any FMI call).
        CosimError
            An FMU call failed or an output is not finite; ``results.csv`` holds all rows
            before the failing step.
        """
        scenario.check(self.interface())
        for ch in scenario.changes:
            if ch.target in self.sources:
                raise ScenarioError(f"{scenario.source}: [[change]] target {ch.target!r}: this input is connected "
                                    f"from {self.sources[ch.target]}; only unconnected inputs and tunable parameters can be changed")
        for p in scenario.pulses:
            if p.target in self.sources:
                raise ScenarioError(f"{scenario.source}: [[pulse]] target {p.target!r}: this input is connected "
                                    f"from {self.sources[p.target]}; pulses act on unconnected inputs")
        out = Path(out_dir) if out_dir is not None else None
        return _Run(self, scenario, out, progress, chunk, figure, pacer).execute()

    def close(self) -> None:
        """Free the idle instances kept for reuse (the libraries stay loaded, see the module doc).

        The master stays usable: the next run instantiates anew. Called at interpreter exit
        for every master still alive.
        """
        while self._pool:
            _free_instance(self._pool.popitem()[1])

    def __del__(self):
        try:
            if not sys.is_finalizing():
                self.close()
        except Exception:
            pass

    def __enter__(self) -> "Master":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_MASTERS: dict[tuple, Master] = {}


def _close_all_masters() -> None:
    for m in list(_LIVE_MASTERS):
        try:
            m.close()
        except Exception:  # pragma: no cover
            pass


def get_master(ssd: str | Path | None = None, fmu_dir: str | Path | None = None) -> Master:
    """A cached :class:`Master` for ``(ssd, fmu_dir)``; rebuilt when an FMU file changed."""
    key = (str(Path(ssd or SSD_PATH).resolve()), str(Path(fmu_dir).resolve()) if fmu_dir else None)
    m = _MASTERS.get(key)
    if m is not None:
        try:
            stale = any(f.stamp != (f.path.stat().st_size, f.path.stat().st_mtime_ns) for f in m.fmus.values())
            stale = stale or os.path.getmtime(m.system.path) > m._ssd_mtime  # type: ignore[attr-defined]
        except OSError:
            stale = True
        if not stale:
            return m
    m = Master(ssd, fmu_dir)
    m._ssd_mtime = os.path.getmtime(m.system.path)  # type: ignore[attr-defined]
    _MASTERS[key] = m
    return m


def make_pacer(realtime, step: float):
    """``realtime`` as a pacer: None/False -> None, True -> RTF 1, a number -> that RTF, a
    :class:`iwip_fmu.orchestration.pacing.Pacer` (or any object with ``wait(k)`` and ``stats()``) as is."""
    if realtime is None or realtime is False:
        return None
    if hasattr(realtime, "wait"):
        return realtime
    from .pacing import Pacer

    return Pacer(step, rtf=1.0 if realtime is True else float(realtime))


def run_scenario(scenario: Scenario | str | Path, out_dir: str | Path | None = None,
                 fmu_dir: str | Path | None = None, progress: bool | None = False,
                 ssd: str | Path | None = None, realtime=None) -> RunResult:
    """Run a scenario (a :class:`Scenario`, a path or a shipped scenario's name).

    The FMUs are loaded once per process (see :func:`get_master`); ``ssd`` defaults to the
    scenario's ``simulation.system`` or the shipped ``SystemStructure.ssd``. ``realtime``:
    None (as fast as possible), a target real-time factor (``1.0`` = wall clock) or a
    :class:`iwip_fmu.orchestration.pacing.Pacer` (see :func:`make_pacer`); the lateness statistics
    go into ``metrics.json`` under ``"pacing"``.
    """
    from .scenario import load_scenario

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    m = get_master(ssd or scenario.system, fmu_dir)
    return m.run(scenario, out_dir=out_dir, progress=progress, pacer=make_pacer(realtime, scenario.step))


# --------------------------------------------------------------------------- one run


def _defaults(master: Master, sc: Scenario) -> dict[str, dict[str, Any]]:
    """Start values: the master's (h of every component that has it, observer tau_lag) under the scenario's."""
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


class _WriterProcess:
    """The process-wide CSV formatting child (:mod:`iwip_fmu.orchestration._csvwriter`), started lazily."""

    _HDR = struct.Struct("<BQ")
    _proc: subprocess.Popen | None = None
    _failed = False
    lock = threading.Lock()

    @classmethod
    def get(cls) -> subprocess.Popen | None:
        mode = os.environ.get("IWIP_CSV_WRITER", "auto")
        if mode == "inline":  # also when a child was started before under another setting
            return None
        p = cls._proc
        if p is not None and p.poll() is None:
            return p
        if cls._failed or not sys.executable or mode == "inline" or (mode != "process" and not cls.idle_core()):
            return None
        try:
            cls._proc = subprocess.Popen([sys.executable, "-I", str(Path(__file__).with_name("_csvwriter.py"))],
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                         bufsize=0, close_fds=True)
        except OSError:
            cls._failed = True
            return None
        return cls._proc

    @staticmethod
    def idle_core() -> bool:
        """At least 2 usable CPUs and a 1-minute load average leaving one idle."""
        try:
            n = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):  # pragma: no cover
            n = os.cpu_count() or 1
        try:
            load = os.getloadavg()[0]
        except OSError:  # pragma: no cover
            return False
        return n >= 2 and load <= n - 1.0

    @classmethod
    def send(cls, p: subprocess.Popen, cmd: int, payload) -> None:
        mv = memoryview(payload)
        for buf in (memoryview(cls._HDR.pack(cmd, mv.nbytes)), mv):
            while buf.nbytes:  # unbuffered pipe: write() may be partial
                n = p.stdin.write(buf)
                buf = buf[n:]

    @classmethod
    def shutdown(cls) -> None:
        p = cls._proc
        cls._proc = None
        if p is not None:
            try:
                p.stdin.close()
                p.wait(timeout=10)
            except Exception:  # pragma: no cover
                p.kill()


class _CsvSink:
    """``results.csv`` written as the run goes: header at open, rows in chunks, flushed.

    Formatting floats with ``repr`` costs ~0.45 us a value (~5.5 us a step for 12
    columns, a fifth of a macro step). ``IWIP_CSV_WRITER`` chooses who does it:
    ``process`` -- a formatting child process (:mod:`iwip_fmu.orchestration._csvwriter`) on another
    core, the master only pipes raw rows; ``inline`` -- this process; ``auto`` (default) --
    the child when a core is idle (>= 2 CPUs, 1-minute load average <= CPUs - 1), else
    inline (on a saturated machine the child only competes for the same cores). Both write
    the same bytes. Falls back in-process when no interpreter can be started, another
    thread is writing, or the child fails (then the whole file is rewritten from the rows
    in memory). :meth:`close` returns once every row is on disk.
    """

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = Path(path), columns
        self.header = ",".join(f'"{c}"' for c in columns) + "\n"
        self.proc = None
        self.f = None
        if _WriterProcess.lock.acquire(blocking=False):
            p = _WriterProcess.get()
            if p is not None:
                try:
                    meta = json.dumps({"path": str(self.path.resolve()), "ncols": len(columns), "header": self.header})
                    _WriterProcess.send(p, 1, meta.encode("utf-8"))
                    self.proc = p
                except OSError:
                    _WriterProcess._failed = True
            if self.proc is None:
                _WriterProcess.lock.release()
        if self.proc is None:
            self._open_inline()

    def _open_inline(self) -> None:
        self.f = open(self.path, "w", newline="\n")
        self.f.write(self.header)
        self.f.flush()

    def _write_inline(self, data: np.ndarray, a: int, b: int) -> None:
        self.f.write(_format_rows(data, a, b))
        self.f.flush()

    def _fallback(self, data: np.ndarray, upto: int) -> None:
        """The child failed: rewrite everything in-process."""
        p, self.proc = self.proc, None
        _WriterProcess._failed = True
        try:
            p.kill()
        except Exception:
            pass
        _WriterProcess._proc = None
        _WriterProcess.lock.release()
        self._open_inline()
        if upto > 0:
            self._write_inline(data, 0, upto)

    def write(self, data: np.ndarray, a: int, b: int) -> None:
        if self.proc is not None:
            try:
                _WriterProcess.send(self.proc, 2, memoryview(np.ascontiguousarray(data[a:b])).cast("B"))
                return
            except OSError:
                self._fallback(data, b)
                return
        self._write_inline(data, a, b)

    def close(self, data: np.ndarray, upto: int) -> None:
        if self.proc is not None:
            p = self.proc
            try:
                _WriterProcess.send(p, 3, b"")
                ack = p.stdout.read(1)
                if ack == b"E":
                    msg = p.stdout.readline().decode("utf-8", "replace").strip()
                    self.proc = None
                    _WriterProcess.lock.release()
                    raise OSError(f"{self.path}: writing the results failed: {msg}")
                if ack != b"K":
                    raise OSError("CSV writer process ended")
                self.proc = None
                _WriterProcess.lock.release()
                return
            except OSError as e:
                if self.proc is None:
                    raise
                self._fallback(data, upto)
                del e
        if self.f is not None:
            self.f.close()
            self.f = None


atexit.register(_WriterProcess.shutdown)


def _writer_after_fork() -> None:
    # a forked child must not write into its parent's formatting process
    _WriterProcess._proc = None
    _WriterProcess.lock = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_writer_after_fork)


class _Run:
    def __init__(self, master: Master, sc: Scenario, out: Path | None, progress, chunk: int, figure: bool,
                 pacer=None):
        self.m, self.sc, self.out, self.chunk, self.figure = master, sc, out, max(1, int(chunk)), figure
        self.pacer = pacer
        self.progress = progress
        self.instances: list[_Instance] = []
        self.columns = master.columns(sc)
        self.col = {c: i for i, c in enumerate(self.columns)}
        self.csv = None
        self.rows_written = 0
        self._nrec = 0  # rows recorded by the native loop

    # ---- FMI helpers
    def _instantiate(self, comp: str) -> _Instance:
        """An idle instance from the master's pool after fmi2Reset, else a new one."""
        inst = self.m._pool.pop(comp, None)
        if inst is not None:
            inst.log.clear()
            try:
                st = inst.fmu.slave._functions["fmi2Reset"](inst.component)
            except Exception:
                st = _ERROR
            if st in (_OK, _WARNING):
                inst.initialized = inst.fatal = inst.failed = False
                self.instances.append(inst)
                return inst
            _free_instance(inst)
        inst = _new_instance(self.m.fmus[comp], comp)
        self.instances.append(inst)
        return inst

    @staticmethod
    def _msg(inst: _Instance) -> str:
        m = inst.last_log()
        return f": {m}" if m else ""

    def _fail(self, inst: _Instance, call: str, t: float, status: int | None = None, detail: str = "") -> CosimError:
        inst.failed = True
        if status == _FATAL:
            inst.fatal = True
        st = f" (status fmi2{_STATUS[status]})" if status is not None and 0 <= status < 6 else ""
        msg = detail or inst.last_log() or "no log message"
        return CosimError(f"{inst.name}: {call} failed at t = {_fmt_t(t)} s: {msg}{st}")

    def _raise(self, inst: _Instance, call: str, t: float, status: int | None = None) -> None:
        raise self._fail(inst, call, t, status)

    def _call(self, inst: _Instance, call: str, t: float, *args) -> None:
        try:
            st = inst.fmu.slave._functions[call](inst.component, *args)
        except Exception as e:  # ctypes or the FMU raised
            raise self._fail(inst, call, t, detail=f"{type(e).__name__}: {e}") from None
        if st not in (_OK, _WARNING):
            raise self._fail(inst, call, t, st)

    def _set_value(self, inst: _Instance, var: str, value: Any, t: float) -> None:
        from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2String, fmi2ValueReference

        v = inst.fmu.variables[var]
        vr = (fmi2ValueReference * 1)(v.valueReference)
        if v.type == "Real":
            self._call(inst, "fmi2SetReal", t, vr, 1, (fmi2Real * 1)(float(value)))
        elif v.type in ("Integer", "Enumeration"):
            self._call(inst, "fmi2SetInteger", t, vr, 1, (fmi2Integer * 1)(int(value)))
        elif v.type == "Boolean":
            self._call(inst, "fmi2SetBoolean", t, vr, 1, (fmi2Boolean * 1)(1 if value else 0))
        else:
            self._call(inst, "fmi2SetString", t, vr, 1, (fmi2String * 1)(str(value).encode()))

    # ---- output files
    def _open_csv(self) -> None:
        if self.out is None:
            return
        self.out.mkdir(parents=True, exist_ok=True)
        for name in ("results.csv", "metrics.json", "figure.png"):
            try:
                (self.out / name).unlink()
            except FileNotFoundError:
                pass
        self.csv = _CsvSink(self.out / "results.csv", self.columns)

    def _flush(self, data: np.ndarray, upto: int) -> None:
        """Write rows ``[rows_written, upto)`` of ``data``."""
        if self.csv is not None and upto > self.rows_written:
            self.csv.write(data, self.rows_written, upto)
        self.rows_written = max(self.rows_written, upto)

    # ---- the run
    def execute(self) -> RunResult:
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        m, sc = self.m, self.sc
        h, n = sc.step, sc.n_steps
        stop = n * h
        ncol = len(self.columns)
        col = self.col
        sig = (fmi2Real * ncol)()  # the signal vector: time + every recorded variable
        sig_np = np.frombuffer(sig, dtype=np.float64)
        data = np.empty((n + 1, ncol))
        starts = _defaults(m, sc)
        by_name: dict[str, _Instance] = {}
        k = nrec = 0
        t_loop = c_loop = 0.0
        error: BaseException | None = None
        bar = None
        try:
            self._open_csv()
            # -- instantiate, prebuild buffers, set start values
            for comp in m.system.components:
                inst = self._instantiate(comp)
                by_name[comp] = inst
                f = inst.fmu
                outs, ins_free = m._layout(comp, sc)
                inputs = [n_ for n_, v in f.variables.items() if v.causality == "input" and v.type == "Real"
                          and (f"{comp}.{n_}" in m.sources or f"{comp}.{n_}" in col)]
                inst.n_in = len(inputs)
                inst.in_vr = (fmi2ValueReference * max(1, len(inputs)))(*[f.variables[x].valueReference for x in inputs])
                inst.in_buf = (fmi2Real * max(1, len(inputs)))()
                src_idx = [col[m.sources.get(f"{comp}.{x}", f"{comp}.{x}")] for x in inputs]
                inst.gather = tuple(enumerate(src_idx))
                inst.out_names = [o.partition(".")[2] for o in outs]
                inst.n_out = len(outs)
                inst.out_offset = col[outs[0]] if outs else 0
                inst.out_vr = (fmi2ValueReference * max(1, len(outs)))(*[f.variables[x].valueReference for x in inst.out_names])
                inst.out_view = (fmi2Real * max(1, len(outs))).from_buffer(sig, 8 * inst.out_offset) if outs else (fmi2Real * 1)()
                # start values of recorded signals, then of event-driven inputs
                for o in outs:
                    st = f.variables[o.partition(".")[2]].start
                    sig[col[o]] = float(st) if st not in (None, "") else 0.0
                for i_ in ins_free:
                    st = f.variables[i_.partition(".")[2]].start
                    sig[col[i_]] = float(st) if st not in (None, "") else 0.0
                for var, val in starts.get(comp, {}).items():
                    self._set_value(inst, var, val, 0.0)
            # -- events: breakpoints at which event-driven inputs / parameters change
            table = pulse_table(list(sc.pulses), h)
            base = {name: sig[col[name]] for name in {p.target for p in sc.pulses} | {c.target for c in sc.changes} if name in col}
            actions: dict[int, list] = {}
            for p_ in table:
                actions.setdefault(p_[1], [])
                actions.setdefault(p_[2], [])
            for ch in sc.changes:
                actions.setdefault(round(ch.time / h), []).append(ch)
            breakpoints = sorted(kk for kk in actions if kk <= n)
            pulsed = sorted({p.target for p in sc.pulses})

            def apply_events(kk: int) -> None:
                for ch in actions.get(kk, ()):
                    if ch.target in col:  # unconnected input: value held in the signal vector
                        base[ch.target] = float(ch.value)
                        sig[col[ch.target]] = float(ch.value)
                    else:  # tunable parameter: set now, takes effect for step kk
                        comp_, _, var_ = ch.target.partition(".")
                        self._set_value(by_name[comp_], var_, ch.value, kk * h)
                for tgt in pulsed:
                    sig[col[tgt]] = base[tgt] + pulse_value(table, tgt, kk)

            bp = iter(breakpoints + [n + 1])
            next_bp = next(bp)
            if next_bp == 0:
                apply_events(0)
                next_bp = next(bp)

            # -- initialisation in Gauss-Seidel order
            for comp in m.order:
                inst = by_name[comp]
                self._call(inst, "fmi2SetupExperiment", 0.0, 0, 0.0, 0.0, 1, stop)
                self._call(inst, "fmi2EnterInitializationMode", 0.0)
                inst.initialized = True
                for j, si in inst.gather:
                    inst.in_buf[j] = sig[si]
                if inst.n_in:
                    self._call(inst, "fmi2SetReal", 0.0, inst.in_vr, inst.n_in, inst.in_buf)
                self._call(inst, "fmi2ExitInitializationMode", 0.0)
                if inst.n_out:
                    self._call(inst, "fmi2GetReal", 0.0, inst.out_vr, inst.n_out, inst.out_view)
                    self._check_finite(inst, 0.0, "fmi2ExitInitializationMode")

            # -- step loop
            order = [by_name[c] for c in m.order]
            gs = sc.scheme == "gauss-seidel"
            chunk = self.chunk
            next_flush = chunk
            show = self.progress if self.progress is not None else n >= 10_000
            if show and sys.stderr.isatty():
                from tqdm import tqdm

                bar = tqdm(total=n, unit="step", desc=sc.name, file=sys.stderr, leave=False, mininterval=0.5)
            step = _compile_step(order, gs, sig, h, self._raise, self._check_finite)
            pacer = self.pacer
            wait = pacer.wait if pacer is not None else None
            native = _Native.get()
            if pacer is not None:  # flush in pieces that fit into a step's slack (~8 us a row)
                ws = getattr(pacer, "wall_step", None)
                if ws:
                    chunk = self.chunk = max(1, min(chunk, int(0.4 * ws / 8e-6)))
                    next_flush = chunk
            t0 = _time.perf_counter()
            c0 = _time.process_time()
            if native is not None:  # the same loop in C, between events and flushes
                k, next_bp = self._native_loop(native, order, gs, sig, data, h, n, apply_events, bp, next_bp, bar, wait)
                nrec = k
            for k in range(k, n) if native is None else ():
                if wait is not None:
                    wait(k)
                if k == next_bp:
                    apply_events(k)
                    next_bp = next(bp)
                t = k * h
                sig[0] = t
                data[k] = sig_np
                nrec = k + 1
                if k == next_flush:
                    self._flush(data, k)
                    next_flush += chunk
                    if bar is not None:
                        bar.update(chunk)
                try:
                    step(t)
                except CosimError:
                    raise
                except Exception as e:  # e.g. ctypes refusing an argument: name the step
                    raise CosimError(f"{', '.join(m.order)}: step at t = {_fmt_t(t)} s failed: {type(e).__name__}: {e}") from e
            k = n
            if n == next_bp:
                apply_events(n)
            sig[0] = n * h
            data[n] = sig_np
            nrec = n + 1
            t_loop = _time.perf_counter() - t0
            c_loop = _time.process_time() - c0
            self._flush(data, n + 1)
        except BaseException as e:  # write what we have, then re-raise after teardown
            error = e
            if not isinstance(e, CosimError):  # interrupted mid-call (Ctrl-C...): do not reuse the instances
                for inst in self.instances:
                    inst.failed = True
            # every recorded row is complete: row k holds the values at t_k, before the failing step
            nrec = max(nrec, self._nrec)
            try:
                self._flush(data, nrec)
            except Exception:
                pass
        finally:
            if bar is not None:
                bar.close()
            self._teardown()
            if self.csv is not None:
                try:
                    self.csv.close(data, self.rows_written)
                except OSError as e:
                    if error is None:
                        error = e
        nrows = self.rows_written if error is not None else n + 1
        results = {c: data[:nrows, i].copy() for i, c in enumerate(self.columns)}
        from .metrics import compute_metrics

        try:
            metrics = compute_metrics(results, sc.event_times) if nrows > 1 else {}
        except Exception as e:  # pragma: no cover - metrics must never hide the run's result
            metrics = {"error": f"metrics failed: {e}"}
        metrics = {"scenario": sc.name, "scheme": sc.scheme, "step": h, "stop_time": stop,
                   "status": "ok" if error is None else "failed", **metrics}
        if error is not None:
            metrics["error"] = str(error)
        pacing = self.pacer.stats().as_dict() if self.pacer is not None else None
        if pacing is not None:
            metrics["pacing"] = pacing
        if self.out is not None:
            (self.out / "metrics.json").write_text(json.dumps(_jsonable(metrics), indent=2) + "\n")
            if self.figure and nrows > 1:
                try:
                    from .figure import plot_results

                    plot_results(results, self.out / "figure.png", title=sc.description or sc.name)
                except Exception:  # the figure is a convenience; never mask the run's outcome
                    if error is None:
                        raise
        if error is not None:
            raise error
        return RunResult(results, metrics, self.out, t_loop, n, sc, c_loop, pacing)

    def _native_loop(self, lib, order: list[_Instance], gs: bool, sig, data: np.ndarray, h: float, n: int,
                     apply_events, bp, next_bp: int, bar, wait=None) -> tuple[int, int]:
        """Steps ``0..n-1`` in :data:`_CSTEP_SOURCE`'s ``iwip_run``, in segments between the
        event breakpoints and the flush points (events and flushes in Python, as in the
        Python loop); with a pacer (``wait``) one step at a time, ``wait(k)`` first.
        Returns ``(n, next breakpoint)``; a failing step raises as the generated step does
        (``self._nrec`` = rows recorded). The GIL is held during a segment (up to ``chunk``
        steps): other Python threads of the process wait that long."""
        units, keep = _Native.units(order)
        fail = (ctypes.c_int * 3)()
        sig_p, data_p, ncol = ctypes.addressof(sig), data.ctypes.data, data.shape[1]
        chunk = self.chunk
        next_flush = chunk
        k = 0
        self._nrec = 0
        while k < n:
            if wait is not None:
                wait(k)
            if k == next_bp:
                apply_events(k)
                next_bp = next(bp)
            if k == next_flush:
                self._flush(data, k)
                next_flush += chunk
                if bar is not None:
                    bar.update(chunk)
            stop = min(n, next_bp, next_flush) if wait is None else k + 1
            r = lib.iwip_run(units, len(order), 1 if gs else 0, sig_p, ncol, data_p, k, stop, h, fail)
            if r != stop:  # step r failed: row r is recorded
                self._nrec = r + 1
                t = r * h
                inst = order[fail[0]]
                if fail[1] == 3:
                    self._check_finite(inst, t)
                    raise CosimError(f"{inst.name}: fmi2DoStep at t = {_fmt_t(t)} s returned a non-finite output")
                self._raise(inst, ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")[fail[1]], t, fail[2])
            k = stop
            self._nrec = k
        del keep
        return n, next_bp

    def _check_finite(self, inst: _Instance, t: float, after: str = "fmi2DoStep") -> None:
        bad = [f"{nm} = {inst.out_view[j]!r}" for j, nm in enumerate(inst.out_names) if not math.isfinite(inst.out_view[j])]
        if bad:
            raise CosimError(f"{inst.name}: {after} at t = {_fmt_t(t)} s returned a non-finite output: {', '.join(bad)}")

    def _teardown(self) -> None:
        """Terminate every instance; healthy ones go back to the master's pool (reused after
        fmi2Reset by the next run), failed ones are freed (see :func:`_free_instance`)."""
        for inst in reversed(self.instances):
            if inst.failed or inst.fatal or not self.m.reuse_instances:
                _free_instance(inst)
                continue
            st = _ERROR
            try:
                st = inst.fmu.slave._functions["fmi2Terminate"](inst.component) if inst.initialized else _OK
            except Exception:
                pass
            inst.initialized = False
            if st in (_OK, _WARNING) and inst.name not in self.m._pool:
                self.m._pool[inst.name] = inst
            else:
                _free_instance(inst)
        self.instances.clear()


# --------------------------------------------------------------------------- native stepper

#: C source of the native macro-step loop and the exact CSV formatter (compiled once per
#: machine with the system C compiler, loaded with ctypes.PyDLL so the GIL stays held).
_CSTEP_SOURCE = r"""
#include <math.h>
#include <stddef.h>
#include <string.h>

typedef int (*sr_t)(void *, const unsigned int *, size_t, const double *);
typedef int (*ds_t)(void *, double, double, int);
typedef int (*gr_t)(void *, const unsigned int *, size_t, double *);

typedef struct {
    void *c; void *sr; void *ds; void *gr;
    const unsigned int *in_vr; long n_in; double *in_buf; const long *gather;
    const unsigned int *out_vr; long n_out; double *out;
} unit_t;

/* Steps k0..k1-1 as the generated Python step: record row k (t_k = k*h in sig[0]), then per
   FMU gather inputs, fmi2SetReal, fmi2DoStep, fmi2GetReal into sig, finiteness check; Gauss-
   Seidel interleaved per FMU, Jacobi gather-all / set+step-all / get-all. Returns k1, or the
   failing step with fail = {unit, call (0 set, 1 step, 2 get, 3 non-finite), status}. */
long iwip_run(unit_t *u, int nu, int gs, double *sig, long ncol, double *data, long k0, long k1,
              double h, int *fail)
{
    for (long k = k0; k < k1; k++) {
        double t = (double)k * h;
        sig[0] = t;
        memcpy(data + k * ncol, sig, (size_t)ncol * sizeof(double));
        for (int pass = 0; pass < (gs ? 1 : 3); pass++) {
            for (int i = 0; i < nu; i++) {
                unit_t *p = u + i;
                int st;
                if (gs || pass == 0)
                    for (long j = 0; j < p->n_in; j++) p->in_buf[j] = sig[p->gather[j]];
                if (gs || pass == 1) {
                    if (p->n_in) {
                        st = ((sr_t)p->sr)(p->c, p->in_vr, (size_t)p->n_in, p->in_buf);
                        if (st > 1) { fail[0] = i; fail[1] = 0; fail[2] = st; return k; }
                    }
                    st = ((ds_t)p->ds)(p->c, t, h, 1);
                    if (st > 1) { fail[0] = i; fail[1] = 1; fail[2] = st; return k; }
                }
                if ((gs || pass == 2) && p->n_out) {
                    st = ((gr_t)p->gr)(p->c, p->out_vr, (size_t)p->n_out, p->out);
                    if (st > 1) { fail[0] = i; fail[1] = 2; fail[2] = st; return k; }
                    for (long j = 0; j < p->n_out; j++)
                        if (!isfinite(p->out[j])) { fail[0] = i; fail[1] = 3; fail[2] = 0; return k; }
                }
            }
        }
    }
    return k1;
}

/* The FMI calls of one FMU alone (the benchmark's floor): for k in 0..n-1, with mode bits
   1 = fmi2SetReal of row k of rows (n_in values), 2 = fmi2DoStep(k*h, h), 4 = fmi2GetReal.
   Returns n, or the failing k. */
long iwip_replay(unit_t *p, const double *rows, long n, double h, int mode)
{
    for (long k = 0; k < n; k++) {
        if ((mode & 1) && p->n_in && ((sr_t)p->sr)(p->c, p->in_vr, (size_t)p->n_in, rows + k * p->n_in) > 1) return k;
        if ((mode & 2) && ((ds_t)p->ds)(p->c, (double)k * h, h, 1) > 1) return k;
        if ((mode & 4) && p->n_out && ((gr_t)p->gr)(p->c, p->out_vr, (size_t)p->n_out, p->out) > 1) return k;
    }
    return n;
}

/* The same calls for several FMUs in turn per step (the loop's order, no coupling): unit i
   sets row k of rows[i]. Returns n, or the failing k. */
long iwip_replay_all(unit_t *u, int nu, const double **rows, long n, double h)
{
    for (long k = 0; k < n; k++) {
        double t = (double)k * h;
        for (int i = 0; i < nu; i++) {
            unit_t *p = u + i;
            if (p->n_in && ((sr_t)p->sr)(p->c, p->in_vr, (size_t)p->n_in, rows[i] + k * p->n_in) > 1) return k;
            if (((ds_t)p->ds)(p->c, t, h, 1) > 1) return k;
            if (p->n_out && ((gr_t)p->gr)(p->c, p->out_vr, (size_t)p->n_out, p->out) > 1) return k;
        }
    }
    return n;
}

/* Python's repr(float) is PyOS_double_to_string(x, 'r', 0, Py_DTSF_ADD_DOT_0, NULL). */
extern char *PyOS_double_to_string(double val, char format_code, int precision, int flags, int *type);
extern void PyMem_Free(void *p);

/* Rows a..b-1 of data (ncol columns) as CSV lines of repr floats into out; returns the length,
   -1 on an allocation failure, -2 if out is too small. Needs the GIL. */
long iwip_format(const double *data, long a, long b, long ncol, char *out, long cap)
{
    char *p = out, *end = out + cap;
    for (long k = a; k < b; k++) {
        for (long j = 0; j < ncol; j++) {
            char *s = PyOS_double_to_string(data[k * ncol + j], 'r', 0, 2, NULL);
            if (!s) return -1;
            size_t n = strlen(s);
            if (p + n + 1 > end) { PyMem_Free(s); return -2; }
            memcpy(p, s, n);
            p += n;
            *p++ = (j == ncol - 1) ? '\n' : ',';
            PyMem_Free(s);
        }
    }
    return (long)(p - out);
}
"""


class _Unit(ctypes.Structure):
    _fields_ = [("c", ctypes.c_void_p), ("sr", ctypes.c_void_p), ("ds", ctypes.c_void_p), ("gr", ctypes.c_void_p),
                ("in_vr", ctypes.c_void_p), ("n_in", ctypes.c_long), ("in_buf", ctypes.c_void_p),
                ("gather", ctypes.c_void_p), ("out_vr", ctypes.c_void_p), ("n_out", ctypes.c_long),
                ("out", ctypes.c_void_p)]


class _Native:
    """The compiled :data:`_CSTEP_SOURCE` (``iwip_run``, ``iwip_format``), or None.

    ``IWIP_MASTER_NATIVE=0`` disables it (the generated Python step is used, same results);
    so does a machine without a C compiler. The library is cached in the user's cache folder
    under the hash of the source.
    """

    _lib = None
    _tried = False
    lock = threading.Lock()

    @classmethod
    def get(cls):
        if os.environ.get("IWIP_MASTER_NATIVE", "1") in ("0", "no", "off", "false"):
            return None
        if cls._tried:
            return cls._lib
        with cls.lock:
            if not cls._tried:
                try:
                    cls._lib = cls._load()
                except Exception:
                    cls._lib = None
                cls._tried = True
        return cls._lib

    @staticmethod
    def _load():
        import hashlib
        import tempfile

        tag = hashlib.sha256((_CSTEP_SOURCE + sys.version).encode()).hexdigest()[:16]
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "iwip-fmu"
        try:
            base.mkdir(parents=True, exist_ok=True)
        except OSError:
            base = Path(tempfile.gettempdir()) / f"iwip-fmu-{os.getuid()}"
            base.mkdir(parents=True, exist_ok=True)
        so = base / f"cstep_{tag}.so"
        if not so.is_file():
            cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
            if not cc:
                return None
            with tempfile.TemporaryDirectory(dir=base) as tmp:
                src = Path(tmp) / "cstep.c"
                src.write_text(_CSTEP_SOURCE)
                out = Path(tmp) / "cstep.so"
                r = subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", str(out), str(src)],
                                   capture_output=True, text=True, timeout=120)
                if r.returncode != 0 or not out.is_file():
                    return None
                os.replace(out, so)
        lib = ctypes.PyDLL(str(so))  # the GIL stays held: the FMUs' PyGILState_Ensure is then cheap
        lib.iwip_run.restype = ctypes.c_long
        lib.iwip_run.argtypes = [ctypes.POINTER(_Unit), ctypes.c_int, ctypes.c_int, ctypes.c_void_p, ctypes.c_long,
                                 ctypes.c_void_p, ctypes.c_long, ctypes.c_long, ctypes.c_double,
                                 ctypes.POINTER(ctypes.c_int)]
        lib.iwip_replay.restype = ctypes.c_long
        lib.iwip_replay.argtypes = [ctypes.POINTER(_Unit), ctypes.c_void_p, ctypes.c_long, ctypes.c_double, ctypes.c_int]
        lib.iwip_replay_all.restype = ctypes.c_long
        lib.iwip_replay_all.argtypes = [ctypes.POINTER(_Unit), ctypes.c_int, ctypes.POINTER(ctypes.c_void_p), ctypes.c_long,
                                        ctypes.c_double]
        lib.iwip_format.restype = ctypes.c_long
        lib.iwip_format.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_long, ctypes.c_long, ctypes.c_char_p,
                                    ctypes.c_long]
        # self-test of the formatter against repr
        probe = np.array([[0.0, -0.0, 0.1, 1e300, 5e-324, -1.2345678901234567e-308, float("inf"), float("nan"),
                           1e16, 123456789.125, 2.5e-5, 1.0 / 3.0]])
        buf = ctypes.create_string_buffer(probe.size * 32)
        m = lib.iwip_format(probe.ctypes.data, 0, 1, probe.shape[1], buf, len(buf))
        want = ",".join(repr(float(x)) for x in probe[0]) + "\n"
        if m < 0 or buf.raw[:m].decode() != want:
            return None
        return lib

    @staticmethod
    def units(insts: list[_Instance]):
        """A ``_Unit`` array for ``insts`` (and the objects it points into, to keep alive)."""
        arr = (_Unit * len(insts))()
        keep = []
        for u, inst in zip(arr, insts):
            gather = (ctypes.c_long * max(1, inst.n_in))(*[si for _, si in inst.gather])
            keep.append(gather)
            u.c = inst.component
            u.sr = ctypes.cast(inst.setReal, ctypes.c_void_p).value
            u.ds = ctypes.cast(inst.doStep, ctypes.c_void_p).value
            u.gr = ctypes.cast(inst.getReal, ctypes.c_void_p).value
            u.in_vr, u.n_in, u.in_buf = ctypes.addressof(inst.in_vr), inst.n_in, ctypes.addressof(inst.in_buf)
            u.gather = ctypes.addressof(gather)
            u.out_vr, u.n_out, u.out = ctypes.addressof(inst.out_vr), inst.n_out, ctypes.addressof(inst.out_view)
        return arr, keep


def _format_rows(data: np.ndarray, a: int, b: int) -> str:
    """Rows ``a..b-1`` of ``data`` as CSV lines of ``repr`` floats (natively when available)."""
    lib = _Native.get()
    ncol = data.shape[1]
    if lib is not None and b > a and data.dtype == np.float64 and data.flags.c_contiguous:
        cap = (b - a) * ncol * 26 + 1
        buf = ctypes.create_string_buffer(cap)
        m = lib.iwip_format(data.ctypes.data, a, b, ncol, buf, cap)
        if m >= 0:
            return buf.raw[:m].decode("ascii")
    fmt = ",".join(["{!r}"] * ncol) + "\n"
    return (fmt * (b - a)).format(*data[a:b].ravel().tolist())


def _compile_step(units: list[_Instance], gauss_seidel: bool, sig, h: float, fail, check):
    """Generate the macro-step function ``step(t)`` for ``units`` in stepping order.

    The per-step work is unrolled into straight-line code over prebuilt ctypes buffers:
    gather each FMU's inputs from the signal vector, one fmi2SetReal, fmi2DoStep, one
    fmi2GetReal (writing straight into the signal vector), a NaN/inf check (``s - s != 0``
    on the sum of the outputs, exact check only when it trips). Gauss-Seidel interleaves
    gather/step/get per FMU; Jacobi gathers every input first, then steps every FMU, then
    reads every output. No allocation per step.
    """
    env: dict[str, Any] = {"sig": sig, "h": h, "fail": fail, "check": check}
    gather, stepping, reading = [], [], []
    for i, u in enumerate(units):
        env.update({f"c{i}": ctypes.c_void_p(u.component), f"sr{i}": u.setReal, f"ds{i}": u.doStep, f"gr{i}": u.getReal,
                    f"iv{i}": u.in_vr, f"ib{i}": u.in_buf, f"ov{i}": u.out_vr, f"o{i}": u.out_view, f"u{i}": u})
        g = [f"ib{i}[{j}] = sig[{si}]" for j, si in u.gather]
        st = []
        if u.n_in:
            st += [f"st = sr{i}(c{i}, iv{i}, {u.n_in}, ib{i})", f"if st > 1: fail(u{i}, 'fmi2SetReal', t, st)"]
        st += [f"st = ds{i}(c{i}, t, h, 1)", f"if st > 1: fail(u{i}, 'fmi2DoStep', t, st)"]
        rd = []
        if u.n_out:
            rd += [f"st = gr{i}(c{i}, ov{i}, {u.n_out}, o{i})", f"if st > 1: fail(u{i}, 'fmi2GetReal', t, st)",
                   "s = " + " + ".join(f"o{i}[{j}]" for j in range(u.n_out)),
                   f"if s - s != 0.0: check(u{i}, t)"]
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
    src = f"def _make({names}):\n    def step(t):\n" + "".join(f"        {ln}\n" for ln in body or ["pass"]) + "    return step\n"
    ns: dict[str, Any] = {}
    exec(compile(src, "<iwip-master-step>", "exec"), ns)
    return ns["_make"](**env)


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


# iwip_fmu.host.fmu registers its atexit finaliser on import; ours, registered after it, runs
# before it (atexit is LIFO): idle instances are freed while the libraries are intact.
_fmi_helpers()
atexit.register(_close_all_masters)
