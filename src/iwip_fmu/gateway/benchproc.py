"""Start ``iwip-fmu bench`` as a real subprocess on 127.0.0.1 and read its exit counts; a UDP relay for fault
injection between a gateway and a bench (tests, benchmarks)."""

from __future__ import annotations

import json
import os
import re
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

_READY = re.compile(r"^bench: ready host=(\S+) port=(\d+)")
_COUNTS = re.compile(r"^bench: counts (\{.*\})\s*$", re.M)


def pythonpath() -> str:
    """PYTHONPATH with this source tree first (works without an installed package)."""
    src = str(Path(__file__).resolve().parents[2])
    root = str(Path(src).parent)
    parts = [src, root] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    return os.pathsep.join(dict.fromkeys(parts))


def default_entry() -> str:
    """The module run as ``python -m`` to start a bench: the ``iwip-fmu`` CLI."""
    return "iwip_fmu.orchestration.cli"


class BenchProcess:
    """``python -m iwip_fmu.orchestration.cli bench --port 0 --key-file KEY ARGS...`` with the port read from its ready line.

    Use as a context manager; :meth:`BenchProcess.stop` sends SIGTERM and returns the parsed exit counts.
    """

    def __init__(
        self,
        key_file: str | os.PathLike,
        *args: str,
        ready_timeout: float = 15.0,
        entry: str | None = None,
    ):
        entry = entry or default_entry()
        cmd = [sys.executable, "-u", "-m", entry]
        if entry == "iwip_fmu.orchestration.cli":
            cmd.append("bench")
        cmd += ["--port", "0", "--key-file", str(key_file), *args]
        env = dict(os.environ, PYTHONPATH=pythonpath())
        self.cmd = cmd
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
        )
        self.stderr_lines: list[str] = []
        self._err = threading.Thread(target=self._drain_err, daemon=True)
        self._err.start()
        self.port = self._wait_ready(ready_timeout)
        self.host = "127.0.0.1"

    def _drain_err(self) -> None:
        for line in self.proc.stderr:
            self.stderr_lines.append(line)

    def _wait_ready(self, timeout: float) -> int:
        result: list[str] = []

        def read():
            result.append(self.proc.stdout.readline())

        t = threading.Thread(target=read, daemon=True)
        t.start()
        t.join(timeout)
        line = result[0] if result else ""
        m = _READY.match(line)
        if not m:
            self.kill()
            raise RuntimeError(
                f"bench did not print its ready line within {timeout} s: {line!r}; "
                f"stderr: {''.join(self.stderr_lines)[-2000:]}"
            )
        return int(m.group(2))

    @property
    def stderr(self) -> str:
        return "".join(self.stderr_lines)

    def stop(self, timeout: float = 10.0) -> dict:
        """SIGTERM, wait, and return the ``bench: counts {...}`` JSON (empty dict if none)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        self._err.join(5)
        m = _COUNTS.search(self.stderr)
        return json.loads(m.group(1)) if m else {}

    def kill(self) -> None:
        """SIGKILL (the "bench dies" fault): no exit log."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(5)

    def __enter__(self) -> BenchProcess:
        return self

    def __exit__(self, *exc) -> None:
        if self.proc.poll() is None:
            self.stop()
        for f in (self.proc.stdout, self.proc.stderr):
            try:
                f.close()
            except Exception:
                pass


class Relay:
    """A UDP relay on 127.0.0.1 between one gateway and a bench, for fault injection in tests.

    The gateway talks to ``127.0.0.1:relay.port``; the bench sees the relay's address as its peer.
    ``c2b(datagram)`` / ``b2c(datagram)`` return the list of datagrams to forward in that direction
    (tamper, duplicate or drop there; a float in the ``b2c`` list is a pause in seconds);
    :meth:`Relay.inject_to_bench` / :meth:`Relay.inject_to_client` send extra datagrams. ``seen_c2b`` /
    ``seen_b2c`` keep every datagram received. :meth:`Relay.close` stops the thread.
    """

    def __init__(self, bench_port: int, c2b=None, b2c=None):
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.back.connect(("127.0.0.1", bench_port))
        self.port = self.front.getsockname()[1]
        self.c2b, self.b2c = c2b or (lambda d: [d]), b2c or (lambda d: [d])
        self.client = None
        self.seen_c2b: list[bytes] = []
        self.seen_b2c: list[bytes] = []
        self._stop = False
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def inject_to_bench(self, d: bytes) -> None:
        self.back.send(d)

    def inject_to_client(self, d: bytes) -> None:
        if self.client is not None:
            self.front.sendto(d, self.client)

    def _run(self):
        while not self._stop:
            r, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for s in r:
                try:
                    d, addr = s.recvfrom(4096)
                except OSError:
                    continue
                if s is self.front:
                    self.client = addr
                    self.seen_c2b.append(d)
                    for x in self.c2b(d):
                        try:
                            self.back.send(x)
                        except OSError:
                            pass
                else:
                    self.seen_b2c.append(d)
                    for x in self.b2c(d):
                        if isinstance(x, float):
                            time.sleep(x)
                        elif self.client is not None:
                            try:
                                self.front.sendto(x, self.client)
                            except OSError:
                                pass

    def close(self):
        self._stop = True
        self._th.join(5)
        self.front.close()
        self.back.close()
