"""Boot the mps2 firmware image (firmware/build/mps2/iwip-bench.elf) in qemu-system-arm and reach it
through ``iwip-fmu serial-bridge``: a ``BenchProcess`` subclass, so the gateway tests drive the board
exactly as they drive ``iwip-fmu bench`` and the Linux C bench (same flags, ready line, exit counts).

The emulator stands in for the board's provisioning and entropy: the key file's key is written to
the provisioning page by QEMU's generic loader (a real board: the flasher), and a fresh
``--emulator-seed`` from os.urandom goes on the semihosting command line (a real board: its TRNG;
the board build refuses a seed). Used by tests/test_firmware_mcu.py and tests/mcu_smoke.py; no
pytest here.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parents[1]
IMAGE = FIRMWARE / "build" / "mps2" / "iwip-bench.elf"
MACHINE = "mps2-an500"
PROVISION_ADDR = 0x003FF000
QEMU = os.environ.get("QEMU_ARM", "qemu-system-arm")


def provision_record(key: bytes) -> bytes:
    """The provisioning page's record: ``IWIPKEY1`` | u32 length (LE) | key padded to 64 bytes."""
    if not 16 <= len(key) <= 64:
        raise ValueError(f"key of {len(key)} bytes: the board takes 16..64")
    return b"IWIPKEY1" + len(key).to_bytes(4, "little") + key.ljust(64, b"\0")


def free_tcp_port() -> int:
    """A TCP port free on 127.0.0.1 right now (QEMU cannot listen on port 0 and tell)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Board:
    """qemu-system-arm running the image, its UART0 on a TCP server socket on 127.0.0.1."""

    def __init__(
        self,
        key: bytes,
        *args: str,
        image: Path = IMAGE,
        qemu: str = QEMU,
        seed: bytes | None = None,
    ):
        self.tmp = tempfile.mkdtemp(prefix="iwip-mps2-")
        prov = Path(self.tmp) / "provision.bin"
        prov.write_bytes(provision_record(key))
        self.serial_port = free_tcp_port()
        seed = os.urandom(48) if seed is None else seed  # b"": boot without a seed
        cmdline = ["iwip-bench", *args] + (["--emulator-seed", seed.hex()] if seed else [])
        for a in cmdline:
            if "," in a or " " in a:
                raise ValueError(
                    f"board argument {a!r}: no commas or spaces on the semihosting line"
                )
        self.cmd = [
            qemu, "-M", MACHINE, "-nodefaults", "-display", "none", "-monitor", "none", "-net", "none",
            "-serial", f"tcp:127.0.0.1:{self.serial_port},server=on,wait=off,nodelay=on",
            "-kernel", str(image),
            "-device", f"loader,file={prov},addr={PROVISION_ADDR:#x}",
            "-semihosting-config", "enable=on,target=native," + ",".join(f"arg={a}" for a in cmdline),
        ]  # fmt: skip
        self.proc = subprocess.Popen(
            self.cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        self.output: list[str] = []
        self._th = threading.Thread(
            target=lambda: self.output.extend(self.proc.stdout), daemon=True
        )
        self._th.start()

    @property
    def serial(self) -> str:
        """The ``--serial`` argument of the bridge."""
        return f"tcp:127.0.0.1:{self.serial_port}"

    def close(self) -> None:
        """Power off: terminate QEMU, remove the provisioning file."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._th.join(2)
        shutil.rmtree(self.tmp, ignore_errors=True)


def read_key(key_file) -> bytes:
    """The key of a key file (64 hex digits), through the project's loader."""
    from iwip_fmu.gateway.protocol import load_key

    return load_key(key_file)


def mcu_bench_class(image: Path = IMAGE):
    """A :class:`iwip_fmu.gateway.benchproc.BenchProcess` whose bench is the emulated board behind
    ``python -m iwip_fmu.orchestration.cli serial-bridge --udp-port 0`` (flags go to the board)."""
    from iwip_fmu.gateway.benchproc import BenchProcess, pythonpath

    class McuBenchProcess(BenchProcess):
        started = 0  #: boards booted through this class

        def __init__(self, key_file, *args: str, ready_timeout: float = 30.0, entry=None):
            type(self).started += 1
            self.board = Board(read_key(key_file), *args, image=image)
            self.cmd = [
                sys.executable, "-u", "-m", "iwip_fmu.orchestration.cli", "serial-bridge",
                "--udp-port", "0", "--serial", self.board.serial, "--ready-timeout", str(ready_timeout),
            ]  # fmt: skip
            env = dict(os.environ, PYTHONPATH=pythonpath())
            self.proc = subprocess.Popen(
                self.cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
            )
            self.stderr_lines: list[str] = []
            self._err = threading.Thread(target=self._drain_err, daemon=True)
            self._err.start()
            try:
                self.port = self._wait_ready(ready_timeout + 5)
            except RuntimeError as e:
                self.board.close()
                raise RuntimeError(f"{e}; qemu: {''.join(self.board.output)[-1000:]}") from None
            self.host = "127.0.0.1"

        def stop(self, timeout: float = 10.0) -> dict:
            try:
                return super().stop(timeout)
            finally:
                self.board.close()

        def kill(self) -> None:
            """The dying bench: the board loses power (QEMU killed), the bridge goes too."""
            self.board.proc.kill()
            super().kill()
            self.board.close()

        def __exit__(self, *exc) -> None:
            super().__exit__(*exc)
            self.board.close()

    McuBenchProcess.__name__ = McuBenchProcess.__qualname__ = f"McuBenchProcess[{image.name}]"
    return McuBenchProcess
