"""IWGP/3, the hardware-gateway wire protocol: fixed-size little-endian UDP datagrams, HMAC-SHA256.

Byte layouts, the normative rules (MUST/SHOULD), test vectors and the rationale are in
``docs/gateway-protocol.md``; this module is the reference implementation (pure stdlib:
``struct``, ``hmac``, ``hashlib``, ``secrets``).

Every datagram is ``header (16 B) ``| payload (fixed per type) |`` tag (32 B)`` where
``tag = HMAC-SHA256(key, header | payload)``. HELLO, COOKIE, HELLO_ACK and ERROR are tagged with
the shared long-term key ``K``; a HELLO creates bench state only when it carries a fresh COOKIE
of the bench (:func:`cookie_mac`, a stateless round trip); every datagram of a session with one of two direction keys
(:func:`session_keys`): ``K_c2b`` from gateway to bench, ``K_b2c`` from bench to gateway, so
a datagram of one session is worthless in any other and cannot be reflected to its sender.
Receivers check, in this order (:data:`REASONS`): length >= header (``truncated``), magic,
version, type, exact length (``truncated`` / ``oversized``), type accepted by this side
(``unexpected``), session, tag (``auth``), sequence number (``replayed``, ``duplicate``,
``out_of_order``) and peer address (``peer``); every drop is counted (:class:`Counters`).
"""

from __future__ import annotations

import hashlib
import hmac
import math
import os
import secrets
import socket
import stat
import struct
from collections import Counter
from dataclasses import dataclass, fields
from enum import IntEnum
from pathlib import Path

from ..errors import IwipError
from ..model.plant import DELAY_STEPS_MAX, STATE_BOUND, STEP_BOUND, SUBSTEPS_MAX, TORQUE_BOUND  # noqa: F401

MAGIC = b"IWGP"
VERSION = 3
#: header: magic, version, type, flags, session id, sequence number
HEADER = struct.Struct("<4sBBHII")
TAG_SIZE = 32
NONCE_SIZE = 16
#: largest sequence number; a sender never sends another datagram in the session after it
SEQ_MAX = 0xFFFFFFFF
#: KDF labels (ASCII, no terminator: 10 bytes each) and the key-id label (13 bytes)
LABEL_C2B = b"IWGP/3 c2b"
LABEL_B2C = b"IWGP/3 b2c"
LABEL_KEY_ID = b"IWGP/1 key-id"
#: cookie MAC label (13 bytes, no terminator) and the cookie's size on the wire [bytes]
LABEL_COOKIE = b"IWGP/3 cookie"
COOKIE_SIZE = 16
#: a cookie is valid for this long after the bench issued it [s] (R23b)
COOKIE_LIFETIME = 2.0

# bounds (docs/gateway-protocol.md R45) are the plant core's: |tau| after the clamp, |d1|, |d2|
# [N.m]; largest h (a bench's max_step is at most this) [s]; substeps; delay_steps; |x0|
#: bench retransmits of one cached REPLY at most this often
RETRANSMIT_MAX = 16


class MsgType(IntEnum):
    """Message types (header byte 5)."""

    HELLO = 1
    HELLO_ACK = 2
    COMMAND = 3
    REPLY = 4
    HEARTBEAT = 5
    BYE = 6
    ERROR = 7
    COOKIE = 8


#: types each side accepts (check 6); the gateway takes HELLO_ACK and ERROR only while handshaking
BENCH_ACCEPTS = frozenset({MsgType.HELLO, MsgType.COMMAND, MsgType.HEARTBEAT, MsgType.BYE})
CLIENT_HANDSHAKE_ACCEPTS = frozenset({MsgType.HELLO_ACK, MsgType.ERROR, MsgType.COOKIE})
CLIENT_SESSION_ACCEPTS = frozenset({MsgType.REPLY, MsgType.HEARTBEAT, MsgType.BYE})


class Mode(IntEnum):
    """Session modes (cf. DCP's NRT and SRT operating modes)."""

    LOCKSTEP = 0
    REALTIME = 1


class Status(IntEnum):
    """Bits of the 32-bit status word of REPLY/HEARTBEAT (and of the gateway's ``status`` output).

    Bits 8-15 carry the fault cause (:class:`FaultCause`) while FAULT is set.
    """

    #: watchdog tripped: no valid COMMAND within the watchdog time, or the command's sample too old
    WATCHDOG = 1 << 0
    CLAMPED = 1 << 1  #: the commanded torque exceeded the bench's limit and was clamped
    FAULT = 1 << 2  #: bench fault, latched for the session: torque 0; the cause is in bits 8-15
    #: gateway only: the measurement is older than the stale threshold / no reply this step
    STALE = 1 << 3
    STOPPED = 1 << 4  #: reserved (never sent by a bench; ignored on receipt)


FAULT_CAUSE_SHIFT = 8
FAULT_CAUSE_MASK = 0xFF << FAULT_CAUSE_SHIFT
#: status bits a bench may send (the rest is reserved: sent 0, ignored on receipt)
BENCH_STATUS_MASK = Status.WATCHDOG | Status.CLAMPED | Status.FAULT | FAULT_CAUSE_MASK


class FaultCause(IntEnum):
    """Why the bench latched FAULT (status bits 8-15)."""

    NONE = 0
    NONFINITE = 1  #: non-finite t, h, tau, d1 or d2 in a COMMAND
    STEP = 2  #: h <= 0 or h > max_step
    TORQUE = 3  #: ``|d1|`` or ``|d2|`` > TORQUE_BOUND, or ``|tau|`` > TORQUE_BOUND after the clamp
    STATE = 4  #: the plant state became non-finite
    INTERNAL = 5  #: the bench failed while handling the datagram
    BASIS = 6  #: real time: the COMMAND's basis is negative or names no sample yet taken


FAULT_TEXT = {
    FaultCause.NONFINITE: "non-finite t, h, tau, d1 or d2",
    FaultCause.STEP: "step h outside (0, max_step]",
    FaultCause.TORQUE: f"|tau|, |d1| or |d2| above {TORQUE_BOUND:g} N.m",
    FaultCause.STATE: "plant state became non-finite",
    FaultCause.INTERNAL: "internal bench error",
    FaultCause.BASIS: "basis names no sample of this session",
}


def fault_cause(status: int) -> int:
    """The fault cause carried in a status word (0 = none)."""
    return (status & FAULT_CAUSE_MASK) >> FAULT_CAUSE_SHIFT


def describe_fault(status: int) -> str:
    """``cause N: text`` for a status word with FAULT set."""
    c = fault_cause(status)
    try:
        return f"cause {c}: {FAULT_TEXT[FaultCause(c)]}"
    except (ValueError, KeyError):
        return f"cause {c}"


class ErrorCode(IntEnum):
    """ERROR codes (an ERROR only ever answers a HELLO)."""

    AUTH = 1  #: the HELLO's tag did not verify (unauthenticated advisory, zero tag)
    CONFIG = 2  #: the plant configuration in HELLO was rejected
    MODE = 3  #: the requested mode is not offered by this bench
    FAULTED = 5  #: a physical bench latched in FAULT needs a local reset (never sent by the virtual bench)


class ByeReason(IntEnum):
    """BYE reasons."""

    NORMAL = 0  #: the sender ends the session
    TAKEN_OVER = 1  #: bench: a new session (confirmed) replaced this one
    IDLE = 2  #: bench: no valid datagram for the session timeout
    SHUTDOWN = 3  #: bench: the bench process is stopping
    SEQ_EXHAUSTED = 4  #: the sender's sequence numbers are used up


#: plant configuration carried in HELLO, in wire order (float64, then uint32 except seed: int32)
CONFIG_F64 = (
    "i1",
    "i2",
    "l",
    "L",
    "m",
    "M",
    "g",
    "theta1_0",
    "dtheta1_0",
    "theta2_0",
    "dtheta2_0",
    "tau_max",
    "b_visc",
    "tau_coulomb",
    "noise_std",
)
CONFIG_U32 = ("substeps", "encoder_cpr", "seed", "delay_steps")

#: payload layouts per type (after the header, before the tag)
PAYLOAD: dict[MsgType, struct.Struct] = {
    MsgType.HELLO: struct.Struct(f"<{NONCE_SIZE}sBBHd{len(CONFIG_F64)}dIIiIQ{COOKIE_SIZE}s"),
    MsgType.HELLO_ACK: struct.Struct(f"<{NONCE_SIZE}s{NONCE_SIZE}sBBHdddd4d"),
    MsgType.COMMAND: struct.Struct("<6d"),
    MsgType.REPLY: struct.Struct("<II7d"),
    MsgType.HEARTBEAT: struct.Struct("<dII"),
    MsgType.BYE: struct.Struct("<II"),
    MsgType.ERROR: struct.Struct(f"<II{NONCE_SIZE}s48s"),
    MsgType.COOKIE: struct.Struct(f"<{NONCE_SIZE}sQ{COOKIE_SIZE}s"),
}
#: total datagram size per type [bytes]
SIZE: dict[MsgType, int] = {t: HEADER.size + s.size + TAG_SIZE for t, s in PAYLOAD.items()}
MAX_SIZE = max(SIZE.values())
HELLO_CONFIG = 1 << 0  #: HELLO flag: the configuration fields are valid, apply them
HELLO_COOKIE = 1 << 1  #: HELLO flag: the cookie fields carry a COOKIE of the bench (R23a)
ACK_CONFIG_APPLIED = 1 << 0  #: HELLO_ACK flag: the bench applied the configuration
TEXT_SIZE = 48

# --------------------------------------------------------------------------- messages


@dataclass(frozen=True)
class Hello:
    """Client -> bench: open a session. ``config``: plant configuration (``CONFIG_F64 + CONFIG_U32``) or None."""

    nonce: bytes
    mode: int
    step: float
    config: dict | None = None
    cookie_time: int = 0  #: the COOKIE's issue time (bench clock, us), echoed; 0 without a cookie
    cookie: bytes | None = (
        None  #: the COOKIE's 16-byte MAC, echoed; None: no cookie (hflags bit 1 clear)
    )


@dataclass(frozen=True)
class HelloAck:
    """Bench -> client: session offered (pending until the client's first session datagram); id in the header."""

    nonce: bytes  #: the client's nonce, echoed
    bench_nonce: bytes
    mode: int  #: always the HELLO's mode
    config_applied: bool
    period: float  #: bench clock period in real-time mode [s]
    tau_limit: float  #: bench torque clamp [N.m], 0 = none
    watchdog: float  #: watchdog time [s]
    max_step: float  #: largest COMMAND h the bench accepts [s]
    y0: tuple[float, float, float, float]  #: initial (theta1, dtheta1, theta2, dtheta2)


@dataclass(frozen=True)
class Cookie:
    """Bench -> client: answer to a HELLO without a valid cookie; the bench keeps no state for it (R23a)."""

    nonce: bytes  #: the HELLO's nonce, echoed
    cookie_time: int  #: issue time on the bench's clock [us], opaque to the client
    cookie: bytes  #: :func:`cookie_mac` (16 bytes)


@dataclass(frozen=True)
class Command:
    """Client -> bench: communication time ``t``, step ``h`` [s], torque ``tau`` and pushes ``d1``, ``d2`` [N.m].

    ``basis``: the ``bench_time`` of the measurement ``tau`` was computed from (real time, R44);
    lockstep ignores it.
    """

    t: float
    h: float
    tau: float
    d1: float = 0.0
    d2: float = 0.0
    basis: float = 0.0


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
    """End of session (either side, :class:`ByeReason`); the bench sets the torque to 0."""

    reason: int = 0


@dataclass(frozen=True)
class Error:
    """Bench -> client: a HELLO was refused. ``nonce`` is the HELLO's; ``text`` ASCII, at most 47 characters."""

    code: int
    nonce: bytes
    text: str


Message = Hello | HelloAck | Command | Reply | Heartbeat | Bye | Error | Cookie
_TYPE_OF = {
    Cookie: MsgType.COOKIE,
    Hello: MsgType.HELLO,
    HelloAck: MsgType.HELLO_ACK,
    Command: MsgType.COMMAND,
    Reply: MsgType.REPLY,
    Heartbeat: MsgType.HEARTBEAT,
    Bye: MsgType.BYE,
    Error: MsgType.ERROR,
}


def encode_text(text: str) -> bytes:
    """ERROR text on the wire: printable ASCII (others -> ``?``), at most 47 bytes, NUL-padded to 48."""
    b = bytes(c if 0x20 <= c < 0x7F else 0x3F for c in text.encode("ascii", "replace"))[
        : TEXT_SIZE - 1
    ]
    return b.ljust(TEXT_SIZE, b"\0")


def decode_text(raw: bytes) -> str:
    """Up to the first NUL (or all 48 bytes); non-printable bytes become ``?``."""
    raw = raw.split(b"\0", 1)[0]
    return bytes(c if 0x20 <= c < 0x7F else 0x3F for c in raw).decode("ascii")


def _payload(msg: Message) -> bytes:
    t = _TYPE_OF[type(msg)]
    s = PAYLOAD[t]
    if t is MsgType.HELLO:
        cfg = msg.config or {}
        flags = (HELLO_CONFIG if msg.config is not None else 0) | (
            HELLO_COOKIE if msg.cookie is not None else 0
        )
        return s.pack(
            msg.nonce,
            msg.mode,
            flags,
            0,
            msg.step,
            *(float(cfg.get(k, 0.0)) for k in CONFIG_F64),
            *(int(cfg.get(k, 0)) for k in CONFIG_U32),
            msg.cookie_time if msg.cookie is not None else 0,
            msg.cookie if msg.cookie is not None else bytes(COOKIE_SIZE),
        )
    if t is MsgType.HELLO_ACK:
        return s.pack(
            msg.nonce,
            msg.bench_nonce,
            msg.mode,
            ACK_CONFIG_APPLIED if msg.config_applied else 0,
            0,
            msg.period,
            msg.tau_limit,
            msg.watchdog,
            msg.max_step,
            *msg.y0,
        )
    if t is MsgType.ERROR:
        return s.pack(msg.code, 0, msg.nonce, encode_text(msg.text))
    if t is MsgType.HEARTBEAT:
        return s.pack(msg.bench_time, msg.status, msg.echo_seq)
    if t is MsgType.BYE:
        return s.pack(msg.reason, 0)
    return s.pack(*(getattr(msg, f.name) for f in fields(msg)))


def _message(t: MsgType, payload: bytes) -> Message:
    v = PAYLOAD[t].unpack(payload)
    if t is MsgType.HELLO:
        nonce, mode, flags, _, step, *rest, ctime, cookie = v
        cfg = dict(zip(CONFIG_F64 + CONFIG_U32, rest)) if flags & HELLO_CONFIG else None
        if flags & HELLO_COOKIE:
            return Hello(nonce, mode, step, cfg, ctime, cookie)
        return Hello(nonce, mode, step, cfg)
    if t is MsgType.HELLO_ACK:
        nonce, bnonce, mode, flags, _, period, tau_limit, wd, max_step, *y0 = v
        return HelloAck(
            nonce,
            bnonce,
            mode,
            bool(flags & ACK_CONFIG_APPLIED),
            period,
            tau_limit,
            wd,
            max_step,
            tuple(y0),
        )
    if t is MsgType.ERROR:
        return Error(v[0], v[2], decode_text(v[3]))
    if t is MsgType.HEARTBEAT:
        return Heartbeat(v[0], v[1], v[2])
    if t is MsgType.BYE:
        return Bye(v[0])
    if t is MsgType.COOKIE:
        return Cookie(*v)
    return (Command if t is MsgType.COMMAND else Reply)(*v)


def encode(msg: Message, key: bytes | None, session: int, seq: int) -> bytes:
    """Serialise ``msg`` into one datagram tagged with ``key`` (``None``: zero tag, ERROR/AUTH only).

    ``seq`` must be in ``0..SEQ_MAX`` (a wrapped sequence number is a bug of the caller, never masked).
    """
    if not 0 <= seq <= SEQ_MAX:
        raise ValueError(f"sequence number {seq} outside 0..{SEQ_MAX}")
    t = _TYPE_OF[type(msg)]
    body = HEADER.pack(MAGIC, VERSION, t, 0, session, seq) + _payload(msg)
    tag = hmac.digest(key, body, "sha256") if key is not None else bytes(TAG_SIZE)
    return body + tag


class Rejected(Exception):
    """A datagram was dropped; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


#: drop reasons, in the order they are checked (``replayed``/``duplicate``/``out_of_order`` are one check)
REASONS = (
    "truncated",
    "bad_magic",
    "bad_version",
    "bad_type",
    "oversized",
    "unexpected",
    "session",
    "auth",
    "replayed",
    "duplicate",
    "out_of_order",
    "peer",
)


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
        return _message(self.type, self.data[HEADER.size : n])

    @property
    def zero_tag(self) -> bool:
        return self.data[SIZE[self.type] - TAG_SIZE :] == bytes(TAG_SIZE)

    def unauthenticated(self) -> Message:
        """Decode without verifying (only for the zero-tagged ERROR/AUTH advisory)."""
        return _message(self.type, self.data[HEADER.size : SIZE[self.type] - TAG_SIZE])


def parse(data: bytes) -> Frame:
    """Check the framing of ``data`` (checks 1-5); raises :exc:`Rejected` with the first failing reason."""
    if len(data) < HEADER.size:
        raise Rejected("truncated", f"{len(data)} bytes")
    magic, version, t, flags, session, seq = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise Rejected("bad_magic")
    if version != VERSION:
        raise Rejected("bad_version", f"IWGP/{version}, this side speaks IWGP/{VERSION}")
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
    """:func:`parse` then :meth:`iwip_fmu.gateway.protocol.Frame.verify`: the one-shot receive path of tests and tools."""
    f = parse(data)
    return f, f.verify(key)


def kdf_input(label: bytes, client_nonce: bytes, bench_nonce: bytes, session: int) -> bytes:
    """``label ``| nonce_c |`` nonce_b | session_id (u32 LE)``: 46 bytes."""
    return label + client_nonce + bench_nonce + struct.pack("<I", session)


def session_keys(
    key: bytes, client_nonce: bytes, bench_nonce: bytes, session: int
) -> tuple[bytes, bytes]:
    """The direction keys ``(K_c2b, K_b2c)``, each ``HMAC-SHA256(K, label ``| nonce_c |`` nonce_b | session)``."""
    return tuple(
        hmac.digest(key, kdf_input(lab, client_nonce, bench_nonce, session), "sha256")
        for lab in (LABEL_C2B, LABEL_B2C)
    )  # type: ignore[return-value]


def address_bytes(addr: tuple) -> bytes:
    """A UDP source address as the cookie MAC sees it: 4 bytes IPv4 then the port, 2 bytes big-endian."""
    return socket.inet_aton(addr[0]) + int(addr[1]).to_bytes(2, "big")


def cookie_input(addr: bytes, client_nonce: bytes, cookie_time: int) -> bytes:
    """``"IWGP/3 cookie" ``| address (6 B) |`` nonce_c | cookie_time (u64 LE)``: 43 bytes (R23a)."""
    return LABEL_COOKIE + addr + client_nonce + struct.pack("<Q", cookie_time)


def cookie_mac(secret: bytes, addr: bytes, client_nonce: bytes, cookie_time: int) -> bytes:
    """The cookie: the first 16 bytes of ``HMAC-SHA256(bench secret, cookie_input(...))`` (R23a)."""
    return hmac.digest(secret, cookie_input(addr, client_nonce, cookie_time), "sha256")[
        :COOKIE_SIZE
    ]


def new_nonce() -> bytes:
    """16 random bytes from the OS CSPRNG."""
    return secrets.token_bytes(NONCE_SIZE)


class SeqWindow:
    """Sequence numbers of one direction of a session: accept iff ``seq > highest``.

    The 64-bit bitmap only *classifies* drops (it never makes an older seq acceptable, unlike
    IPsec's window): :meth:`SeqWindow.check` gives ``"new"`` (higher than the highest accepted),
    ``"latest"`` (equal), ``"replayed"`` (seen before, or 64 or more below the highest),
    ``"out_of_order"`` (below the highest, inside the bitmap, not seen). :meth:`SeqWindow.accept` records
    a ``"new"`` one. ``highest`` starts at 0, so seq 0 is never accepted.
    """

    WIDTH = 64

    def __init__(self, highest: int = 0):
        self.highest = highest
        self.bits = 1  # bit i set: highest - i was accepted

    def check(self, seq: int) -> str:
        if seq > self.highest:
            return "new"
        if seq == self.highest:
            return "latest"
        d = self.highest - seq
        if d >= self.WIDTH:
            return "replayed"
        return "replayed" if self.bits >> d & 1 else "out_of_order"

    def accept(self, seq: int) -> None:
        if seq <= self.highest:
            raise ValueError(f"seq {seq} is not above the highest accepted {self.highest}")
        d = seq - self.highest
        self.bits = ((self.bits << d) | 1) & ((1 << self.WIDTH) - 1) if d < self.WIDTH else 1
        self.highest = seq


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
        return " ".join(
            [f"accepted={self.accepted}", f"rejected={self.rejected}"]
            + [f"{k}={v}" for k, v in sorted(self.items()) if v]
        )


def finite(*values: float) -> bool:
    """All values finite (``math.isfinite`` of each)."""
    return all(map(math.isfinite, values))


# --------------------------------------------------------------------------- keys


class KeyFileError(IwipError, ValueError):
    """The key file is missing, unreadable, unsafe or malformed (message names the file, never the key)."""


KEY_SIZE = 32
KEY_HEX = 2 * KEY_SIZE
KEY_FILE_MAX = 4096  #: bytes read at most from a key file


def parse_key(raw: bytes, name: str = "key") -> bytes:
    """The key of a key file's content: exactly 64 hex digits, optionally followed by ``\\n`` or ``\\r\\n``."""
    body = raw[:-2] if raw.endswith(b"\r\n") else raw[:-1] if raw.endswith(b"\n") else raw
    if len(body) != KEY_HEX or any(c not in b"0123456789abcdefABCDEF" for c in body):
        raise KeyFileError(
            f"key file '{name}' is not {KEY_HEX} hex digits and an optional newline "
            f"({len(raw)} bytes read); make one with 'iwip-fmu bench --key-file FILE --gen-key'"
        )
    return bytes.fromhex(body.decode("ascii"))


def load_key(path: str | os.PathLike) -> bytes:
    """Read a shared key file: a regular file, owned by this user (or root), no group/other access,
    at most :data:`KEY_FILE_MAX` bytes, holding exactly 64 hex digits (a 32-byte key).

    Symbolic links are followed (the target is checked). The error messages name the file and
    the problem, never any key material.
    """
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise KeyFileError(f"cannot read key file '{p}': {e.strerror or e}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise KeyFileError(f"key file '{p}' is not a regular file")
        if st.st_uid not in (os.geteuid(), 0):
            raise KeyFileError(
                f"key file '{p}' is owned by uid {st.st_uid}, not by this user (uid {os.geteuid()})"
            )
        if st.st_mode & 0o077:
            raise KeyFileError(
                f"key file '{p}' is accessible by group/others (mode {st.st_mode & 0o777:04o}): "
                f"chmod 600 '{p}'"
            )
        if st.st_size > KEY_FILE_MAX:
            raise KeyFileError(f"key file '{p}' is {st.st_size} bytes, more than {KEY_FILE_MAX}")
        try:
            raw = os.read(fd, KEY_FILE_MAX + 1)
        except OSError as e:
            raise KeyFileError(f"cannot read key file '{p}': {e.strerror or e}") from None
    finally:
        os.close(fd)
    if len(raw) > KEY_FILE_MAX:
        raise KeyFileError(f"key file '{p}' is more than {KEY_FILE_MAX} bytes")
    return parse_key(raw, str(p))


def write_key(path: str | os.PathLike, force: bool = False) -> Path:
    """Write a new random 32-byte key as 64 hex digits and a newline to ``path``, mode 0600.

    Never follows a symbolic link and never overwrites: an existing ``path`` (file or link) is an
    error unless ``force``, which writes a new file beside it and renames it over ``path``
    (replacing a link itself, not its target). Returns the path.
    """
    p = Path(path)
    text = (secrets.token_hex(KEY_SIZE) + "\n").encode("ascii")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
    target = p
    if force and os.path.lexists(p):
        if os.path.isdir(p) and not os.path.islink(p):
            raise KeyFileError(f"key file '{p}' is a directory")
        target = p.with_name(f".{p.name}.{secrets.token_hex(4)}.tmp")
    try:
        fd = os.open(target, flags, 0o600)
    except FileExistsError:
        raise KeyFileError(
            f"key file '{p}' exists; refusing to overwrite it (use --force to replace it)"
        ) from None
    except OSError as e:
        raise KeyFileError(f"cannot create key file '{p}': {e.strerror or e}") from None
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, text)
        os.fsync(fd)
    except OSError as e:
        os.close(fd)
        os.unlink(target)
        raise KeyFileError(f"cannot write key file '{p}': {e.strerror or e}") from None
    os.close(fd)
    if target != p:
        os.replace(target, p)
    try:  # make the new directory entry durable too (best effort)
        dfd = os.open(p.parent if str(p.parent) else ".", os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    return p


def key_id(key: bytes) -> str:
    """A short public fingerprint of a key for logs: the first 8 hex digits of ``SHA-256("IWGP/1 key-id" | key)``."""
    return hashlib.sha256(LABEL_KEY_ID + key).hexdigest()[:8]
