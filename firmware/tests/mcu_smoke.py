"""Smoke run of the mps2 firmware image in qemu-system-arm (``make -C firmware mcu-check``): boot,
ask for the ready line, send one frame of each bad kind and a garbage datagram, ask for the counts;
every bad frame must be counted under its reason and the datagram refused by the bench core.

    python3 firmware/tests/mcu_smoke.py [--qemu qemu-system-arm] [--image build/mps2/iwip-bench.elf]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parents[1] / "src"))
import mcubench  # noqa: E402

from iwip_fmu.gateway import serial_bridge as SB  # noqa: E402


def exchange(
    s: socket.socket, dec: SB.FrameDecoder, frame: bytes, prefix: str, timeout: float
) -> str:
    """Send ``frame`` (again every 0.5 s) until a LOG line starting with ``prefix`` comes back."""
    deadline = time.monotonic() + timeout
    s.sendall(frame)
    while time.monotonic() < deadline:
        try:
            data = s.recv(4096)
        except TimeoutError:
            s.sendall(frame)
            continue
        if not data:
            raise SystemExit("mcu smoke: the board closed its serial port")
        for p in dec.feed(data):
            if p[0] == SB.KIND_LOG and p[1:].decode().startswith(prefix):
                return p[1:].decode()
    raise SystemExit(f"mcu smoke: no '{prefix}' line from the board within {timeout} s")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--qemu", default=mcubench.QEMU)
    ap.add_argument("--image", default=str(mcubench.IMAGE))
    ap.add_argument("--timeout", type=float, default=30.0)
    a = ap.parse_args()
    t0 = time.monotonic()
    board = mcubench.Board(os.urandom(32), "--mode", "lockstep", image=Path(a.image), qemu=a.qemu)
    try:
        deadline = time.monotonic() + a.timeout
        while True:
            try:
                s = socket.create_connection(("127.0.0.1", board.serial_port), 1)
                break
            except OSError:
                if time.monotonic() > deadline or board.proc.poll() is not None:
                    raise SystemExit(
                        f"mcu smoke: cannot reach the board: {''.join(board.output)[-500:]}"
                    ) from None
                time.sleep(0.05)
        with s:
            s.settimeout(0.5)
            dec = SB.FrameDecoder()
            ready = exchange(s, dec, SB.encode_frame(SB.KIND_INFO), "bench: ready ", a.timeout)
            good = SB.encode_frame(SB.KIND_DATAGRAM, bytes((6,)) + bytes(6) + b"XW" + bytes(30))
            bad = {
                "truncated": bytes((SB.END, 1, 2, SB.END)),
                "bad_escape": good[:8] + bytes((SB.ESC, 0x41)) + good[8:],
                "bad_crc": good[:-3] + bytes(((good[-3] ^ 0x10) & 0x7F,)) + good[-2:],
                "overlong": bytes((SB.END,)) + b"A" * (SB.FRAME_MAX + 1) + bytes((SB.END,)),
            }
            s.sendall(b"".join(bad.values()) + good)
            line = exchange(s, dec, SB.encode_frame(SB.KIND_COUNTS), "bench: counts ", a.timeout)
        counts = json.loads(line[len("bench: counts ") :])
    finally:
        board.close()
    problems = [k for k in bad if counts.get(f"serial.dropped.{k}") != 1]
    if counts.get("rejected.bad_magic") != 1:
        problems.append("rejected.bad_magic")
    if problems:
        print(f"mcu smoke: FAILED {problems}: {counts}", file=sys.stderr)
        return 1
    print(f"mcu smoke: ok in {time.monotonic() - t0:.1f} s: {ready}; {counts}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
