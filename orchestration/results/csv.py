"""``results.csv`` written as the run goes: header at open, rows in chunks, flushed.

Formatting floats with ``repr`` costs ~0.45 us a value (~5.5 us a step for 12 columns, a
fifth of a macro step). The *recorder* chooses who does it:

* ``"process"`` -- a formatting child process (``_csvwriter``) on another core; the
  master only pipes raw rows;
* ``"inline"`` -- this process (natively through :func:`iwip_fmu.host.native.format_rows`
  when available, else Python's ``repr``; the same bytes);
* ``"auto"`` -- the child when a core is idle (>= 2 CPUs, 1-minute load average <= CPUs - 1),
  else inline (on a saturated machine the child only competes for the same cores).

Both write the same bytes. A sink falls back in-process when no interpreter can be
started, another thread is writing through the child, or the child fails (then the whole
file is rewritten from the rows in memory); ``CsvSink.mode`` says which one wrote.
:meth:`iwip_fmu.orchestration.results.csv.CsvSink.close` returns once every row is on disk.

The child is process-wide (started lazily, stopped at exit); a forked process never writes
into its parent's child.
"""

from __future__ import annotations

import atexit
import json
import os
import struct
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np

from iwip_fmu.host.native import format_rows as _native_format_rows

__all__ = ["RECORDERS", "CsvSink", "format_rows", "writer_process", "shutdown_writer", "idle_core"]

#: Values of the ``recorder`` option (``"none"``: no results.csv).
RECORDERS = ("auto", "inline", "process", "none")

_HDR = struct.Struct("<BQ")
_CHILD = str(Path(__file__).with_name("_csvwriter.py"))


def format_rows(data: np.ndarray, a: int, b: int) -> str:
    """Rows ``a..b-1`` of ``data`` as CSV lines of ``repr`` floats (natively when available)."""
    s = _native_format_rows(data, a, b)
    if s is not None:
        return s
    fmt = ",".join(["{!r}"] * data.shape[1]) + "\n"
    return (fmt * (b - a)).format(*data[a:b].ravel().tolist())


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


class _Writer:
    """The process-wide formatting child; ``lock`` is held by the one sink using it."""

    proc: subprocess.Popen | None = None
    failed = (
        False  # no interpreter could be started: inline from then on (a dead child is replaced)
    )
    lock = threading.Lock()

    @classmethod
    def get(cls, mode: str) -> subprocess.Popen | None:
        if mode == "inline":
            return None
        p = cls.proc
        if p is not None and p.poll() is None:
            return p
        if cls.failed or not sys.executable or (mode != "process" and not idle_core()):
            return None
        try:
            cls.proc = subprocess.Popen(
                [sys.executable, "-I", _CHILD],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                bufsize=0,
                close_fds=True,
            )
        except OSError:
            cls.failed = True
            return None
        return cls.proc

    @staticmethod
    def send(p: subprocess.Popen, cmd: int, payload) -> None:
        mv = memoryview(payload)
        for buf in (memoryview(_HDR.pack(cmd, mv.nbytes)), mv):
            while buf.nbytes:  # unbuffered pipe: write() may be partial
                n = p.stdin.write(buf)
                buf = buf[n:]


def writer_process() -> subprocess.Popen | None:
    """The formatting child of this process, if one has been started (and not stopped)."""
    return _Writer.proc


def shutdown_writer() -> None:
    """Stop the formatting child (it closes its file first); the next ``"process"`` sink starts a new one."""
    p = _Writer.proc
    _Writer.proc = None
    if p is not None:
        try:
            p.stdin.close()
            p.wait(timeout=10)
        except Exception:  # pragma: no cover
            p.kill()


atexit.register(shutdown_writer)


def _after_fork() -> None:
    # a forked child must not write into its parent's formatting process
    _Writer.proc = None
    _Writer.lock = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork)


class CsvSink:
    """``results.csv`` at ``path`` with ``columns``; ``recorder`` is ``"auto"``, ``"inline"`` or ``"process"``.

    ``mode`` is who formats the rows (``"process"`` or ``"inline"``; a fallback turns it
    into ``"inline"``). :meth:`CsvSink.write` takes rows ``a..b-1`` of the run's row buffer,
    :meth:`CsvSink.close` the buffer and the number of rows written so far (for a fallback rewrite).
    """

    def __init__(
        self, path: str | Path, columns: list[str], recorder: str = "auto", rewind: bool = True
    ):
        if recorder not in ("auto", "inline", "process"):
            raise ValueError(f"recorder must be one of auto, inline, process; got {recorder!r}")
        self.path, self.columns = Path(path), columns
        self.rewind = rewind  # the caller's buffer holds every row (for a fallback rewrite)
        self.header = ",".join(f'"{c}"' for c in columns) + "\n"
        self.proc = None
        self.f = None
        if recorder != "inline" and _Writer.lock.acquire(blocking=False):
            p = _Writer.get(recorder)
            if p is not None:
                try:
                    meta = json.dumps(
                        {
                            "path": str(self.path.resolve()),
                            "ncols": len(columns),
                            "header": self.header,
                        }
                    )
                    _Writer.send(p, 1, meta.encode("utf-8"))
                    self.proc = p
                except OSError:  # the child died: the next sink starts a new one
                    _Writer.proc = None
            if self.proc is None:
                _Writer.lock.release()
        if self.proc is None:
            self._open_inline()
        self.mode = "process" if self.proc is not None else "inline"

    def _open_inline(self) -> None:
        self.f = open(self.path, "w", newline="\n")
        self.f.write(self.header)
        self.f.flush()

    def _write_inline(self, data: np.ndarray, a: int, b: int) -> None:
        self.f.write(format_rows(data, a, b))
        self.f.flush()

    def _fallback(self, data: np.ndarray, upto: int) -> None:
        """The child failed: rewrite everything in-process (only if every row is in ``data``)."""
        p, self.proc = self.proc, None
        self.mode = "inline"
        try:
            p.kill()
        except Exception:
            pass
        _Writer.proc = None
        _Writer.lock.release()
        if not self.rewind:
            raise OSError(
                f"{self.path}: the CSV writer process failed and the rows are streamed, so they "
                "cannot be rewritten (recorder 'inline' formats them in this process)"
            )
        self._open_inline()
        if upto > 0:
            self._write_inline(data, 0, upto)

    def write(self, data: np.ndarray, a: int, b: int) -> None:
        """Append rows ``a..b-1`` of ``data``."""
        if self.proc is not None:
            try:
                _Writer.send(self.proc, 2, memoryview(np.ascontiguousarray(data[a:b])).cast("B"))
                return
            except OSError:
                self._fallback(data, b)
                return
        self._write_inline(data, a, b)

    def close(self, data: np.ndarray, upto: int) -> None:
        """Every row on disk, the file closed; raises OSError if the child reported a write error."""
        if self.proc is not None:
            p = self.proc
            try:
                _Writer.send(p, 3, b"")
                ack = p.stdout.read(1)
                if ack == b"E":
                    msg = p.stdout.readline().decode("utf-8", "replace").strip()
                    self.proc = None
                    _Writer.lock.release()
                    raise OSError(f"{self.path}: writing the results failed: {msg}")
                if ack != b"K":
                    raise OSError("CSV writer process ended")
                self.proc = None
                _Writer.lock.release()
                return
            except OSError:
                if self.proc is None:
                    raise
                self._fallback(data, upto)
        if self.f is not None:
            self.f.close()
            self.f = None
