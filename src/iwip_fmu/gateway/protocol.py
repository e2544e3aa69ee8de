"""IWGP/1, the hardware-gateway wire protocol: fixed-size little-endian UDP datagrams, HMAC-SHA256.

Byte layouts, semantics and rationale are in ``docs/gateway-protocol.md``; this module is the
reference implementation (pure stdlib: ``struct``, ``hmac``, ``hashlib``, ``secrets``).

Every datagram is ``header (16 B) | payload (fixed per type) | tag (32 B)`` where
``tag = HMAC-SHA256(key, header | payload)``. HELLO and HELLO_ACK are tagged with the shared
long-term key; every later datagram of a session with the session key derived from both
nonces (:func:`session_key`), so a datagram of one session is worthless in any other.
A receiver checks, in this order: length >= header, magic, version, type, exact length
(``truncated`` / ``oversized``), session, tag (``auth``), sequence number (``replayed``,
``out_of_order``, ``duplicate``) and peer address; every drop is counted per reason
(:class:`Counters`).
"""
from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import struct
from collections import Counter
from dataclasses import dataclass, fields
from enum import IntEnum
from pathlib import Path

from ..errors import IwipError

MAGIC = b"IWGP"
VERSION = 1
#: header: magic, version, type, flags, session id, sequence number
HEADER = struct.Struct("<4sBBHII")
TAG_SIZE = 32
NONCE_SIZE = 16


class MsgType(IntEnum):
    """Message types (header byte 5)."""

    HELLO = 1
    HELLO_ACK = 2
    COMMAND = 3
    REPLY = 4
    HEARTBEAT = 5
    BYE = 6
    ERROR = 7


class Mode(IntEnum):
    """Session modes (cf. DCP's NRT and SRT operating modes)."""

    LOCKSTEP = 0
    REALTIME = 1


class Status(IntEnum):
    """Bits of the 32-bit status word of REPLY/HEARTBEAT (and of the gateway's ``status`` output)."""

    WATCHDOG = 1 << 0  #: watchdog tripped: no valid COMMAND within the watchdog time, torque forced to 0
    CLAMPED = 1 << 1  #: the commanded torque exceeded the bench's limit and was clamped
    FAULT = 1 << 2  #: bench fault (non-finite state, plant error); the torque is 0
    STALE = 1 << 3  #: gateway side: the measurement is older than the stale threshold / no reply this step
    STOPPED = 1 << 4  #: bench side: the session ended (BYE, takeover) - nothing is actuated


class ErrorCode(IntEnum):
    """ERROR codes."""

    AUTH = 1  #: the HELLO's tag did not verify (unauthenticated advisory, zero tag)
    CONFIG = 2  #: the plant configuration in HELLO was rejected
    MODE = 3  #: the requested mode is not offered by this bench
    SESSION = 4  #: unknown or expired session


#: plant configuration carried in HELLO, in wire order (float64 then uint32 fields)
CONFIG_F64 = ("i1", "i2", "l", "L", "m", "M", "g", "theta1_0", "dtheta1_0", "theta2_0", "dtheta2_0",
              "tau_max", "b_visc", "tau_coulomb", "noise_std")
CONFIG_U32 = ("substeps", "encoder_cpr", "seed", "delay_steps")

#: payload layouts per type (after the header, before the tag)
PAYLOAD: dict[MsgType, struct.Struct] = {
    MsgType.HELLO: struct.Struct(f"<{NONCE_SIZE}sBBHd{len(CONFIG_F64)}d{len(CONFIG_U32)}I"),
    MsgType.HELLO_ACK: struct.Struct(f"<{NONCE_SIZE}s{NONCE_SIZE}sBBHddd4d"),
    MsgType.COMMAND: struct.Struct("<5d"),
    MsgType.REPLY: struct.Struct("<II7d"),
    MsgType.HEARTBEAT: struct.Struct("<dII"),
    MsgType.BYE: struct.Struct("<II"),
    MsgType.ERROR: struct.Struct("<II48s"),
}
#: total datagram size per type [bytes]
SIZE: dict[MsgType, int] = {t: HEADER.size + s.size + TAG_SIZE for t, s in PAYLOAD.items()}
MAX_SIZE = max(SIZE.values())
HELLO_CONFIG = 1 << 0  #: HELLO flag: the configuration fields are valid, apply them
ACK_CONFIG_APPLIED = 1 << 0  #: HELLO_ACK flag: the bench applied the configuration

# --------------------------------------------------------------------------- messages


@dataclass(frozen=True)
class Hello:
    """Client -> bench: open a session. ``config``: plant configuration (``CONFIG_F64 + CONFIG_U32``) or None."""

    nonce: bytes
    mode: int
    step: float
    config: dict | None = None


@dataclass(frozen=True)
class HelloAck:
    """Bench -> client: session accepted; the session id is in the header."""

    nonce: bytes  #: the client's nonce, echoed
    bench_nonce: bytes
    mode: int
    config_applied: bool
    period: float  #: bench clock period in real-time mode [s]
    tau_limit: float  #: bench torque clamp [N.m], 0 = none
    watchdog: float  #: watchdog time [s]
    y0: tuple[float, float, float, float]  #: initial (theta1, dtheta1, theta2, dtheta2)


@dataclass(frozen=True)
class Command:
    """Client -> bench: communication time ``t``, step ``h`` [s], torque ``tau`` and pushes ``d1``, ``d2`` [N.m]."""

    t: float
    h: float
    tau: float
    d1: float = 0.0
    d2: float = 0.0


@dataclass(frozen=True)
class Reply:
    """Bench -> client: measurement after a COMMAND (lockstep) or the latest sample (real time)."""

    echo_seq: int
    status: int
    bench_time: float
    theta1: float
    theta2: float
    dtheta1: float
    dtheta2: float
    tau_applied: float
    sample_age: float  #: time from the sample to the sending of this reply [s]


@dataclass(frozen=True)
class Heartbeat:
    """Liveness probe and answer; keeps a session alive (does not feed the watchdog)."""

    bench_time: float
    status: int
    echo_seq: int = 0


@dataclass(frozen=True)
class Bye:
    """End of session (either side); the bench sets the torque to 0."""

    reason: int = 0


@dataclass(frozen=True)
class Error:
    """Bench -> client: a request was refused; ``text`` is ASCII, at most 48 bytes."""

    code: int
    echo_seq: int
    text: str


Message = Hello | HelloAck | Command | Reply | Heartbeat | Bye | Error
_TYPE_OF = {Hello: MsgType.HELLO, HelloAck: MsgType.HELLO_ACK, Command: MsgType.COMMAND, Reply: MsgType.REPLY,
            Heartbeat: MsgType.HEARTBEAT, Bye: MsgType.BYE, Error: MsgType.ERROR}


def _payload(msg: Message) -> bytes:
    t = _TYPE_OF[type(msg)]
    s = PAYLOAD[t]
    if t is MsgType.HELLO:
        cfg = msg.config or {}
        return s.pack(msg.nonce, msg.mode, HELLO_CONFIG if msg.config is not None else 0, 0, msg.step,
                      *(float(cfg.get(k, 0.0)) for k in CONFIG_F64), *(int(cfg.get(k, 0)) for k in CONFIG_U32))
    if t is MsgType.HELLO_ACK:
        return s.pack(msg.nonce, msg.bench_nonce, msg.mode, ACK_CONFIG_APPLIED if msg.config_applied else 0, 0,
                      msg.period, msg.tau_limit, msg.watchdog, *msg.y0)
    if t is MsgType.ERROR:
        return s.pack(msg.code, msg.echo_seq, msg.text.encode("ascii", "replace")[:48])
    if t is MsgType.HEARTBEAT:
        return s.pack(msg.bench_time, msg.status, msg.echo_seq)
    if t is MsgType.BYE:
        return s.pack(msg.reason, 0)
    return s.pack(*(getattr(msg, f.name) for f in fields(msg)))


def _message(t: MsgType, payload: bytes) -> Message:
    v = PAYLOAD[t].unpack(payload)
    if t is MsgType.HELLO:
        nonce, mode, flags, _, step, *rest = v
        cfg = dict(zip(CONFIG_F64 + CONFIG_U32, rest)) if flags & HELLO_CONFIG else None
        return Hello(nonce, mode, step, cfg)
    if t is MsgType.HELLO_ACK:
        nonce, bnonce, mode, flags, _, period, tau_limit, wd, *y0 = v
        return HelloAck(nonce, bnonce, mode, bool(flags & ACK_CONFIG_APPLIED), period, tau_limit, wd, tuple(y0))
    if t is MsgType.ERROR:
        return Error(v[0], v[1], v[2].rstrip(b"\0").decode("ascii", "replace"))
    if t is MsgType.HEARTBEAT:
        return Heartbeat(v[0], v[1], v[2])
    if t is MsgType.BYE:
        return Bye(v[0])
    return (Command if t is MsgType.COMMAND else Reply)(*v)


def encode(msg: Message, key: bytes | None, session: int, seq: int, flags: int = 0) -> bytes:
    """Serialise ``msg`` into one datagram tagged with ``key`` (``None``: zero tag, ERROR/AUTH only)."""
    t = _TYPE_OF[type(msg)]
    body = HEADER.pack(MAGIC, VERSION, t, flags, session & 0xFFFFFFFF, seq & 0xFFFFFFFF) + _payload(msg)
    tag = hmac.digest(key, body, "sha256") if key is not None else bytes(TAG_SIZE)
    return body + tag


class Rejected(Exception):
    """A datagram was dropped; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


#: drop reasons, in the order they are checked
REASONS = ("truncated", "bad_magic", "bad_version", "bad_type", "oversized", "auth", "session", "replayed",
           "duplicate", "out_of_order", "peer", "unexpected")


@dataclass(frozen=True)
class Frame:
    """A datagram whose framing is valid: header fields plus the still unverified payload."""

    type: MsgType
    flags: int
    session: int
    seq: int
    data: bytes

    def verify(self, key: bytes) -> Message:
        """Check the tag with ``key`` (constant time) and decode; raises ``Rejected('auth')``."""
        n = SIZE[self.type] - TAG_SIZE
        if not hmac.compare_digest(hmac.digest(key, self.data[:n], "sha256"), self.data[n:]):
            raise Rejected("auth", f"{self.type.name} seq={self.seq}")
        return _message(self.type, self.data[HEADER.size:n])

    def unauthenticated(self) -> Message:
        """Decode without verifying (only for the zero-tagged ERROR/AUTH advisory)."""
        return _message(self.type, self.data[HEADER.size:SIZE[self.type] - TAG_SIZE])


def parse(data: bytes) -> Frame:
    """Check the framing of ``data``; raises :class:`Rejected` with the first failing reason."""
    if len(data) < HEADER.size:
        raise Rejected("truncated", f"{len(data)} bytes")
    magic, version, t, flags, session, seq = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise Rejected("bad_magic")
    if version != VERSION:
        raise Rejected("bad_version", str(version))
    try:
        mt = MsgType(t)
    except ValueError:
        raise Rejected("bad_type", str(t)) from None
    if len(data) < SIZE[mt]:
        raise Rejected("truncated", f"{mt.name}: {len(data)} < {SIZE[mt]} bytes")
    if len(data) > SIZE[mt]:
        raise Rejected("oversized", f"{mt.name}: {len(data)} > {SIZE[mt]} bytes")
    return Frame(mt, flags, session, seq, bytes(data))


def decode(data: bytes, key: bytes) -> tuple[Frame, Message]:
    """:func:`parse` then :meth:`Frame.verify`: the usual one-shot receive path."""
    f = parse(data)
    return f, f.verify(key)


def session_key(key: bytes, client_nonce: bytes, bench_nonce: bytes, session: int) -> bytes:
    """Per-session key ``HMAC-SHA256(key, "IWGP/1 session" | nonce_c | nonce_b | session_id)``."""
    return hmac.digest(key, b"IWGP/1 session" + client_nonce + bench_nonce + struct.pack("<I", session), "sha256")


def new_nonce() -> bytes:
    """16 random bytes from the OS CSPRNG."""
    return secrets.token_bytes(NONCE_SIZE)


class SeqWindow:
    """Anti-replay window over 32-bit sequence numbers (as IPsec's, 64 wide).

    :meth:`check` classifies ``seq`` against the highest accepted one: ``"new"`` (higher),
    ``"latest"`` (equal: a retransmission), ``"replayed"`` (seen before, or older than the
    window), ``"out_of_order"`` (older, inside the window, not seen: a late datagram).
    :meth:`accept` records it.
    """

    WIDTH = 64

    def __init__(self, highest: int = 0):
        self.highest = highest
        self.bits = 1  # bit i set: highest - i was seen

    def check(self, seq: int) -> str:
        if seq > self.highest:
            return "new"
        if seq == self.highest:
            return "latest"
        d = self.highest - seq
        if d >= self.WIDTH:  # too old to tell; for a stop-and-wait sender that is a replay
            return "replayed"
        return "replayed" if self.bits >> d & 1 else "out_of_order"

    def accept(self, seq: int) -> None:
        if seq > self.highest:
            d = seq - self.highest
            self.bits = ((self.bits << d) | 1) & ((1 << self.WIDTH) - 1) if d < self.WIDTH else 1
            self.highest = seq
        else:
            self.bits |= 1 << (self.highest - seq)


class Counters(Counter):
    """Counts of accepted datagrams (``accepted.<TYPE>``) and drops (``rejected.<reason>``)."""

    def reject(self, reason: str) -> None:
        self["rejected." + reason] += 1

    def accept(self, t: MsgType) -> None:
        self["accepted." + t.name] += 1

    @property
    def rejected(self) -> int:
        return sum(v for k, v in self.items() if k.startswith("rejected."))

    @property
    def accepted(self) -> int:
        return sum(v for k, v in self.items() if k.startswith("accepted."))

    def summary(self) -> str:
        """One line ``accepted=N rejected=M accepted.COMMAND=... rejected.auth=...`` (sorted keys)."""
        return " ".join([f"accepted={self.accepted}", f"rejected={self.rejected}"]
                        + [f"{k}={v}" for k, v in sorted(self.items()) if v])


# --------------------------------------------------------------------------- keys


class KeyFileError(IwipError, ValueError):
    """The key file is missing, unreadable or too short (message names the file, never the key)."""


MIN_KEY = 16


def load_key(path: str | os.PathLike) -> bytes:
    """Read a shared key: 64+ hex digits (whitespace ignored) or raw bytes; at least 16 bytes.

    The error messages name the file and the problem, never any key material.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise KeyFileError(f"cannot read key file '{p}': {e.strerror or e}") from None
    text = b"".join(raw.split())
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = raw
    if len(key) < MIN_KEY:
        raise KeyFileError(f"key file '{p}' holds {len(key)} bytes of key, at least {MIN_KEY} needed")
    return key


def write_key(path: str | os.PathLike, nbytes: int = 32) -> Path:
    """Write a new random key as hex to ``path`` with mode 0600; returns the path."""
    p = Path(path)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(nbytes) + "\n")
    return p


def key_id(key: bytes) -> str:
    """A short public fingerprint of a key for logs (first 8 hex digits of SHA-256 of a label and the key)."""
    return hashlib.sha256(b"IWGP/1 key-id" + key).hexdigest()[:8]
