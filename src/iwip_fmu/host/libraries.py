"""The process-wide state of the loaded pythonfmu libraries (FMI 2.0 and 3.0 alike): one
extraction per FMU file, a handle on each library kept until exit and finalised then, the
live instances and their ``sys.path`` entries, and the per-instance log queues.

Why (pythonfmu 0.7.0 / pythonfmu3, fmpy 0.3.x, Linux)
-----------------------------------------------------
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

Logging: one process-wide logger callback per FMI version (in :mod:`~iwip_fmu.host.fmi2`, :mod:`~iwip_fmu.host.fmi3`),
dispatched by the instance's environment id into :data:`LOGS` (:func:`new_log`); fmpy's
native proxy keeps a single static Python target, so per-instance Python loggers behind it
would overwrite each other.
"""

from __future__ import annotations

import atexit
import ctypes
import os
import sys
import threading
from collections import Counter, deque
from collections.abc import Callable
from pathlib import Path

from fmpy import extract

__all__ = [
    "shared_unzip_dir",
    "keep_loaded",
    "instance_opened",
    "instance_freed",
    "before_finalize",
    "LOGS",
    "new_log",
    "log_message",
]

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
    """Uncount one instance (after freeing it) and take its resources entry off ``sys.path``.

    pythonfmu inserts the resources folder once per instantiation and never removes it; one
    entry per freed instance goes, so another live instance of ``unzip_dir`` keeps its own,
    also one that a third-party host in this process opened outside this count.
    """
    unzip_dir = str(unzip_dir)
    with _lock:
        _live[unzip_dir] -= 1
        if _live[unzip_dir] <= 0:
            del _live[unzip_dir]
        res = os.path.normpath(os.path.join(unzip_dir, "resources"))
        for i, p in enumerate(sys.path):
            if os.path.normpath(p) == res:
                del sys.path[i]
                break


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
