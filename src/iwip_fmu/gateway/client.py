"""IWGP/3 client: the gateway side of the protocol (used by the ``HardwareGateway`` FMU).

:class:`GatewayClient` does the handshake (:meth:`GatewayClient.connect`: HELLO, the bench's
COOKIE, HELLO with the cookie until a valid HELLO_ACK, then a HEARTBEAT that makes the bench switch
to the new session; a fresh nonce and a new round when the bench does not confirm, R27), one
exchange per communication step (:meth:`GatewayClient.step`) and the goodbye
(:meth:`GatewayClient.close`). Rule numbers (R..) refer to ``docs/gateway-protocol.md``.

Lockstep: a COMMAND is sent and re-sent with the *same* sequence number until the matching
REPLY arrives; the bench steps once per sequence number, so retries never change the result.
The wait before the first resend is an RTT-based retransmission timeout (``srtt + 4 rttvar``
as in TCP, at least ``min_rto``), doubled on every resend; all attempts fit in
``step_timeout``; ``retries`` bounds the resends. Then :exc:`~iwip_fmu.gateway.clienthello.GatewayTimeout` names the
sequence number and the communication time.

Real time: one COMMAND per step, never re-sent (the next one supersedes it), naming the
measurement it was computed from (``basis``); the reply is awaited at most ``stale_after``;
without a fresh reply the previous measurement is kept and flagged STALE; no valid reply for
``step_timeout`` → :exc:`~iwip_fmu.gateway.clienthello.GatewayTimeout`; a torque whose measurement stays older than the bench's
watchdog for ``step_timeout`` (R44c) → :exc:`~iwip_fmu.gateway.clienthello.GatewayStale`.
"""

from __future__ import annotations

import math
import socket
import time
from dataclasses import dataclass

from . import protocol as P
from .clienthello import (  # noqa: F401  (the errors are part of this module's API)
    HANDSHAKE_ROUNDS,
    SENT_WINDOW,
    ClientHandshake,
    GatewayError,
    GatewayStale,
    GatewayTimeout,
)
from .plantcfg import complete_config


@dataclass
class Measurement:
    """What the gateway outputs after a step."""

    theta1: float
    dtheta1: float
    theta2: float
    dtheta2: float
    status: int = 0
    bench_time: float = 0.0
    data_age: float = 0.0
    attempts: int = 1


_BYE_TEXT = {
    P.ByeReason.NORMAL: "normal end",
    P.ByeReason.TAKEN_OVER: "taken over by another session",
    P.ByeReason.IDLE: "idle timeout",
    P.ByeReason.SHUTDOWN: "the bench is shutting down",
    P.ByeReason.SEQ_EXHAUSTED: "sequence numbers used up",
}
_I32 = (-(1 << 31), (1 << 31) - 1)


class GatewayClient(ClientHandshake):
    """One IWGP/3 session with a bench (one :meth:`GatewayClient.connect` per object, R30).

    Parameters
    ----------
    host, port : str, int
        Bench address.
    key : bytes
        Shared 32-byte key (read it with :func:`iwip_fmu.gateway.protocol.load_key`); kept in memory only.
    mode : int
        0 lockstep, 1 real time.
    step_timeout : float
        Lockstep: time budget of one step including all retries [s]; real time: longest
        time without a valid reply [s]. The handshake gets ``retries + 1`` attempts of
        ``max(step_timeout, 0.5)`` s each, and as many for the confirming HEARTBEAT.
    retries : int
        Lockstep: resends of a COMMAND (and of the HELLO) after the first attempt.
    config : dict or None
        Plant configuration sent in HELLO (see ``protocol.CONFIG_F64``/``CONFIG_U32``).
    step : float
        Nominal communication step [s] (informative in HELLO).
    stale_after : float
        Real time: a measurement older than this is flagged STALE; the longest wait for a reply [s].
    min_rto : float
        Smallest retransmission timeout [s].
    """

    def __init__(
        self,
        host: str,
        port: int,
        key: bytes,
        mode: int = P.Mode.LOCKSTEP,
        step_timeout: float = 1.0,
        retries: int = 5,
        config: dict | None = None,
        step: float = 1e-3,
        stale_after: float = 2e-3,
        min_rto: float = 2e-3,
        key_label: str = "key",
    ):
        if mode not in (P.Mode.LOCKSTEP, P.Mode.REALTIME):
            raise GatewayError(
                f"parameter 'mode' must be 0 (lockstep) or 1 (real time), got {mode!r}"
            )
        if not (step_timeout > 0.0 and math.isfinite(step_timeout)):
            raise GatewayError(
                f"parameter 'step_timeout' must be finite and > 0, got {step_timeout!r}"
            )
        if int(retries) != retries or not 0 <= retries <= 1000:
            raise GatewayError(
                f"parameter 'retries' must be an integer in 0..1000, got {retries!r}"
            )
        if not 0 < int(port) < 65536:
            raise GatewayError(f"parameter 'port' must be in 1..65535, got {port!r}")
        if not (stale_after > 0.0 and math.isfinite(stale_after)):
            raise GatewayError(
                f"parameter 'stale_after' must be finite and > 0, got {stale_after!r}"
            )
        if len(key) != P.KEY_SIZE:
            raise GatewayError(f"the key in {key_label} must be {P.KEY_SIZE} bytes")
        self.host, self.port = host, int(port)
        self._key = key
        self.key_label = key_label
        self.mode = int(mode)
        self.step_timeout = float(step_timeout)
        self.retries = int(retries)
        self.config = self._wire_config(config) if config is not None else None
        self.step_size = float(step) if math.isfinite(step) else 0.0
        self.stale_after = float(stale_after)
        self.min_rto = float(min_rto)
        self.counters = P.Counters()
        self.session = 0
        self._k_c2b: bytes | None = None
        self._k_b2c: bytes | None = None
        self._seq = 0
        self._rx = P.SeqWindow()
        self._used = False
        self.ended: str | None = None  #: why the bench ended the session (its BYE), if it did
        self.ack: P.HelloAck | None = None
        self.last: Measurement | None = None
        self._last_rx_wall = 0.0
        self._last_sample_wall = 0.0  # wall time the current measurement was sampled at (estimate)
        self._srtt: float | None = None
        self._rttvar = 0.0
        self._backoff = 1.0
        self.sock: socket.socket | None = None
        # real time (R44c): basis wall time of recent COMMANDs by seq, the newest one answered
        self._sent: dict[int, float] = {}
        self._answered = 0
        self._answered_basis = 0.0
        self._stale_since: float | None = None
        self.command_age = (
            0.0  #: real time: age of the sample behind the newest torque answered [s]
        )

    def __repr__(self) -> str:
        return f"GatewayClient({self.where}, mode={self.mode}, session={self.session:08x})"

    @staticmethod
    def _wire_config(config: dict) -> dict:
        """The complete configuration, with the integer fields checked against their wire types."""
        cfg = complete_config(config)
        for name in P.CONFIG_U32:
            v = cfg[name]
            lo, hi = _I32 if name == "seed" else (0, P.SEQ_MAX)
            if int(v) != v or not lo <= v <= hi:
                raise GatewayError(
                    f"parameter '{name}' must be an integer in {lo}..{hi} to be sent, got {v!r}"
                )
        return cfg

    # ------------------------------------------------------------------ helpers
    @property
    def where(self) -> str:
        return f"{self.host}:{self.port}"

    def _open(self) -> None:
        try:
            addr = socket.getaddrinfo(self.host, self.port, socket.AF_INET, socket.SOCK_DGRAM)[0][4]
        except socket.gaierror as e:
            raise GatewayError(f"cannot resolve bench host {self.host!r}: {e}") from None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # connected UDP: the kernel drops datagrams from other addresses, ICMP errors surface
        self.sock.connect(addr)

    def _rto(self) -> float:
        if self._srtt is None:
            return self.step_timeout / (self.retries + 1)
        base = max(self.min_rto, self._srtt + 4.0 * self._rttvar)
        # RFC 6298 (5.7): a backed-off timeout is kept until a first attempt is answered again, so
        # a link slower than the estimate is not sent every COMMAND twice (Karn: no sample then)
        return min(base * self._backoff, self.step_timeout / (self.retries + 1) + base)

    def _rtt_sample(self, rtt: float) -> None:
        if self._srtt is None:
            self._srtt, self._rttvar = rtt, rtt / 2.0
        else:
            self._rttvar = 0.75 * self._rttvar + 0.25 * abs(self._srtt - rtt)
            self._srtt = 0.875 * self._srtt + 0.125 * rtt

    def _send(self, data: bytes) -> None:
        try:
            self.sock.send(data)
            self.counters["sent"] += 1
        except OSError:  # e.g. ECONNREFUSED from an earlier ICMP port-unreachable
            self.counters["send_errors"] += 1

    def _next_seq(self) -> int:
        """The next tx seq for a COMMAND/HEARTBEAT; ends the session before 2^32 - 1 (R36)."""
        if self._seq + 1 >= P.SEQ_MAX:
            self._send(
                P.encode(P.Bye(P.ByeReason.SEQ_EXHAUSTED), self._k_c2b, self.session, P.SEQ_MAX)
            )
            self._end_session("sequence numbers used up")
            raise GatewayError(
                f"the sequence numbers of session {self.session:08x} are used up "
                f"({P.SEQ_MAX - 1} datagrams): start a new session"
            )
        self._seq += 1
        return self._seq

    def _end_session(self, why: str) -> None:
        self.ended = why
        self._k_c2b = self._k_b2c = None

    def _recv_frame(self, deadline: float) -> P.Frame | None:
        """Next well-framed datagram (checks 1-5) before ``deadline``, or None on timeout."""
        while True:
            left = deadline - time.perf_counter()
            if left <= 0.0:
                return None
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                return None
            except (
                ConnectionRefusedError
            ):  # bench port closed (ICMP); keep waiting until the deadline
                self.counters["icmp_refused"] += 1
                time.sleep(min(max(deadline - time.perf_counter(), 0.0), 0.002))
                continue
            except OSError:
                self.counters["recv_errors"] += 1
                continue
            try:
                return P.parse(data)
            except P.Rejected as r:
                self.counters.reject(r.reason)

    def _recv(self, deadline: float):
        """Next accepted session datagram ``(frame, message)`` before ``deadline``, or None (checks 6-9).

        A BYE from the bench ends the session: :exc:`~iwip_fmu.gateway.clienthello.GatewayError` naming its reason (R47).
        """
        while True:
            f = self._recv_frame(deadline)
            if f is None:
                return None
            try:
                if f.type not in P.CLIENT_SESSION_ACCEPTS:
                    raise P.Rejected("unexpected", f.type.name)
                if self._k_b2c is None or f.session != self.session:
                    raise P.Rejected("session", f"{f.session:08x}")
                msg = f.verify(self._k_b2c)
                if f.seq == P.SEQ_MAX and f.type is not P.MsgType.BYE:  # R36b
                    raise P.Rejected("replayed", f"{f.type.name} with the reserved seq 2^32-1")
                w = self._rx.check(f.seq)
                if w != "new":
                    raise P.Rejected(
                        "out_of_order"
                        if w == "out_of_order"
                        else "duplicate"
                        if self._rx.highest - f.seq < P.SeqWindow.WIDTH
                        else "replayed",
                        f"seq={f.seq}",
                    )
                self._check_values(f, msg)
                self._rx.accept(f.seq)
                self.counters.accept(f.type)
            except P.Rejected as r:
                self.counters.reject(r.reason)
                continue
            if f.type is P.MsgType.BYE:
                why = _BYE_TEXT.get(msg.reason, f"reason {msg.reason}")
                self._end_session(f"the bench ended session {self.session:08x}: {why}")
                raise GatewayError(f"bench at {self.where}: {self.ended}")
            return f, msg

    def _check_values(self, f: P.Frame, msg) -> None:
        """R28a: an authentic REPLY or HEARTBEAT with a non-finite value fails the step (the window does
        not move: the datagram is not accepted)."""
        if f.type is P.MsgType.REPLY:
            vals = (msg.bench_time, msg.theta1, msg.theta2, msg.dtheta1, msg.dtheta2)
            vals += (msg.tau_applied, msg.sample_age)
        elif f.type is P.MsgType.HEARTBEAT:
            vals = (msg.bench_time,)
        else:
            return
        if not P.finite(*vals):
            self.counters["rejected.nonfinite"] += 1
            raise GatewayError(
                f"bench at {self.where} sent a {f.type.name} seq={f.seq} with a non-finite value "
                f"(bench_time, measurement, tau_applied or sample_age): {vals!r}; step failed"
            )

    # ------------------------------------------------------------------ session
    def connect(self) -> P.HelloAck:
        """Handshake (R27-R29, R34): HELLO (long-term key, fresh nonce), the bench's COOKIE, HELLO with
        the cookie and the same nonce until a valid HELLO_ACK echoes the nonce; then a HEARTBEAT in the
        new session until the bench answers it (the session is then active). A bench that does not
        confirm may have replaced the pending session: a new round with a fresh nonce follows, at most
        :data:`~iwip_fmu.gateway.clienthello.HANDSHAKE_ROUNDS` in all.

        Raises
        ------
        GatewayError
            Wrong key (an advisory for every attempt, or an ACK whose tag does not verify with
            ours), a refused mode or configuration, an invalid HELLO_ACK, no answer after
            ``retries + 1`` attempts, no confirmation in any round, or a second call on the
            same object.
        """
        if self._used:
            raise GatewayError(
                "connect() was already called on this GatewayClient: use a new one per session"
            )
        self._used = True
        self._open()
        per_attempt = max(self.step_timeout, 0.5)
        unconfirmed: list[str] = []
        for _ in range(HANDSHAKE_ROUNDS):
            nonce = P.new_nonce()
            f, ack = self._hello_round(nonce, per_attempt)
            self._seq, self._rx = 0, P.SeqWindow()  # R30: a new session state per handshake
            self.session = f.session
            self._k_c2b, self._k_b2c = P.session_keys(self._key, nonce, ack.bench_nonce, f.session)
            self.ack = ack
            if self._confirm(per_attempt):
                break
            unconfirmed.append(f"{f.session:08x}")
            self.counters["handshake.unconfirmed"] += 1
        else:
            self._k_c2b = self._k_b2c = None
            raise GatewayError(
                f"bench at {self.where} sent a HELLO_ACK but did not answer in session(s) "
                f"{', '.join(unconfirmed)} within {(self.retries + 1) * per_attempt:g} s each "
                f"({HANDSHAKE_ROUNDS} handshakes, each with a fresh nonce): its pending session was "
                f"replaced (by another client) or the gateway's datagrams do not reach it; nothing "
                f"was actuated"
            )
        y = ack.y0
        self.last = Measurement(y[0], y[1], y[2], y[3], 0, 0.0, 0.0)
        self._last_rx_wall = self._last_sample_wall = time.perf_counter()
        return ack

    def _confirm(self, per_attempt: float) -> bool:
        """R27: HEARTBEATs in the new session until one is answered (the bench then switches to it).

        False when none is answered within ``retries + 1`` attempts.
        """
        for _ in range(self.retries + 1):
            seq = self._next_seq()
            t0 = time.perf_counter()
            self._send(P.encode(P.Heartbeat(0.0, 0, 0), self._k_c2b, self.session, seq))
            end = t0 + per_attempt
            while True:
                got = self._recv(end)
                if got is None:
                    break
                if got[0].type is P.MsgType.HEARTBEAT and got[1].echo_seq == seq:
                    self._rtt_sample(time.perf_counter() - t0)
                    return True
        return False

    def _check_step(self, t: float, h: float, tau: float, d1: float, d2: float) -> None:
        """The bounds of R45 the bench would FAULT on, refused here with a clear message instead."""
        if not P.finite(t, h, tau, d1, d2):
            raise GatewayError(
                f"COMMAND at t={t!r} s not sent: t, h, tau, d1 and d2 must be finite, "
                f"got h={h!r}, tau={tau!r}, d1={d1!r}, d2={d2!r}"
            )
        if not 0.0 < h <= self.ack.max_step:
            raise GatewayError(
                f"COMMAND at t={t!r} s not sent: step size h={h!r} s outside (0, "
                f"{self.ack.max_step:g}] s (the bench's max_step)"
            )
        for name, v in (("d1", d1), ("d2", d2)):
            if abs(v) > P.TORQUE_BOUND:
                raise GatewayError(
                    f"COMMAND at t={t!r} s not sent: input '{name}' = {v!r} N.m outside "
                    f"+-{P.TORQUE_BOUND:g} N.m"
                )

    def step(self, t: float, h: float, tau: float, d1: float = 0.0, d2: float = 0.0) -> Measurement:
        """Send the command for the step ``[t, t+h)`` and return the measurement the gateway outputs."""
        if self._k_c2b is None:
            raise GatewayError(self.ended or "step before a successful handshake")
        self._check_step(t, h, tau, d1, d2)
        seq = self._next_seq()
        basis = self.last.bench_time  # the measurement tau was computed from (R44)
        data = P.encode(P.Command(t, h, tau, d1, d2, basis), self._k_c2b, self.session, seq)
        if self.mode == P.Mode.LOCKSTEP:
            return self._step_lockstep(seq, data, t)
        return self._step_realtime(seq, data, t)

    def _fault(self, status: int, seq: int, t: float) -> GatewayError:
        return GatewayError(
            f"bench fault reported in the reply to COMMAND seq={seq} at t={t:.9g} s "
            f"(status 0x{status:x}, {P.describe_fault(status)}); torque set to 0 by the bench"
        )

    def _step_lockstep(self, seq: int, data: bytes, t: float) -> Measurement:
        start = time.perf_counter()
        end = start + self.step_timeout
        rto = self._rto()
        for attempt in range(self.retries + 1):
            now = time.perf_counter()
            if now >= end:
                break
            self._send(data)
            if attempt:
                self.counters["retries"] += 1
            deadline = end if attempt == self.retries else min(end, now + rto)
            while True:
                got = self._recv(deadline)
                if got is None:
                    break
                f, msg = got
                if f.type is not P.MsgType.REPLY:
                    continue
                if msg.echo_seq != seq:
                    self.counters["stale_reply"] += 1
                    continue
                if attempt == 0:  # Karn's rule: only unambiguous samples
                    self._rtt_sample(time.perf_counter() - now)
                    self._backoff = 1.0
                else:
                    self._backoff *= 2.0**attempt
                status = msg.status & P.BENCH_STATUS_MASK
                if status & P.Status.FAULT:
                    raise self._fault(status, seq, t)
                self.last = Measurement(
                    msg.theta1,
                    msg.dtheta1,
                    msg.theta2,
                    msg.dtheta2,
                    status,
                    msg.bench_time,
                    0.0,
                    attempt + 1,
                )
                self._last_rx_wall = time.perf_counter()
                return self.last
            rto *= 2.0
        raise GatewayTimeout(
            f"no reply from the bench at {self.where} to COMMAND seq={seq} at t={t:.9g} s after "
            f"{attempt + 1} attempt(s) within step_timeout={self.step_timeout:g} s"
        )

    def _step_realtime(self, seq: int, data: bytes, t: float) -> Measurement:
        t_sent = time.perf_counter()
        if not self._sent and not self._answered:  # the bench's clock starts with this COMMAND
            self._last_sample_wall = self._answered_basis = t_sent
        self._sent[seq] = self._last_sample_wall  # when the sample behind this torque was taken
        if len(self._sent) > SENT_WINDOW:
            del self._sent[next(iter(self._sent))]
        self._send(data)
        deadline = t_sent + self.stale_after
        fresh = False
        while True:
            got = self._recv(deadline)
            if got is None:
                break
            f, msg = got
            if f.type is not P.MsgType.REPLY or msg.bench_time < (
                self.last.bench_time if self.last else 0.0
            ):
                continue
            now = time.perf_counter()
            rtt = now - t_sent
            self._last_sample_wall = (
                now - rtt / 2.0 - msg.sample_age if msg.echo_seq == seq else now - msg.sample_age
            )
            self.last = Measurement(
                msg.theta1,
                msg.dtheta1,
                msg.theta2,
                msg.dtheta2,
                msg.status & P.BENCH_STATUS_MASK,
                msg.bench_time,
            )
            self._last_rx_wall = now
            if msg.echo_seq > self._answered and msg.echo_seq in self._sent:
                self._answered = msg.echo_seq
                self._answered_basis = self._sent[msg.echo_seq]
                for k in [k for k in self._sent if k <= msg.echo_seq]:
                    del self._sent[k]
            if msg.echo_seq == seq:
                self._rtt_sample(rtt)
                fresh = True
                break
        now = time.perf_counter()
        m = self.last
        m.data_age = max(0.0, now - self._last_sample_wall)
        if not fresh:
            self.counters["rt.no_reply"] += 1
        m.status = (m.status & ~P.Status.STALE) | (
            P.Status.STALE if (not fresh or m.data_age > self.stale_after) else 0
        )
        if m.status & P.Status.STALE:
            self.counters["rt.stale"] += 1
        if now - self._last_rx_wall > self.step_timeout:
            raise GatewayTimeout(
                f"no reply from the bench at {self.where} for {now - self._last_rx_wall:.3f} s "
                f"(step_timeout={self.step_timeout:g} s) at COMMAND seq={seq}, t={t:.9g} s"
            )
        if m.status & P.Status.FAULT:
            raise self._fault(m.status, seq, t)
        self._check_command_age(now, seq, t)
        return m

    def _check_command_age(self, now: float, seq: int, t: float) -> None:
        """R44c: the torque in force at the bench was computed from a sample at least as recent as the
        one behind the newest COMMAND the bench answered; older than the bench's watchdog for
        ``step_timeout`` in a row means the commands keep arriving stale: :exc:`~iwip_fmu.gateway.clienthello.GatewayStale`."""
        self.command_age = age = now - self._answered_basis
        limit = self.ack.watchdog
        if age <= limit:
            self._stale_since = None
            return
        self.counters["rt.command_stale"] += 1
        if self._stale_since is None:
            self._stale_since = now
        elif now - self._stale_since > self.step_timeout:
            raise GatewayStale(
                f"stale torque at the bench at {self.where}: at COMMAND seq={seq}, t={t:.9g} s the "
                f"newest command the bench answered (seq={self._answered}) was computed from a "
                f"measurement {age:.3f} s old, more than the bench's watchdog {limit:g} s for "
                f"{now - self._stale_since:.3f} s (step_timeout={self.step_timeout:g} s); the bench "
                f"holds torque 0 for such commands"
            )

    def heartbeat(self, timeout: float = 0.5) -> float | None:
        """Send a HEARTBEAT and return the round-trip time [s], or None without an answer."""
        if self._k_c2b is None:
            return None
        seq = self._next_seq()
        t0 = time.perf_counter()
        self._send(P.encode(P.Heartbeat(0.0, 0, 0), self._k_c2b, self.session, seq))
        end = t0 + timeout
        while True:
            got = self._recv(end)
            if got is None:
                return None
            if got[0].type is P.MsgType.HEARTBEAT and got[1].echo_seq == seq:
                return time.perf_counter() - t0

    def close(self, wait: float = 0.05) -> None:
        """Send BYE (best effort, brief wait for the bench's BYE) and close the socket. Idempotent."""
        if self.sock is None:
            return
        try:
            if self._k_c2b is not None and self._seq + 1 < P.SEQ_MAX:
                self._seq += 1
                self._send(
                    P.encode(P.Bye(P.ByeReason.NORMAL), self._k_c2b, self.session, self._seq)
                )
                end = time.perf_counter() + wait
                try:
                    while self._recv(end) is not None:
                        pass
                except GatewayError:  # the bench's BYE: done
                    pass
        finally:
            self._k_c2b = self._k_b2c = None
            self.sock.close()
            self.sock = None
            self._key = b""

    def __enter__(self) -> GatewayClient:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
