"""Datagrams over a byte stream: the host side of a bench on a serial link (``iwip-fmu serial-bridge``).

A bench on a microcontroller board (``firmware/port/mps2``, or a real board on ``/dev/ttyACM0``)
has a UART, not a UDP socket. The bridge relays every UDP datagram it receives on
``127.0.0.1:udp_port`` (from the HardwareGateway FMU, which is unchanged) to one frame on the
serial link, and every datagram frame from the board back to the UDP peer it names. It never looks
into a datagram and holds no key: it cannot open a session, forge, or change anything the bench
checks (every datagram that changes state is tagged with a key only the gateway and the board
know, docs/gateway-protocol.md); all it can do is what any relay on the path can do, drop or delay.

A datagram longer than a frame carries (:data:`MAX_DATAGRAM`, far over the protocol's largest)
is cut to that length, as a UDP receive into a smaller buffer cuts it; the bench still refuses it
as oversized.

The framing is the firmware's (``firmware/include/iwip/frame.h``): SLIP (RFC 1055) of
``kind || body || crc32le``, a leading and a trailing END, at most :data:`FRAME_MAX` decoded
bytes. A frame that is overlong, badly escaped, truncated or fails its CRC is dropped and counted,
never parsed -- by the board and by :class:`FrameDecoder` here. Kinds: ``KIND_DATAGRAM``
(body = address length, peer address, datagram), ``KIND_INFO`` and ``KIND_COUNTS``
(read-only requests, answered with a ``KIND_LOG`` line ``bench: ready ...`` /
``bench: counts {...}``), ``KIND_LOG`` (a line from the board, no key material).

The serial link is ``tcp:HOST:PORT`` (an emulator's serial port, e.g. ``qemu-system-arm -serial
tcp:127.0.0.1:PORT,server=on,wait=off``), ``unix:PATH``, or a device path opened as a file in raw
mode (termios: 8N1, no flow control, the given baud rate).
"""

from __future__ import annotations

import binascii
import json
import os
import select
import signal
import socket
import sys
import termios
import threading
import time
from collections import OrderedDict
from collections.abc import Callable

from iwip_fmu.errors import IwipError, ParameterError

END, ESC, ESC_END, ESC_ESC = 0xC0, 0xDB, 0xDC, 0xDD
KIND_DATAGRAM, KIND_INFO, KIND_COUNTS, KIND_LOG = 0x01, 0x02, 0x03, 0x10
FRAME_MAX = 2048  #: largest decoded frame (payload + CRC), as IWIP_FRAME_MAX
FRAME_CRC = 4
ADDR_MAX = 16  #: IWIP_ADDR_MAX
MAX_DATAGRAM = FRAME_MAX - FRAME_CRC - 2 - ADDR_MAX  #: largest datagram a frame carries
PEERS_MAX = 64  #: UDP peers remembered; the board may answer only these

_ESCAPE = {END: bytes((ESC, ESC_END)), ESC: bytes((ESC, ESC_ESC))}


_ERR_LOCK = threading.Lock()


def err_line(line: str) -> None:
    """One whole line on stderr (the relay thread and the main thread both write lines)."""
    with _ERR_LOCK:
        sys.stderr.write(line + "\n")
        sys.stderr.flush()


class SerialBridgeError(IwipError):
    """The serial link cannot be opened, or the board does not answer."""


def encode_frame(kind: int, body: bytes = b"") -> bytes:
    """One frame on the wire: END, SLIP-escaped ``kind || body || crc32le``, END."""
    payload = bytes((kind,)) + bytes(body)
    if len(payload) + FRAME_CRC > FRAME_MAX:
        raise ParameterError(
            f"frame payload of {len(payload)} bytes exceeds {FRAME_MAX - FRAME_CRC}"
        )
    payload += binascii.crc32(payload).to_bytes(4, "little")
    out = bytearray((END,))
    for c in payload:
        out += _ESCAPE.get(c, bytes((c,)))
    out.append(END)
    return bytes(out)


class FrameDecoder:
    """SLIP decoder with the firmware's rules; :meth:`FrameDecoder.feed` returns the good payloads (CRC removed).

    ``counts``: ``frames`` accepted; dropped ``overlong`` (over :data:`FRAME_MAX` decoded bytes),
    ``bad_escape`` (ESC followed by anything but ESC_END/ESC_ESC, or right before END),
    ``truncated`` (shorter than kind + CRC), ``bad_crc``. An empty frame (END END) is not counted.
    """

    def __init__(self, limit: int = FRAME_MAX):
        self.limit = limit
        self.counts = dict(frames=0, overlong=0, bad_escape=0, truncated=0, bad_crc=0)
        self._buf = bytearray()
        self._esc = self._bad = self._over = False

    def _end(self) -> bytes | None:
        buf, over, bad = self._buf, self._over, self._bad or self._esc
        self._buf, self._esc, self._bad, self._over = bytearray(), False, False, False
        if over:
            self.counts["overlong"] += 1
        elif bad:
            self.counts["bad_escape"] += 1
        elif not buf:
            return None
        elif len(buf) < 1 + FRAME_CRC:
            self.counts["truncated"] += 1
        elif binascii.crc32(buf[:-FRAME_CRC]) != int.from_bytes(buf[-FRAME_CRC:], "little"):
            self.counts["bad_crc"] += 1
        else:
            self.counts["frames"] += 1
            return bytes(buf[:-FRAME_CRC])
        return None

    def _put(self, c: int) -> None:
        if len(self._buf) < self.limit:
            self._buf.append(c)
        else:
            self._over = True

    def feed(self, data: bytes) -> list[bytes]:
        """Decode the bytes received; the payloads of the frames they complete."""
        out = []
        for c in data:
            if c == END:
                p = self._end()
                if p is not None:
                    out.append(p)
            elif self._over or self._bad:
                continue
            elif self._esc:
                self._esc = False
                if c == ESC_END:
                    self._put(END)
                elif c == ESC_ESC:
                    self._put(ESC)
                else:
                    self._bad = True
            elif c == ESC:
                self._esc = True
            else:
                self._put(c)
        return out


def encode_addr(addr: tuple[str, int]) -> bytes:
    """A UDP peer as the board sees it: IPv4 address and port in network order (6 bytes)."""
    return socket.inet_aton(addr[0]) + addr[1].to_bytes(2, "big")


def decode_addr(b: bytes) -> tuple[str, int] | None:
    """The inverse of :func:`encode_addr`; None if ``b`` is not 6 bytes."""
    if len(b) != 6:
        return None
    return socket.inet_ntoa(b[:4]), int.from_bytes(b[4:], "big")


def datagram_frame(addr: tuple[str, int], datagram: bytes) -> bytes:
    """The frame carrying ``datagram`` from (or to) the UDP peer ``addr``."""
    a = encode_addr(addr)
    return encode_frame(KIND_DATAGRAM, bytes((len(a),)) + a + datagram)


class SerialLink:
    """A byte stream to the board: ``tcp:HOST:PORT``, ``unix:PATH`` or a serial device (raw termios)."""

    def __init__(self, spec: str, baud: int = 115200, timeout: float = 10.0):
        self.spec = spec
        self._sock: socket.socket | None = None
        self._fd: int | None = None
        if spec.startswith("tcp:"):
            host, _, port = spec[4:].rpartition(":")
            if not host or not port.isdigit():
                raise ParameterError(f"--serial tcp:HOST:PORT expected, got {spec!r}")
            self._sock = self._connect(socket.AF_INET, (host, int(port)), timeout)
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        elif spec.startswith("unix:"):
            self._sock = self._connect(socket.AF_UNIX, spec[5:], timeout)
        else:
            self._fd = self._open_tty(spec, baud)

    def _connect(self, family: int, addr, timeout: float) -> socket.socket:
        deadline = time.monotonic() + timeout
        while True:
            s = socket.socket(family, socket.SOCK_STREAM)
            try:
                s.connect(addr)
                s.setblocking(False)
                return s
            except OSError as e:
                s.close()
                if time.monotonic() > deadline:
                    raise SerialBridgeError(f"cannot connect to --serial {self.spec}: {e}") from e
                time.sleep(0.05)

    @staticmethod
    def _open_tty(path: str, baud: int) -> int:
        speed = getattr(termios, f"B{baud}", None)
        if speed is None:
            raise ParameterError(f"--baud {baud} is not a termios speed")
        try:
            fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as e:
            raise SerialBridgeError(f"cannot open --serial {path}: {e.strerror}") from e
        try:
            a = termios.tcgetattr(fd)
        except termios.error as e:
            os.close(fd)
            raise SerialBridgeError(f"--serial {path} is not a terminal device: {e}") from e
        # raw mode (cfmakeraw) 8N1, no flow control, receiver on, modem lines ignored
        a[0] &= ~(termios.IGNBRK | termios.BRKINT | termios.PARMRK | termios.ISTRIP | termios.INLCR)
        a[0] &= ~(termios.IGNCR | termios.ICRNL | termios.IXON | termios.IXOFF | termios.IXANY)
        a[1] &= ~termios.OPOST
        a[2] &= ~(termios.CSIZE | termios.PARENB | termios.CSTOPB | termios.CRTSCTS)
        a[2] |= termios.CS8 | termios.CREAD | termios.CLOCAL
        a[3] &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN)
        a[4] = a[5] = speed
        a[6][termios.VMIN], a[6][termios.VTIME] = 0, 0
        termios.tcsetattr(fd, termios.TCSANOW, a)
        termios.tcflush(fd, termios.TCIOFLUSH)
        return fd

    def fileno(self) -> int:
        """The descriptor to wait on."""
        return self._sock.fileno() if self._sock is not None else self._fd

    def read(self) -> bytes:
        """The bytes available now (b'' if none); raises SerialBridgeError if the link closed."""
        try:
            d = self._sock.recv(65536) if self._sock is not None else os.read(self._fd, 65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as e:
            raise SerialBridgeError(f"serial link {self.spec} failed: {e}") from e
        if not d and self._sock is not None:
            raise SerialBridgeError(f"serial link {self.spec} closed by the board side")
        return d

    def write(self, data: bytes) -> None:
        """Write all of ``data`` (waits while the link is full)."""
        view = memoryview(data)
        while view:
            try:
                n = self._sock.send(view) if self._sock is not None else os.write(self._fd, view)
            except (BlockingIOError, InterruptedError):
                select.select([], [self.fileno()], [], 0.5)
                continue
            except OSError as e:
                raise SerialBridgeError(f"serial link {self.spec} failed: {e}") from e
            view = view[n:]

    def close(self) -> None:
        """Close the link."""
        if self._sock is not None:
            self._sock.close()
        elif self._fd is not None:
            os.close(self._fd)
            self._fd = None


class SerialBridge:
    """Relay UDP datagrams on ``host:udp_port`` to frames on ``serial`` and back (see the module doc).

    ``c2b(frame_bytes)`` / ``b2c(raw_bytes)`` (tests): transform the bytes written to / read from
    the serial link (corrupt, truncate, insert noise). :meth:`SerialBridge.start` connects, asks the board for
    its ready line and starts the relay thread; :meth:`SerialBridge.stop` ends it. ``counts`` are the bridge's
    own counters; :meth:`SerialBridge.board_counts` asks the board for its counters (read-only).
    """

    def __init__(
        self,
        serial: str,
        udp_port: int = 0,
        host: str = "127.0.0.1",
        baud: int = 115200,
        c2b: Callable[[bytes], bytes] | None = None,
        b2c: Callable[[bytes], bytes] | None = None,
        log: Callable[[str], None] | None = None,
    ):
        if not 0 <= udp_port <= 65535:
            raise ParameterError(f"--udp-port must be in 0..65535, got {udp_port}")
        self.serial_spec, self.baud = serial, baud
        self.c2b, self.b2c = c2b, b2c
        self.log = log or err_line
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.udp.bind((host, udp_port))
        except OSError as e:
            self.udp.close()
            raise SerialBridgeError(f"cannot bind {host}:{udp_port}: {e.strerror}") from e
        self.udp.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.udp.setblocking(False)
        self.host, self.port = self.udp.getsockname()
        self.link: SerialLink | None = None
        self.decoder = FrameDecoder()
        self.peers: OrderedDict[bytes, tuple[str, int]] = OrderedDict()
        self.ready_line: str | None = None
        self.lines: list[str] = []
        self.counts = dict.fromkeys(
            (
                "udp_in",
                "udp_out",
                "frames_out",
                "cut.oversized",
                "dropped.unknown_peer",
                "dropped.bad_header",
                "dropped.bad_kind",
                "send_errors",
                "log_lines",
            ),
            0,
        )
        self._lock = threading.Lock()
        self._cv = threading.Condition(self._lock)
        self._wlock = threading.Lock()  # one frame at a time on the link
        self._stop = False
        self._thread: threading.Thread | None = None
        self.error: str | None = None

    # ---- the board side
    def _write(self, frame: bytes) -> None:
        if self.c2b is not None:
            frame = self.c2b(frame)
        if frame:
            with self._wlock:
                self.link.write(frame)

    def _on_payload(self, p: bytes) -> None:
        kind, body = p[0], p[1:]
        if kind == KIND_DATAGRAM:
            alen = body[0] if body else 0
            addr = decode_addr(body[1 : 1 + alen]) if body and 1 + alen <= len(body) else None
            if addr is None:
                self.counts["dropped.bad_header"] += 1
                return
            if encode_addr(addr) not in self.peers:
                self.counts["dropped.unknown_peer"] += 1
                return
            try:
                self.udp.sendto(body[1 + alen :], addr)
                self.counts["udp_out"] += 1
            except OSError:
                self.counts["send_errors"] += 1
        elif kind == KIND_LOG:
            line = body.decode("utf-8", "replace")
            self.counts["log_lines"] += 1
            with self._cv:
                if line.startswith("bench: ready ") and self.ready_line is None:
                    self.ready_line = line
                self.lines.append(line)
                self._cv.notify_all()
            self.log(line)
        else:
            self.counts["dropped.bad_kind"] += 1

    def _on_serial(self) -> None:
        d = self.link.read()
        if self.b2c is not None:
            d = self.b2c(d)
        for p in self.decoder.feed(d):
            self._on_payload(p)

    # ---- the UDP side
    def _on_udp(self) -> None:
        for _ in range(64):
            try:
                d, addr = self.udp.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.counts["send_errors"] += 1
                return
            self.counts["udp_in"] += 1
            if (
                len(d) > MAX_DATAGRAM
            ):  # as a UDP receive into a smaller buffer: still oversized (R5)
                self.counts["cut.oversized"] += 1
                d = d[:MAX_DATAGRAM]
            key = encode_addr(addr)
            self.peers[key] = addr
            self.peers.move_to_end(key)
            while len(self.peers) > PEERS_MAX:
                self.peers.popitem(last=False)
            self._write(datagram_frame(addr, d))
            self.counts["frames_out"] += 1

    def _run(self) -> None:
        try:
            while not self._stop:
                r, _, _ = select.select([self.udp, self.link], [], [], 0.05)
                if self.link in r:
                    self._on_serial()
                if self.udp in r:
                    self._on_udp()
        except (SerialBridgeError, OSError) as e:
            self.error = str(e)
            with self._cv:
                self._cv.notify_all()

    def start(self, ready_timeout: float = 10.0) -> str:
        """Connect the serial link, wait for the board's ``bench: ready`` line (asking with INFO
        frames), start relaying; returns the board's ready line."""
        self.link = SerialLink(self.serial_spec, self.baud, timeout=ready_timeout)
        self._thread = threading.Thread(target=self._run, name="serial-bridge", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + ready_timeout
        with self._cv:
            while self.ready_line is None and self.error is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._write(encode_frame(KIND_INFO))
                self._cv.wait(min(0.5, left))
        if self.ready_line is None:
            self.stop()
            last = f"; last line from the board: {self.lines[-1]!r}" if self.lines else ""
            raise SerialBridgeError(
                f"the board on {self.serial_spec} did not answer within {ready_timeout} s"
                f"{': ' + self.error if self.error else ''}{last}"
            )
        return self.ready_line

    def ready_message(self) -> str:
        """The bench's ready line as ``iwip-fmu bench`` prints it, with this bridge's address."""
        rest = self.ready_line[len("bench: ready ") :] if self.ready_line else ""
        return f"bench: ready host={self.host} port={self.port} {rest} serial={self.serial_spec}"

    def board_counts(self, timeout: float = 3.0) -> dict:
        """Ask the board for its counters (a read-only COUNTS frame); {} if it does not answer."""
        if self.link is None or self.error:
            return {}
        with self._cv:
            n = len(self.lines)
            self._write(encode_frame(KIND_COUNTS))
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and self.error is None:
                for line in self.lines[n:]:
                    if line.startswith("bench: counts {"):
                        return json.loads(line[len("bench: counts ") :])
                self._cv.wait(0.1)
        return {}

    def all_counts(self) -> dict:
        """The bridge's counters and its decoder's (``serial.dropped.*``), non-zero only."""
        c = dict(self.counts)
        d = self.decoder.counts
        c["serial.frames"] = d["frames"]
        for k in ("overlong", "bad_escape", "truncated", "bad_crc"):
            c[f"serial.dropped.{k}"] = d[k]
        return {k: v for k, v in sorted(c.items()) if v}

    def stop(self) -> None:
        """Stop relaying and close the sockets."""
        self._stop = True
        if self._thread is not None:
            self._thread.join(5)
        if self.link is not None:
            self.link.close()
        self.udp.close()


def serve_serial_bridge(
    serial: str,
    udp_port: int = 47800,
    host: str = "127.0.0.1",
    baud: int = 115200,
    ready_timeout: float = 10.0,
    stats: str | None = None,
) -> int:
    """Run the bridge until SIGTERM/SIGINT (the ``iwip-fmu serial-bridge`` command).

    Prints the ready line (``bench: ready host=... port=... ...``, as a bench does) on stdout once
    the board answered; the board's lines on stderr; at the end the board's ``bench: counts {...}``
    (asked for with a COUNTS frame) and ``bridge: counts {...}`` on stderr. Exit code 0, 1 if the
    serial link failed.
    """
    bridge = SerialBridge(serial, udp_port, host, baud)
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        bridge.start(ready_timeout)
        print(bridge.ready_message(), flush=True)
        while not stop.is_set() and bridge.error is None:
            stop.wait(0.2)
        bridge.board_counts()  # the board's answer is logged as a line
        counts = bridge.all_counts()
        err_line(f"bridge: counts {json.dumps(counts)}")
        if stats:
            with open(stats, "w") as f:
                json.dump(counts, f, indent=1)
        if bridge.error:
            raise SerialBridgeError(bridge.error)
    finally:
        bridge.stop()
        for s, h in old.items():
            signal.signal(s, h)
    return 0
