"""Load pythonfmu FMUs (FMI 2.0 and 3.0) into one long-lived process, safely: one extraction
cache, one library registry finalised at exit, one log dispatch, one :func:`load_fmu`.

Teardown pattern (pythonfmu 0.7.0 / pythonfmu3, fmpy 0.3.x, Linux), and why
-------------------------------------------------------------------------
* pythonfmu's export library carries ``STB_GNU_UNIQUE`` symbols, so glibc never unloads it:
  fmpy's ``freeInstance()`` -> ``dlclose`` is a no-op (fmpy #147 does not bite), but every
  *new unzip directory* maps one more copy of the library, each with its own static state.
  Each FMU file is therefore extracted once per process (cached by path, size and mtime)
  and that directory is reused for every instance (:func:`shared_unzip_dir`).
* At process exit the library's ELF destructor calls ``finalizePythonInterpreter()``, which
  resets a ``std::shared_ptr`` that the C++ exit handlers have already destroyed (PythonFMU
  #229: invalid read, occasionally ``free(): corrupted unsorted chunks``). One handle on each
  loaded library is kept (:func:`keep_loaded`) and its ``finalizePythonInterpreter()`` is called
  from an ``atexit`` hook while everything is still alive; the late call then does nothing.
  Hooks that must run before that (a master freeing its pool) use :func:`before_finalize`.
* Each instantiation inserts the resources folder into ``sys.path``; :func:`instance_freed`
  removes it when the last instance of that unzip directory is freed.

Logging: one process-wide logger callback per FMI version, dispatched by the instance's
environment id into :data:`LOGS` (:func:`new_log`); fmpy's native proxy keeps a single static
Python target, so per-instance Python loggers behind it would overwrite each other.
"""

from __future__ import annotations

import atexit
import ctypes
import os
import sys
import threading
import zipfile
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from iwip_fmu.errors import IwipError
from iwip_fmu.fmi_names import STATUS_NAMES, TYPES2

__all__ = [
    "CosimError",
    "FmuLoadError",
    "OK",
    "WARNING",
    "DISCARD",
    "ERROR",
    "FATAL",
    "PENDING",
    "STATUS",
    "STATUS_NAMES",
    "VarInfo",
    "Interface",
    "Var",
    "LoadedFMU",
    "fmi_version_of",
    "load_fmu",
    "interface_of_fmus",
    "shared_unzip_dir",
    "keep_loaded",
    "instance_opened",
    "instance_freed",
    "before_finalize",
    "LOGS",
    "new_log",
    "log_message",
]

#: FMI status codes -> names (lower case).
STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
#: FMI status codes, as in ``fmi2Error`` / ``fmi3Error``.
OK, WARNING, DISCARD, ERROR, FATAL, PENDING = range(6)


class CosimError(IwipError):
    """An FMU failed during the run: the message names the instance, the FMI call and the time."""


class FmuLoadError(IwipError):
    """A ``.fmu`` is missing, corrupt or not a co-simulation FMU 2.0/3.0 (before any step)."""


_lock = threading.Lock()
_extracted: dict[tuple[str, int, int], str] = {}  # (fmu path, size, mtime_ns) -> unzip dir
_libraries: dict[str, ctypes.CDLL] = {}  # library path -> handle kept until exit
_live: Counter[str] = Counter()  # unzip dir -> live instances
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


def shared_unzip_dir(fmu_path: str | os.PathLike) -> str:
    """The process-wide extraction folder of ``fmu_path`` (extracted on first use)."""
    fmu_path = Path(fmu_path)
    st = fmu_path.stat()
    key = (str(fmu_path.resolve()), st.st_size, st.st_mtime_ns)
    with _lock:
        d = _extracted.get(key)
        if d is None or not os.path.isdir(d):
            d = _extracted[key] = extract(str(fmu_path))
    return d


def keep_loaded(library_path: str) -> None:
    """Keep the FMU library ``library_path`` mapped; finalise its pythonfmu state at exit."""
    with _lock:
        if library_path not in _libraries:
            _libraries[library_path] = ctypes.CDLL(library_path)


def instance_opened(unzip_dir: str) -> None:
    """Count one live instance of ``unzip_dir`` (after the instantiation call)."""
    with _lock:
        _live[str(unzip_dir)] += 1


def instance_freed(unzip_dir: str) -> None:
    """Uncount one instance (after freeing it); drop its resources from ``sys.path`` with the last.

    While other instances of ``unzip_dir`` live (e.g. a master's pool), one entry stays: each
    instantiation inserts another, so the duplicates are dropped here.
    """
    unzip_dir = str(unzip_dir)
    with _lock:
        _live[unzip_dir] -= 1
        res = os.path.normpath(os.path.join(unzip_dir, "resources"))
        last = _live[unzip_dir] <= 0
        if last:
            del _live[unzip_dir]
        kept, seen = [], False
        for p in sys.path:
            if os.path.normpath(p) == res:
                if last or seen:
                    continue
                seen = True
            kept.append(p)
        sys.path[:] = kept


@dataclass(frozen=True)
class VarInfo:
    """What the scenario checks need to know about an FMU variable."""

    causality: str  # parameter, input, output, local, calculatedParameter, independent
    variability: str  # constant, fixed, tunable, discrete, continuous
    type: str  # Real, Integer, Boolean, String, Enumeration


#: ``{component: {variable: VarInfo}}``
Interface = dict[str, dict[str, VarInfo]]


@dataclass(frozen=True)
class Var:
    """An FMI 3.0 variable as the master sees it: ``type`` in FMI 2.0's names
    (:data:`iwip_fmu.fmi_names.TYPES2`), ``fmi_type`` as the modelDescription has it."""

    name: str
    valueReference: int
    causality: str
    variability: str
    type: str
    start: Any
    fmi_type: str


@dataclass
class LoadedFMU:
    """An extracted FMU with its library loaded (cached per file for the process).

    ``slave`` is fmpy's ``FMU2Slave`` / ``FMU3Slave``, library loaded, not instantiated through
    fmpy; ``variables`` maps names to fmpy's FMI 2.0 ScalarVariables or to :class:`Var`.
    """

    path: Path
    model_description: Any
    unzip_dir: Path
    slave: Any
    variables: dict[str, Any]
    stamp: tuple
    fmi_major: int = 2

    @property
    def fmi_version(self) -> str:
        """``"2.0"`` or ``"3.0"``."""
        return f"{self.fmi_major}.0"

    def interface(self) -> dict[str, VarInfo]:
        """``{variable: VarInfo}`` from the modelDescription."""
        return {n: VarInfo(v.causality, v.variability, v.type) for n, v in self.variables.items()}

    def feedthrough(self) -> dict[str, set[str] | None]:
        """``{output: inputs it depends on}`` (None = all, attribute missing)."""
        deps: dict[str, set[str] | None] = {}
        for u in self.model_description.outputs:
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


def fmi_version_of(path: str | Path) -> str:
    """``fmiVersion`` of the ``.fmu`` at ``path`` ("" if unreadable)."""
    try:
        with zipfile.ZipFile(path) as zf:
            return ElementTree.fromstring(zf.read("modelDescription.xml")).get("fmiVersion", "")
    except Exception:
        return ""


_CACHE: dict[Path, LoadedFMU] = {}


def load_fmu(path: str | Path, component: str = "") -> LoadedFMU:
    """Read, extract and load an FMI 2.0 or 3.0 co-simulation FMU (cached while its size and
    mtime do not change). Raises :class:`FmuLoadError` naming the component and file."""
    p = Path(path).resolve()
    who = f"{component}: " if component else ""
    if not p.is_file():
        raise FmuLoadError(
            f"{who}{p}: FMU not found (build the FMUs with `iwip-fmu build` or pass --fmu-dir)"
        )
    st = p.stat()
    stamp = (st.st_size, st.st_mtime_ns)
    hit = _CACHE.get(p)
    if hit is not None and hit.stamp == stamp:
        return hit
    major = 3 if fmi_version_of(p).startswith("3.") else 2
    try:
        md = read_model_description(str(p), validate=False)
    except Exception as e:
        raise FmuLoadError(f"{who}{p}: not a readable FMU: {e}") from None
    if major == 3 and md.coSimulation is None:
        raise FmuLoadError(f"{who}{p}: not an FMI 3.0 co-simulation FMU (no CoSimulation element)")
    if major == 2 and (not str(md.fmiVersion).startswith("2.") or md.coSimulation is None):
        raise FmuLoadError(
            f"{who}{p}: not an FMI 2.0 co-simulation FMU (fmiVersion {md.fmiVersion})"
        )
    try:
        unzip = Path(shared_unzip_dir(p))
        slave = (FMU3Slave if major == 3 else FMU2Slave)(
            guid=md.guid,
            unzipDirectory=str(unzip),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=component or None,
        )
        keep_loaded(slave.dll._name)  # mapped until exit, finalised then (PythonFMU #229)
    except Exception as e:
        raise FmuLoadError(f"{who}{p}: cannot extract or load the FMU's library: {e}") from None
    if major == 3:
        variables: dict[str, Any] = {
            v.name: Var(
                v.name,
                v.valueReference,
                v.causality,
                v.variability,
                TYPES2.get(v.type, v.type),
                v.start,
                v.type,
            )
            for v in md.modelVariables
        }
    else:
        variables = {v.name: v for v in md.modelVariables}
    lf = _CACHE[p] = LoadedFMU(p, md, unzip, slave, variables, stamp, major)
    return lf


def interface_of_fmus(sources: Mapping[str, str | Path]) -> Interface:
    """``{component: {variable: VarInfo}}`` from the modelDescriptions of ``{component: .fmu path}``."""
    return {c: load_fmu(p, c).interface() for c, p in sources.items()}


#: ``{environment id: deque of (status, message)}``: the last 50 messages of each live instance.
LOGS: dict[int, deque] = {}
_next_env = [1]


def new_log() -> tuple[int, deque]:
    """A fresh environment id (given to the FMU at instantiation) and its message queue."""
    with _lock:
        env = _next_env[0]
        _next_env[0] += 1
    q: deque = deque(maxlen=50)
    LOGS[env] = q
    return env, q


def log_message(env: int | None, status: int, message: bytes | None) -> None:
    """Queue ``message`` for the instance of environment ``env`` (called from the loggers)."""
    try:
        q = LOGS.get(env or 0)
        if q is not None:
            q.append((status, message.decode("utf-8", "replace") if message else ""))
    except Exception:  # pragma: no cover - never raise into C
        pass
