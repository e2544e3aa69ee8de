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

Errors: a slave's reported error (bad parameter, non-finite input, wrong step size) makes
the call return ``fmi2Error`` (the native loader of every built FMU, see
:mod:`iwip_fmu.fmu.adapter`); fmpy raises ``fmpy.fmi1.FMICallException`` (``.function``,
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
from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

__all__ = [
    "Slave", "open_slave", "close_slave", "opened", "FMICallException", "STATUS",
    "shared_unzip_dir", "keep_loaded", "instance_opened", "instance_freed",
]

#: FMI 2 status codes -> names.
STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")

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
            {"Real": real, "Integer": integer, "Boolean": boolean}[self.types[n]].append((self.vr[n], v))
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


def _finalize_libraries() -> None:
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
        item = (int(status), (category or b"").decode("utf-8", "replace"), (message or b"").decode("utf-8", "replace"))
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
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip_dir, modelIdentifier=ident, instanceName=name)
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
def opened(fmu_path: str | os.PathLike, instance_name: str | None = None, **kwargs) -> Iterator[Slave]:
    """``with opened(path) as slave:`` -- :func:`open_slave`, then :func:`close_slave` on exit."""
    slave = open_slave(fmu_path, instance_name, **kwargs)
    try:
        yield slave
    finally:
        close_slave(slave)
