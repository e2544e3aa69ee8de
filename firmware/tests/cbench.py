"""Start the C bench (firmware/build/iwip-bench) like ``iwip-fmu bench``: a ``BenchProcess`` subclass.

Used by the tests (``fwbuild.py``) and ``benchmarks/realtime_pacing.py --bench c``; no pytest here.
"""

from __future__ import annotations

import subprocess
import threading
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parents[1]
BENCH = FIRMWARE / "build" / "iwip-bench"


def build(target: str = "build/iwip-bench") -> Path:
    """``make -C firmware TARGET``; raises ``RuntimeError`` with the compiler output on failure."""
    r = subprocess.run(["make", "-C", str(FIRMWARE), target], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(
            f"make -C firmware {target} failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
        )
    return FIRMWARE / target


def c_bench_class(exe: Path = BENCH):
    """A :class:`iwip_fmu.gateway.benchproc.BenchProcess` that runs the C bench ``exe`` instead of ``iwip-fmu bench``.

    Same command line (``--port 0 --key-file KEY ARGS...``), same ready line, same exit counts.
    """
    from iwip_fmu.gateway.benchproc import BenchProcess

    class CBenchProcess(BenchProcess):
        started = 0  #: C benches started through this class

        def __init__(self, key_file, *args: str, ready_timeout: float = 15.0, entry=None):
            type(self).started += 1
            self.cmd = [str(exe), "--port", "0", "--key-file", str(key_file), *args]
            self.proc = subprocess.Popen(
                self.cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
            )
            self.stderr_lines: list[str] = []
            self._err = threading.Thread(target=self._drain_err, daemon=True)
            self._err.start()
            self.port = self._wait_ready(ready_timeout)
            self.host = "127.0.0.1"

    CBenchProcess.__name__ = CBenchProcess.__qualname__ = f"CBenchProcess[{exe.name}]"
    return CBenchProcess
