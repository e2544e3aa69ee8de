"""The bench's session slots and handshake (rules R22-R26, R33 of ``docs/gateway-protocol.md``).

:class:`Session` is one slot (active or pending). :class:`Handshake` is the HELLO half of
:class:`iwip_fmu.gateway.bench.Bench`: the AUTH advisory and its limits (R33, R33a), the stateless
COOKIE round trip (R23a, R23b: a HELLO creates a pending session only when it echoes a fresh cookie
of this bench, bound to its source address and nonce, issued after the pending session's), the
nonce rules (R23), refusals (R22) and the pending session (R24, R25), and ending sessions.
"""

from __future__ import annotations

import math
import secrets
from dataclasses import dataclass, field

from ..errors import ParameterError
from ..model.plant import Plant
from . import protocol as P
from .plantcfg import plant_from_config

#: an unconfirmed pending session is discarded after this long [s] (R26)
PENDING_TIMEOUT = 10.0
#: AUTH advisories: at most one per source address per this interval [s], at most this many per
#: (fixed, R33) second, and a table of at most this many sources (R33a)
ADVISORY_INTERVAL = 0.1
ADVISORY_PER_SECOND = 100
ADVISORY_SOURCES = 256
#: log lines caused by HELLOs (refused, offered): at most one per this interval [s], the rest
#: counted ``log.suppressed`` (R22b)
HELLO_LOG_INTERVAL = 0.1


@dataclass
class Session:
    """One session slot (active or pending) of the bench."""

    id: int
    k_c2b: bytes = field(repr=False)
    k_b2c: bytes = field(repr=False)
    peer: tuple
    mode: int
    client_nonce: bytes
    plant: Plant
    ack: bytes = field(repr=False)  #: the HELLO_ACK datagram, re-sent for a retried HELLO
    created: float = 0.0
    cookie_time: int = 0  #: issue time of the cookie that created this session [us] (R23b)
    y: tuple = (0.0, 0.0, 0.0, 0.0)  #: the latest finite measurement (tick sample in real time)
    ack_retransmits: int = 0
    rx: P.SeqWindow = field(default_factory=P.SeqWindow)
    tx_seq: int = 0
    last_rx: float = 0.0
    cached_reply: bytes | None = field(default=None, repr=False)
    cached_seq: int = 0  #: seq of the last COMMAND answered (lockstep)
    retransmits: int = 0  #: of the cached REPLY
    bench_time: float = 0.0
    status: int = 0  #: latched WATCHDOG / FAULT bits
    fault_cause: int = 0
    # real-time state
    started: bool = False
    t0: float = 0.0
    ticks: int = 0
    cmd: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: command in force (validated, clamped)
    cmd_clamped: bool = False
    cmd_arrival: float = 0.0
    cmd_basis_time: float = 0.0  #: tick time of the sample the command in force was computed from
    last_tick_time: float = 0.0  #: t_k of the latest sample
    in_trip: bool = False

    def status_word(self, clamped: bool = False) -> int:
        s = self.status | (P.Status.CLAMPED if clamped else 0)
        if s & P.Status.FAULT:
            s |= self.fault_cause << P.FAULT_CAUSE_SHIFT
        return s


def us(t: float) -> int:
    """A bench time in whole microseconds (the cookie clock, R23a); never negative."""
    return max(0, int(t * 1e6))


class Handshake:
    """The HELLO path of the bench (mixed into :class:`iwip_fmu.gateway.bench.Bench`).

    Needs ``cfg``, ``counters``, ``log``, ``active``, ``pending`` and ``_send``/``_sendto``.
    """

    def _init_handshake(self) -> None:
        self._secret = secrets.token_bytes(32)  # the cookie secret: fresh per bench start (R23a)
        self._advisory_src: dict[tuple, float] = {}
        self._advisory_window = (0.0, 0)
        self._hello_logged = -math.inf

    def _hello_log(self, now: float, line: str) -> None:
        """R22b: HELLO-caused log lines, at most one per :data:`HELLO_LOG_INTERVAL`."""
        if now - self._hello_logged < HELLO_LOG_INTERVAL:
            self.counters["log.suppressed"] += 1
            return
        self._hello_logged = now
        self.log(line)

    def _end(self, s: Session, why: str, bye: int | None = None) -> None:
        """End session ``s`` (active or pending), with a BYE ``bye`` to its peer unless None."""
        if bye is not None and s.tx_seq + 1 < P.SEQ_MAX:
            s.tx_seq += 1
            self._sendto(P.encode(P.Bye(bye), s.k_b2c, s.id, s.tx_seq), s.peer)
        if s is self.active:
            self.active = None
            self.log(f"session {s.id:08x} ended ({why}); bench time {s.bench_time:.6f} s")
            self.counters["session.ended"] += 1
        elif s is self.pending:
            self.pending = None
            self.counters["session.pending_discarded"] += 1

    def _advisory_allowed(self, addr, now: float) -> bool:
        last = self._advisory_src.get(addr)
        if last is not None and now - last < ADVISORY_INTERVAL:
            return False
        start, n = self._advisory_window
        if now - start >= 1.0:
            start, n = now, 0
        if n >= ADVISORY_PER_SECOND:
            return False
        if last is None and len(self._advisory_src) >= ADVISORY_SOURCES:
            # evict only sources whose 100 ms are over; a source the table cannot remember gets none (R33)
            for src in [a for a, t in self._advisory_src.items() if now - t >= ADVISORY_INTERVAL]:
                del self._advisory_src[src]
            if len(self._advisory_src) >= ADVISORY_SOURCES:
                return False
        self._advisory_src[addr] = now
        self._advisory_window = (start, n + 1)
        return True

    def _advisory(self, f: P.Frame, addr, now: float) -> None:
        """R33: the unauthenticated AUTH advisory for a HELLO whose tag does not verify."""
        if self._advisory_allowed(addr, now):
            self.counters["advisory.sent"] += 1
            nonce = f.data[P.HEADER.size : P.HEADER.size + P.NONCE_SIZE]
            err = P.Error(P.ErrorCode.AUTH, nonce, "HELLO tag does not verify: wrong key")
            self._sendto(P.encode(err, None, 0, 0), addr)
        else:
            self.counters["advisory.suppressed"] += 1

    def _cookie_ok(self, msg: P.Hello, addr, now_us: int) -> bool:
        """R23a: the HELLO echoes a cookie this bench issued to ``addr`` for this nonce, not expired."""
        if msg.cookie is None or not msg.cookie_time <= now_us:
            return False
        if now_us - msg.cookie_time > P.COOKIE_LIFETIME * 1e6:
            return False
        want = P.cookie_mac(self._secret, P.address_bytes(addr), msg.nonce, msg.cookie_time)
        return secrets.compare_digest(want, msg.cookie)

    def _hello(self, f: P.Frame, addr, now: float) -> None:
        c = self.cfg
        try:
            msg = f.verify(c.key)
        except P.Rejected:
            self._advisory(f, addr, now)  # so that a client with the wrong key fails clearly
            raise
        pend, act = self.pending, self.active
        if pend is not None and msg.nonce == pend.client_nonce:  # R23: a retry of the pending HELLO
            if addr != pend.peer:
                raise P.Rejected("replayed", "HELLO of the pending session from another address")
            if pend.ack_retransmits >= P.RETRANSMIT_MAX:
                raise P.Rejected("duplicate", "HELLO retried too often")
            pend.ack_retransmits += 1
            self.counters["retransmit.HELLO_ACK"] += 1
            self._send(pend.ack, addr)
            return
        if act is not None and msg.nonce == act.client_nonce:
            raise P.Rejected(
                "duplicate" if addr == act.peer else "replayed", "HELLO of the active session"
            )
        now_us = us(now)
        if not self._cookie_ok(msg, addr, now_us):  # R23a: answer statelessly, change nothing
            self.counters["cookie.sent"] += 1
            if msg.cookie is not None:
                self.counters["cookie.invalid"] += 1
            mac = P.cookie_mac(self._secret, P.address_bytes(addr), msg.nonce, now_us)
            self._send(P.encode(P.Cookie(msg.nonce, now_us, mac), c.key, 0, 0), addr)
            return
        if pend is not None and msg.cookie_time <= pend.cookie_time:  # R23b
            raise P.Rejected("replayed", "HELLO whose cookie is older than the pending session's")
        self.counters.accept(f.type)

        def refuse(code, text):
            self.counters["refused.HELLO"] += 1
            self._send(P.encode(P.Error(code, msg.nonce, text), c.key, 0, 0), addr)
            self._hello_log(now, f"HELLO from {addr[0]}:{addr[1]} refused: {text}")

        if msg.mode not in c.modes:
            return refuse(
                P.ErrorCode.MODE, f"mode {msg.mode} not offered (bench offers {list(c.modes)})"
            )
        applied = False
        pc, x0 = self._own
        try:
            if msg.config is not None and c.accept_config:
                pc, x0 = plant_from_config(msg.config)
                applied = True
            plant = Plant(pc, x0)
            y0 = plant.measurement()
        except (ParameterError, ValueError, OverflowError, TypeError) as e:
            return refuse(P.ErrorCode.CONFIG, str(e))
        except Exception as e:  # never exit because of a datagram
            self.counters["safety.exception"] += 1
            return refuse(P.ErrorCode.CONFIG, f"internal error: {type(e).__name__}")
        if not P.finite(*y0):  # R22: the gateway would refuse the HELLO_ACK anyway (R28)
            return refuse(P.ErrorCode.CONFIG, "initial measurement is not finite")
        taken = {s.id for s in (act, pend) if s is not None}
        sid = 0
        while sid == 0 or sid in taken:
            sid = int.from_bytes(P.new_nonce()[:4], "little")
        bnonce = P.new_nonce()
        ack = P.HelloAck(
            msg.nonce, bnonce, msg.mode, applied, c.period, c.tau_limit, c.watchdog, c.max_step, y0
        )
        ack = P.encode(ack, c.key, sid, 0)
        k_c2b, k_b2c = P.session_keys(c.key, msg.nonce, bnonce, sid)
        if pend is not None:
            self._end(pend, "replaced by a new pending session")
        self.pending = Session(
            sid,
            k_c2b,
            k_b2c,
            addr,
            msg.mode,
            msg.nonce,
            plant,
            ack,
            created=now,
            cookie_time=msg.cookie_time,
            y=tuple(y0),
            last_rx=now,
        )
        self.counters["session.pending"] += 1
        self._hello_log(
            now,
            f"session {sid:08x} offered to {addr[0]}:{addr[1]}: mode={P.Mode(msg.mode).name.lower()} "
            f"config={'from HELLO' if applied else 'bench'} (pending until its first datagram)",
        )
        self._send(ack, addr)

    def _promote(self, s: Session) -> None:
        """R25: the pending session's first datagram was accepted; it replaces the active one."""
        old = self.active
        self.pending = None
        if old is not None:
            self.counters["session.taken_over"] += 1
            self._end(old, f"taken over by session {s.id:08x}", bye=P.ByeReason.TAKEN_OVER)
        self.active = s
        self.counters["session.opened"] += 1
        self.log(f"session {s.id:08x} active with {s.peer[0]}:{s.peer[1]}")
