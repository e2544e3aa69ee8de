"""Open and close pythonfmu FMUs through fmpy in one long-lived process, safely.

Use :func:`open_slave` / :func:`close_slave` (or ``with opened(path) as s:``) instead of
``FMU2Slave(...).instantiate()`` / ``freeInstance()``; the FMI calls in between are plain
fmpy calls on ``slave.fmu``. A master that drives ``FMU2Slave`` itself applies the same
pattern with :func:`shared_unzip_dir`, :func:`keep_loaded` (``fmu.dll._name``),
:func:`instance_opened` after ``fmi2Instantiate`` and :func:`instance_freed` after
``fmi2FreeInstance``.

Teardown pattern (pythonfmu 0.7.0, fmpy 0.3.32, Linux), and why
-----------------------------------------------------------------
* pythonfmu's ``libpythonfmu-export.so`` carries ``STB_GNU_UNIQUE`` symbols, so glibc never
  unloads it: fmpy's ``freeInstance()`` -> ``dlclose`` is a no-op (fmpy #147 does not bite),
  but every *new unzip directory* maps one more copy of the library, each with its own
  static state. :func:`open_slave` therefore extracts each FMU file once per process
  (cached by path, size and mtime) and reuses that directory for every instance.
* At process exit the library's ELF destructor calls ``finalizePythonInterpreter()``,
  which resets a ``std::shared_ptr`` that the C++ exit handlers have already destroyed
  (PythonFMU #229: invalid read, occasionally ``free(): corrupted unsorted chunks``).
  This module keeps one handle on each loaded library and calls its exported
  ``finalizePythonInterpreter()`` from a Python ``atexit`` hook, while everything is still
  alive; the late call then finds an empty pointer and does nothing.
* Each ``fmi2Instantiate`` inserts the resources folder into ``sys.path``;
  :func:`close_slave` removes it when the last instance of that unzip directory is freed.
* A failed instance (``fmi2Error`` or ``fmi2Fatal``) is freed without calling
  ``fmi2Terminate`` (refused in the error state); after ``fmi2Fatal`` the FMU's loader frees
  only its own record, not pythonfmu's dead instance (whose references pythonfmu's exception
  handler has already released), so freeing is safe either way.

Master side (used by :mod:`iwip_fmu.orchestration.master`): :func:`load_fmu` (the per-process
cache of extracted, loaded FMUs), :func:`interface_of_fmus`, :class:`Instance` with
:func:`instantiate` / :func:`reset_instance` / :func:`terminate_instance` / :func:`free_instance`
(raw FMI calls through fmpy's ``_functions``, one process-wide logger callback dispatched by
``componentEnvironment``) and :func:`before_finalize` for hooks that must run at exit while the
libraries are intact. This is the only module that touches fmpy internals.

Errors: a slave's reported error (bad parameter, non-finite input, wrong step size) makes
the call return ``fmi2Error`` (the native loader of every built FMU, see
:mod:`iwip_fmu.slave.fmi2`); fmpy raises ``fmpy.fmi1.FMICallException`` (``.function``,
``.status == 3``). The slave's message (``"<Model> '<instance>': parameter 'i2' must be
finite and > 0, got -1.0"``) reaches the logger with status 3, category ``logStatusError``,
and is collected in ``slave.messages`` (error and warning messages also with
``logging_on=False``; the others only with it). An unexpected Python exception in the
slave is ``fmi2Fatal`` (``.status == 4``, message ``"Fatal py exception encountered: ..."``).
"""

from __future__ import annotations

import atexit
import ctypes
import os
import sys
import threading
from collections import Counter, deque
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    defaultCallbacks,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2CoSimulation,
    fmi2False,
    fmi2Integer,
    fmi2Real,
    fmi2String,
    fmi2True,
    fmi2ValueReference,
)

from iwip_fmu.errors import IwipError

__all__ = [
    "Slave",
    "open_slave",
    "close_slave",
    "opened",
    "FMICallException",
    "STATUS",
    "shared_unzip_dir",
    "keep_loaded",
    "instance_opened",
    "instance_freed",
    "OK",
    "WARNING",
    "DISCARD",
    "ERROR",
    "FATAL",
    "PENDING",
    "STATUS_NAMES",
    "CosimError",
    "FmuLoadError",
    "VarInfo",
    "LoadedFMU",
    "load_fmu",
    "interface_of_fmus",
    "Instance",
    "instantiate",
    "reset_instance",
    "terminate_instance",
    "free_instance",
    "before_finalize",
    "setter_of",
    "set_args",
    "Interface",
]

#: FMI 2 status codes -> names.
STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
#: FMI 2 status codes, and their names as in ``fmi2Error``.
OK, WARNING, DISCARD, ERROR, FATAL, PENDING = range(6)
STATUS_NAMES = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


class CosimError(IwipError):
    """An FMU failed during the run: the message names the instance, the FMI call and the time."""


class FmuLoadError(IwipError):
    """A ``.fmu`` is missing, corrupt or not a co-simulation FMU 2.0 (before any step)."""


_lock = threading.Lock()
_extracted: dict[tuple[str, int, int], str] = {}  # (fmu path, size, mtime_ns) -> unzip dir
_libraries: dict[str, ctypes.CDLL] = {}  # library path -> handle kept until exit
_live: Counter[str] = Counter()  # unzip dir -> live instances


@dataclass(eq=False)
class Slave:
    """One instantiated FMU.

    Attributes
    ----------
    name : str
        Instance name.
    fmu : fmpy.fmi2.FMU2Slave
        The fmpy object; call FMI functions on it directly.
    model_description : fmpy.model_description.ModelDescription
    vr : dict
        Variable name -> value reference (from the model description).
    types : dict
        Variable name -> ``"Real"``, ``"Integer"`` or ``"Boolean"``.
    messages : list of (status, category, message)
        Log messages of this instance (status as int, texts decoded).
    state : str
        ``"instantiated"``, ``"initialized"``, ``"failed"`` or ``"freed"``.
    """

    name: str
    fmu: FMU2Slave
    model_description: object
    vr: dict[str, int]
    types: dict[str, str]
    unzip_dir: str
    messages: list[tuple[int, str, str]] = field(default_factory=list)
    state: str = "instantiated"
    _callbacks: object = None

    def set(self, **values: float | int | bool) -> None:
        """Set variables by name (type dispatched from the model description)."""
        real, integer, boolean = [], [], []
        for n, v in values.items():
            {"Real": real, "Integer": integer, "Boolean": boolean}[self.types[n]].append(
                (self.vr[n], v)
            )
        try:
            if real:
                self.fmu.setReal([r for r, _ in real], [float(v) for _, v in real])
            if integer:
                self.fmu.setInteger([r for r, _ in integer], [int(v) for _, v in integer])
            if boolean:
                self.fmu.setBoolean([r for r, _ in boolean], [bool(v) for _, v in boolean])
        except FMICallException:
            self.state = "failed"
            raise

    def get(self, *names: str) -> list:
        """Values of Real variables by name."""
        return self.fmu.getReal([self.vr[n] for n in names])

    def initialize(self, start_time: float = 0.0, **parameters: float | int | bool) -> None:
        """``setupExperiment``, ``enterInitializationMode``, set ``parameters``, ``exitInitializationMode``."""
        try:
            self.fmu.setupExperiment(startTime=start_time)
            self.fmu.enterInitializationMode()
            if parameters:
                self.set(**parameters)
            self.fmu.exitInitializationMode()
        except FMICallException:
            self.state = "failed"
            raise
        self.state = "initialized"

    def do_step(self, t: float, h: float) -> None:
        """``doStep(t, h)``; marks the slave failed if the call fails."""
        try:
            self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        except FMICallException:
            self.state = "failed"
            raise

    def errors(self) -> list[str]:
        """Messages logged with status error or fatal."""
        return [m for s, _, m in self.messages if s >= 3]


_before_finalize: list[Callable[[], None]] = []


def before_finalize(hook: Callable[[], None]) -> None:
    """Run ``hook`` at interpreter exit before the pythonfmu libraries are finalised (e.g. a
    master freeing its idle instances while the libraries are intact); last registered first."""
    _before_finalize.append(hook)


def _finalize_libraries() -> None:
    for hook in reversed(_before_finalize):
        try:
            hook()
        except Exception:  # pragma: no cover
            pass
    # PythonFMU #229: reset the library's interpreter state while the C++ runtime is alive.
    for lib in _libraries.values():
        try:
            lib.finalizePythonInterpreter()
        except Exception:  # pragma: no cover - symbol missing in another pythonfmu version
            pass


atexit.register(_finalize_libraries)


def _unzip_dir(fmu_path: Path) -> str:
    fmu_path = Path(fmu_path)
    st = fmu_path.stat()
    key = (str(fmu_path.resolve()), st.st_size, st.st_mtime_ns)
    with _lock:
        d = _extracted.get(key)
        if d is None or not os.path.isdir(d):
            d = _extracted[key] = extract(str(fmu_path))
    return d


# --- bookkeeping for masters that drive FMU2Slave themselves -------------------------


def shared_unzip_dir(fmu_path: str | os.PathLike) -> str:
    """The process-wide extraction folder of ``fmu_path`` (extracted on first use)."""
    return _unzip_dir(Path(fmu_path))


def keep_loaded(library_path: str) -> None:
    """Keep the FMU library ``library_path`` mapped; finalise its pythonfmu state at exit."""
    with _lock:
        if library_path not in _libraries:
            _libraries[library_path] = ctypes.CDLL(library_path)


def instance_opened(unzip_dir: str) -> None:
    """Count one live instance of ``unzip_dir`` (after ``fmi2Instantiate``)."""
    with _lock:
        _live[str(unzip_dir)] += 1


def instance_freed(unzip_dir: str) -> None:
    """Uncount one instance (after ``fmi2FreeInstance``); drop its resources from ``sys.path`` with the last.

    While other instances of ``unzip_dir`` live (e.g. a master's pool), one entry stays: each
    ``fmi2Instantiate`` inserts another, so the duplicates are dropped here.
    """
    unzip_dir = str(unzip_dir)
    with _lock:
        _live[unzip_dir] -= 1
        res = os.path.normpath(os.path.join(unzip_dir, "resources"))
        if _live[unzip_dir] <= 0:
            del _live[unzip_dir]
            sys.path[:] = [p for p in sys.path if os.path.normpath(p) != res]
        else:
            seen = False
            kept = []
            for p in sys.path:
                if os.path.normpath(p) == res:
                    if seen:
                        continue
                    seen = True
                kept.append(p)
            sys.path[:] = kept


def open_slave(
    fmu_path: str | os.PathLike,
    instance_name: str | None = None,
    *,
    logging_on: bool = True,
    on_message: Callable[[int, str, str], None] | None = None,
) -> Slave:
    """Instantiate the co-simulation FMU ``fmu_path`` and return a :class:`Slave`.

    Parameters
    ----------
    fmu_path : path
        The ``.fmu`` file (extracted once per process and reused).
    instance_name : str, optional
        Defaults to the model identifier.
    logging_on : bool
        ``loggingOn`` of ``fmi2Instantiate``; without it only warnings and errors are forwarded.
    on_message : callable, optional
        Called as ``on_message(status, category, message)`` for every log message, in
        addition to collecting it in ``slave.messages``.
    """
    fmu_path = Path(fmu_path)
    md = read_model_description(str(fmu_path))
    unzip_dir = _unzip_dir(fmu_path)
    ident = md.coSimulation.modelIdentifier
    name = instance_name or ident
    messages: list[tuple[int, str, str]] = []

    def log(component, instance, status, category, message):
        item = (
            int(status),
            (category or b"").decode("utf-8", "replace"),
            (message or b"").decode("utf-8", "replace"),
        )
        messages.append(item)
        if on_message is not None:
            on_message(*item)

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(log)
    callbacks.allocateMemory = defaultCallbacks.allocateMemory
    callbacks.freeMemory = defaultCallbacks.freeMemory
    try:  # format printf-style messages natively, as fmpy does for its default callbacks
        from fmpy.logging import addLoggerProxy

        addLoggerProxy(ctypes.byref(callbacks))
    except Exception:  # pragma: no cover
        pass
    fmu = FMU2Slave(
        guid=md.guid, unzipDirectory=unzip_dir, modelIdentifier=ident, instanceName=name
    )
    keep_loaded(fmu.dll._name)
    fmu.instantiate(callbacks=callbacks, loggingOn=logging_on)
    instance_opened(unzip_dir)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    types = {v.name: v.type for v in md.modelVariables}
    slave = Slave(name, fmu, md, vr, types, unzip_dir, messages, _callbacks=callbacks)
    return slave


def close_slave(slave: Slave) -> None:
    """Terminate (if initialised and not failed) and free ``slave``; idempotent.

    The library stays loaded (see the module docstring); the resources folder leaves
    ``sys.path`` with the last instance of its unzip directory.
    """
    if slave.state == "freed":
        return
    fmu = slave.fmu
    try:
        if slave.state == "initialized":
            try:
                fmu.terminate()
            except FMICallException:
                pass
    finally:
        fmu.fmi2FreeInstance(fmu.component)
        fmu.component = None
        fmu.freeLibrary()  # dlclose: drops fmpy's reference; _libraries keeps the library mapped
        slave.state = "freed"
        instance_freed(slave.unzip_dir)


@contextmanager
def opened(
    fmu_path: str | os.PathLike, instance_name: str | None = None, **kwargs
) -> Iterator[Slave]:
    """``with opened(path) as slave:`` -- :func:`open_slave`, then :func:`close_slave` on exit."""
    slave = open_slave(fmu_path, instance_name, **kwargs)
    try:
        yield slave
    finally:
        close_slave(slave)


# --- the master side: loaded FMUs, raw instances ---------------------------------------


@dataclass(frozen=True)
class VarInfo:
    """What the scenario checks need to know about an FMU variable."""

    causality: str  # parameter, input, output, local, calculatedParameter, independent
    variability: str  # constant, fixed, tunable, discrete, continuous
    type: str  # Real, Integer, Boolean, String, Enumeration


#: ``{component: {variable: VarInfo}}``
Interface = dict[str, dict[str, VarInfo]]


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
        """``{variable: VarInfo}`` from the modelDescription."""
        return {n: VarInfo(v.causality, v.variability, v.type) for n, v in self.variables.items()}

    def feedthrough(self) -> dict[str, set[str] | None]:
        """``{output: inputs it depends on}`` (None = all, attribute missing)."""
        md = self.model_description
        deps: dict[str, set[str] | None] = {}
        for u in md.outputs:
            deps[u.variable.name] = (
                None if u.dependencies is None else {v.name for v in u.dependencies}
            )
        for n, v in self.variables.items():
            if v.causality == "output" and n not in deps:
                deps[n] = None
        return deps

    def is_current(self) -> bool:
        """The file still has the size and mtime it was loaded with."""
        try:
            st = self.path.stat()
        except OSError:
            return False
        return (st.st_size, st.st_mtime_ns) == self.stamp


_FMU_CACHE: dict[Path, LoadedFMU] = {}


def load_fmu(path: str | Path, component: str = "") -> LoadedFMU:
    """Read, extract and load an FMU (cached while its size and mtime do not change).

    One extraction per file and process (:func:`shared_unzip_dir`): every new unzip folder
    would map one more copy of pythonfmu's library with its own static state. Raises
    :class:`FmuLoadError` naming the component and file.
    """
    p = Path(path).resolve()
    who = f"{component}: " if component else ""
    if not p.is_file():
        raise FmuLoadError(
            f"{who}{p}: FMU not found (build the FMUs with `iwip-fmu build` or pass --fmu-dir)"
        )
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
        raise FmuLoadError(
            f"{who}{p}: not an FMI 2.0 co-simulation FMU (fmiVersion {md.fmiVersion})"
        )
    try:
        unzip = Path(shared_unzip_dir(p))
        slave = FMU2Slave(
            guid=md.guid,
            unzipDirectory=str(unzip),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=component or None,
        )
        keep_loaded(
            slave.dll._name
        )  # keep the library mapped and finalise it at exit (PythonFMU #229)
    except Exception as e:
        raise FmuLoadError(f"{who}{p}: cannot extract or load the FMU's library: {e}") from None
    lf = LoadedFMU(p, md, unzip, slave, {v.name: v for v in md.modelVariables}, stamp)
    _FMU_CACHE[p] = lf
    return lf


def interface_of_fmus(sources: Mapping[str, str | Path]) -> Interface:
    """``{component: {variable: VarInfo}}`` from the modelDescriptions of ``{component: .fmu path}``."""
    return {c: load_fmu(p, c).interface() for c, p in sources.items()}


# One process-wide logger callback, dispatched by componentEnvironment (a per-instance id):
# fmpy's native proxy (fmpy.logging.addLoggerProxy) keeps a single static Python target, so
# per-instance Python loggers behind it overwrite each other (and a freed one would be
# called). pythonfmu passes its messages preformatted, so no proxy is needed.
LOGS: dict[int, deque] = {}
_NEXT_ENV = [1]
_CALLBACKS: list = []  # the ctypes callback objects, alive for the process


def _log_callback(env, instance, status, category, message):  # pragma: no cover - called from C
    try:
        msg = message.decode("utf-8", "replace") if message else ""
        q = LOGS.get(env or 0)
        if q is not None:
            q.append((status, msg))
    except Exception:
        pass


def _make_callbacks():
    """Callbacks struct with a fresh componentEnvironment id and its log queue."""
    if not _CALLBACKS:
        _CALLBACKS.extend(
            [
                fmi2CallbackLoggerTYPE(_log_callback),
                fmi2CallbackAllocateMemoryTYPE(calloc),
                fmi2CallbackFreeMemoryTYPE(free),
            ]
        )
    cb = fmi2CallbackFunctions()
    cb.logger, cb.allocateMemory, cb.freeMemory = _CALLBACKS
    env = _NEXT_ENV[0]
    _NEXT_ENV[0] += 1
    cb.componentEnvironment = env
    q: deque = deque(maxlen=50)
    LOGS[env] = q
    return cb, env, q


class Instance:
    """One instantiated FMU (raw ``fmi2Component``), its log and the master's prebuilt buffers.

    ``doStep``, ``getReal`` and ``setReal`` are the FMU's ctypes functions (called with
    ``component`` first); the buffer slots (``in_vr`` ... ``out_offset``) are filled by the
    master's run. ``log`` holds the last 50 ``(status, message)`` of this instance.
    """

    __slots__ = (
        "name",
        "fmu",
        "component",
        "callbacks",
        "env",
        "log",
        "doStep",
        "getReal",
        "setReal",
        "in_vr",
        "in_buf",
        "n_in",
        "out_vr",
        "out_view",
        "n_out",
        "gather",
        "out_names",
        "out_offset",
        "initialized",
        "fatal",
        "failed",
    )

    def __init__(self, name: str = "", fmu: LoadedFMU | None = None):
        self.name, self.fmu, self.component = name, fmu, None
        self.initialized = self.fatal = self.failed = False
        self.log: Any = deque(maxlen=50)

    def last_log(self) -> str:
        """The most recent Error message (else Warning-or-worse, else any), first line only.

        pythonfmu reports a Python exception as fmi2Fatal with a traceback; the adapters
        log their own one-line message with status Error just before, which is preferred.
        """
        for want in (lambda s: s == ERROR, lambda s: s >= WARNING, lambda s: True):
            msgs = [m for s, m in self.log if want(s) and m.strip()]
            if msgs:
                return msgs[-1].strip().splitlines()[0]
        return ""

    def call(self, function: str, *args) -> int:
        """``function(component, *args)`` (e.g. ``"fmi2SetupExperiment"``); the FMI status."""
        return self.fmu.slave._functions[function](self.component, *args)

    def set_value(self, var: str, value: Any) -> int:
        """Set one variable by name (type from the modelDescription, see :func:`setter_of`); the FMI status."""
        v = self.fmu.variables[var]
        return self.call(setter_of(v.type), *set_args(v, value))


def setter_of(vartype: str) -> str:
    """The FMI function setting a variable of ``vartype`` (``"Real"`` -> ``"fmi2SetReal"``, ...)."""
    return {
        "Real": "fmi2SetReal",
        "Integer": "fmi2SetInteger",
        "Enumeration": "fmi2SetInteger",
        "Boolean": "fmi2SetBoolean",
    }.get(vartype, "fmi2SetString")


def set_args(v: Any, value: Any) -> tuple:
    """``(vr, 1, values)`` for the :func:`setter_of` call setting the ScalarVariable ``v`` to ``value``."""
    vr = (fmi2ValueReference * 1)(v.valueReference)
    if v.type == "Real":
        return vr, 1, (fmi2Real * 1)(float(value))
    if v.type in ("Integer", "Enumeration"):
        return vr, 1, (fmi2Integer * 1)(int(value))
    if v.type == "Boolean":
        return vr, 1, (fmi2Boolean * 1)(1 if value else 0)
    return vr, 1, (fmi2String * 1)(str(value).encode())


def instantiate(f: LoadedFMU, name: str) -> Instance:
    """fmi2Instantiate ``f`` as ``name`` (co-simulation, loggingOn, the dispatching logger).

    Raises :class:`CosimError` naming the instance, the file and the FMU's last log message.
    """
    inst = Instance(name, f)
    inst.callbacks, inst.env, inst.log = _make_callbacks()
    rl = Path(f.unzip_dir, "resources").as_uri()
    fn = f.slave._functions
    try:
        c = fn["fmi2Instantiate"](
            name.encode(),
            fmi2CoSimulation,
            f.model_description.guid.encode(),
            rl.encode(),
            ctypes.byref(inst.callbacks),
            fmi2False,
            fmi2True,
        )
    except Exception as e:
        c, _ = None, inst.log.append((FATAL, f"{type(e).__name__}: {e}"))
    if not c:
        LOGS.pop(inst.env, None)
        m = inst.last_log()
        raise CosimError(f"{name}: fmi2Instantiate failed ({f.path.name}){': ' + m if m else ''}")
    inst.component = c
    instance_opened(str(f.unzip_dir))
    inst.doStep, inst.getReal, inst.setReal = fn["fmi2DoStep"], fn["fmi2GetReal"], fn["fmi2SetReal"]
    return inst


def reset_instance(inst: Instance) -> bool:
    """fmi2Reset for reuse (log cleared, flags reset); False if the FMU refused."""
    inst.log.clear()
    try:
        st = inst.call("fmi2Reset")
    except Exception:
        st = ERROR
    if st in (OK, WARNING):
        inst.initialized = inst.fatal = inst.failed = False
        return True
    return False


def terminate_instance(inst: Instance) -> bool:
    """fmi2Terminate if initialised (the instance stays allocated); False if the call failed."""
    st = ERROR
    try:
        st = inst.call("fmi2Terminate") if inst.initialized else OK
    except Exception:
        pass
    inst.initialized = False
    return st in (OK, WARNING)


def free_instance(inst: Instance) -> None:
    """fmi2Terminate (if initialised and not failed) and fmi2FreeInstance, never dlclose.

    A fatal pythonfmu instance is freed without fmi2Terminate: the IWIP slaves keep the
    references pythonfmu releases twice (iwip_fmu.slave.fmi2), so freeing is safe. The
    resources folder each fmi2Instantiate puts on sys.path leaves it with the last
    instance of its unzip folder (:func:`instance_freed`).
    """
    if inst.component is None:
        return
    try:
        if inst.initialized and not inst.fatal:
            inst.call("fmi2Terminate")
    except Exception:
        pass
    try:
        inst.call("fmi2FreeInstance")
    except Exception:
        pass
    inst.component = None
    LOGS.pop(inst.env, None)
    instance_freed(str(inst.fmu.unzip_dir))
