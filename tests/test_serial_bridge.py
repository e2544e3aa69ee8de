"""The serial framing and ``iwip-fmu serial-bridge`` in Python, against a fake board (no emulator):
SLIP + CRC-32 frames like firmware/include/iwip/frame.h, every bad frame dropped and counted and the
decoder resynchronised, the relay UDP <-> frame with the peer address, replies only to known peers,
an oversized datagram cut (still oversized for the bench), a pty as the serial device (raw termios,
the path a real board on /dev/ttyACM0 takes), and the command line's errors.
"""

from __future__ import annotations

import binascii
import os
import random
import socket
import subprocess
import sys
import threading
import time

import pytest

from iwip_fmu.errors import ParameterError
from iwip_fmu.gateway import serial_bridge as SB

pytestmark = [pytest.mark.network]


def test_frame_round_trip_and_layout():
    """kind || body || crc32le, SLIP-escaped between two ENDs; decoded back in any chunking."""
    rng = random.Random(26)
    dec = SB.FrameDecoder()
    frames, want = b"", []
    for n in (0, 1, 5, 60, 212, 1000, SB.FRAME_MAX - SB.FRAME_CRC - 1):
        body = (
            bytes((SB.END, SB.ESC)) + rng.randbytes(max(0, n - 2)) if n >= 2 else rng.randbytes(n)
        )
        f = SB.encode_frame(SB.KIND_DATAGRAM, body)
        assert f[0] == f[-1] == SB.END and SB.END not in f[1:-1]
        raw = (
            f[1:-1]
            .replace(bytes((SB.ESC, SB.ESC_END)), b"\x00END")
            .replace(bytes((SB.ESC, SB.ESC_ESC)), b"\x00ESC")
        )
        assert SB.ESC not in raw
        frames += f
        want.append(bytes((SB.KIND_DATAGRAM,)) + body)
    got = []
    i = 0
    while i < len(frames):  # random chunks: a frame split anywhere, even inside an escape
        k = rng.randrange(1, 50)
        got += dec.feed(frames[i : i + k])
        i += k
    assert got == want and dec.counts["frames"] == len(want)
    assert sum(v for k, v in dec.counts.items() if k != "frames") == 0
    p = bytes((SB.KIND_INFO,))
    assert SB.encode_frame(SB.KIND_INFO) == bytes(
        (SB.END, SB.KIND_INFO, *binascii.crc32(p).to_bytes(4, "little"), SB.END)
    )
    with pytest.raises(ParameterError, match="exceeds"):
        SB.encode_frame(SB.KIND_DATAGRAM, bytes(SB.FRAME_MAX - SB.FRAME_CRC))


@pytest.mark.parametrize(
    "bad, reason",
    [
        (bytes((SB.END, 1, 2, 3, SB.END)), "truncated"),
        (bytes((SB.END,)) + b"A" * (SB.FRAME_MAX + 1) + bytes((SB.END,)), "overlong"),
        (bytes((SB.END, 1, SB.ESC, 0x41, 2, 3, 4, 5, SB.END)), "bad_escape"),
        (bytes((SB.END, 1, 2, 3, 4, 5, 6, SB.ESC, SB.END)), "bad_escape"),
        (SB.encode_frame(1, b"hello")[:-2] + b"\x00" + bytes((SB.END,)), "bad_crc"),
    ],
)
def test_bad_frames_are_dropped_counted_and_the_next_frame_decodes(bad, reason):
    """Each kind of broken frame is dropped under its reason, never returned; the stream resyncs."""
    dec = SB.FrameDecoder()
    good = SB.encode_frame(SB.KIND_DATAGRAM, b"\x06" + bytes(6) + b"payload")
    assert dec.feed(bad + good + bytes((SB.END, SB.END))) == [good[1:-5]]
    assert dec.counts[reason] == 1 and dec.counts["frames"] == 1
    assert sum(dec.counts.values()) == 2  # END END (line noise) is not counted


def test_every_single_bit_flip_is_caught():
    """A flipped bit anywhere in a frame: dropped (CRC, escape or length), never a wrong payload."""
    f = bytearray(SB.datagram_frame(("127.0.0.1", 4242), bytes(range(88))))
    for i in range(1, len(f) - 1):
        for b in range(8):
            g = bytearray(f)
            g[i] ^= 1 << b
            dec = SB.FrameDecoder()
            out = dec.feed(bytes(g))
            assert out == [], (i, b)


class FakeBoard:
    """A TCP server standing in for the board's serial port: answers INFO, echoes datagrams."""

    def __init__(self, reply_to=None, extra: bytes = b""):
        self.srv = socket.socket()
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(1)
        self.port = self.srv.getsockname()[1]
        self.reply_to, self.extra = reply_to, extra
        self.got: list[bytes] = []
        self.th = threading.Thread(target=self.run, daemon=True)
        self.th.start()

    def run(self):
        conn, _ = self.srv.accept()
        dec = SB.FrameDecoder()
        with conn:
            conn.settimeout(5)
            while True:
                try:
                    d = conn.recv(4096)
                except OSError:
                    return
                if not d:
                    return
                for p in dec.feed(d):
                    self.got.append(p)
                    if p[0] == SB.KIND_INFO:
                        conn.sendall(
                            self.extra + SB.encode_frame(SB.KIND_LOG, b"bench: ready fake=1")
                        )
                    elif p[0] == SB.KIND_COUNTS:
                        conn.sendall(SB.encode_frame(SB.KIND_LOG, b'bench: counts {"x": 1}'))
                    elif p[0] == SB.KIND_DATAGRAM:
                        alen = p[1]
                        addr = p[2 : 2 + alen] if self.reply_to is None else self.reply_to
                        conn.sendall(
                            SB.encode_frame(
                                SB.KIND_DATAGRAM, bytes((len(addr),)) + addr + p[2 + alen :][::-1]
                            )
                        )


def test_bridge_relays_datagrams_with_the_peer_address_and_counts():
    """UDP -> one frame with the sender's address -> the board's answer -> back to that sender; the
    oversized datagram is cut to MAX_DATAGRAM; a board line that breaks the framing is counted."""
    noise = bytes((SB.END, 1, SB.ESC, 2, SB.END))  # a bad escape in front of the ready line
    board = FakeBoard(extra=noise)
    br = SB.SerialBridge(f"tcp:127.0.0.1:{board.port}", log=lambda line: None)
    try:
        assert br.start(5) == "bench: ready fake=1"
        assert br.ready_message().startswith(f"bench: ready host=127.0.0.1 port={br.port} fake=1")
        u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        u.bind(("127.0.0.1", 0))
        u.settimeout(5)
        u.sendto(b"abc\xc0\xdb", ("127.0.0.1", br.port))
        assert u.recv(100) == b"\xdb\xc0cba"
        u.sendto(bytes(5000), ("127.0.0.1", br.port))
        assert len(u.recv(10000)) == SB.MAX_DATAGRAM
        assert br.board_counts() == {"x": 1}
        dg = [p for p in board.got if p[0] == SB.KIND_DATAGRAM]
        assert SB.decode_addr(dg[0][2:8]) == u.getsockname() and dg[0][8:] == b"abc\xc0\xdb"
        c = br.all_counts()
        assert c["udp_in"] == c["udp_out"] == c["frames_out"] == 2 and c["cut.oversized"] == 1
        assert c["serial.dropped.bad_escape"] == 1
        u.close()
    finally:
        br.stop()


def test_bridge_never_sends_to_a_peer_it_has_not_heard_from():
    """The board names the destination of each datagram; the bridge sends only to UDP peers that
    sent it something (it cannot be made into a datagram cannon)."""
    board = FakeBoard(reply_to=SB.encode_addr(("127.0.0.1", 9)))
    br = SB.SerialBridge(f"tcp:127.0.0.1:{board.port}", log=lambda line: None)
    try:
        br.start(5)
        u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        u.sendto(b"x" * 20, ("127.0.0.1", br.port))
        deadline = time.monotonic() + 5
        while br.counts["dropped.unknown_peer"] == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert br.counts["dropped.unknown_peer"] == 1 and br.counts["udp_out"] == 0
        u.close()
    finally:
        br.stop()


def test_bridge_on_a_pty_like_a_real_board():
    """A serial device path: opened raw (termios, no echo, no CR/LF mapping, 8 bits), the bridge
    talks to whatever is on the other end of the line (here the master side of a pty)."""
    master, slave = os.openpty()
    path = os.ttyname(slave)  # kept open: a pty whose slave side is closed reads EIO on the master
    br = SB.SerialBridge(path, baud=115200, log=lambda line: None)
    result: list[str] = []
    th = threading.Thread(target=lambda: result.append(br.start(5)), daemon=True)
    try:
        th.start()
        dec = SB.FrameDecoder()
        while not dec.feed(os.read(master, 4096)):
            pass
        # every byte value crosses unchanged (raw mode: no \r\n translation, no 7-bit stripping)
        os.write(master, SB.encode_frame(SB.KIND_LOG, b"bench: ready \r\n\x11\x13\x7f"))
        th.join(5)
        assert result == ["bench: ready \r\n\x11\x13\x7f"]
        u = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        u.sendto(bytes(range(256)), ("127.0.0.1", br.port))
        got = []
        while not got:
            got = [p for p in dec.feed(os.read(master, 4096)) if p[0] == SB.KIND_DATAGRAM]
        assert got[0][8:] == bytes(range(256))
        u.close()
    finally:
        br.stop()
        os.close(master)
        os.close(slave)


def _cli(*args: str, timeout: float = 30) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "iwip_fmu.orchestration.cli", "serial-bridge", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_cli_errors_are_one_line(tmp_path):
    """Bad --serial, a file that is not a terminal, nobody listening: one line, exit code 1."""
    for args, msg in [
        (["--serial", "tcp:nohost"], "tcp:HOST:PORT expected"),
        (["--serial", str(tmp_path)], "cannot open --serial"),
        (["--serial", "/dev/null"], "is not a terminal device"),
        (["--serial", "tcp:127.0.0.1:1", "--ready-timeout", "0.3"], "cannot connect"),
        (["--serial", "tcp:127.0.0.1:1", "--udp-port", "70000"], "--udp-port must be in"),
    ]:
        r = _cli(*args)
        assert r.returncode == 1, (args, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert (
            len(lines) == 1 and "iwip-fmu serial-bridge: error:" in lines[0] and msg in lines[0]
        ), (
            args,
            r.stderr,
        )
