"""IWGP/1 client: the gateway side of the protocol (used by the ``HardwareGateway`` FMU).

:class:`GatewayClient` does the handshake (:meth:`~GatewayClient.connect`), one exchange per
communication step (:meth:`~GatewayClient.step`) and the goodbye (:meth:`~GatewayClient.close`).

Lockstep: a COMMAND is sent and re-sent with the *same* sequence number until the matching
REPLY arrives; the bench steps once per sequence number, so retries never change the result.
The wait before the first resend is an RTT-based retransmission timeout (``srtt + 4 rttvar``
as in TCP, at least ``min_rto``), doubled on every resend; all attempts fit in
``step_timeout``; ``retries`` bounds the resends. Then :class:`GatewayTimeout` names the
sequence number and the communication time.

Real time: one COMMAND per step, never re-sent (the next one supersedes it); the reply is
awaited at most ``stale_after``; without a fresh reply the previous measurement is kept and
flagged STALE; no valid reply for ``step_timeout`` → :class:`GatewayTimeout`.
"""
from __future__ import annotations

import math
import socket
import time
from dataclasses import dataclass

from ..errors import IwipError
from . import protocol as P
from .plantcfg import complete_config


class GatewayError(IwipError):
    """The gateway cannot go on (handshake refused, wrong key, bench fault...)."""


class GatewayTimeout(GatewayError):
    """No valid reply within the step timeout (lost datagrams, bench dead or stopped)."""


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


class GatewayClient:
    """One IWGP/1 session with a bench.

    Parameters
    ----------
    host, port : str, int
        Bench address.
    key : bytes
        Shared key (read it with :func:`protocol.load_key`); kept in memory only.
    mode : int
        0 lockstep, 1 real time.
    step_timeout : float
        Lockstep: time budget of one step including all retries [s]; real time: longest
        time without a valid reply [s]. The handshake gets ``retries + 1`` attempts of
        ``max(step_timeout, 0.5)`` s each.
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

    def __init__(self, host: str, port: int, key: bytes, mode: int = P.Mode.LOCKSTEP, step_timeout: float = 1.0,
                 retries: int = 5, config: dict | None = None, step: float = 1e-3, stale_after: float = 2e-3,
                 min_rto: float = 2e-3, key_label: str = "key"):
        if mode not in (P.Mode.LOCKSTEP, P.Mode.REALTIME):
            raise GatewayError(f"parameter 'mode' must be 0 (lockstep) or 1 (real time), got {mode!r}")
        if not (step_timeout > 0.0 and math.isfinite(step_timeout)):
            raise GatewayError(f"parameter 'step_timeout' must be finite and > 0, got {step_timeout!r}")
        if int(retries) != retries or retries < 0:
            raise GatewayError(f"parameter 'retries' must be an integer >= 0, got {retries!r}")
        if not 0 < int(port) < 65536:
            raise GatewayError(f"parameter 'port' must be in 1..65535, got {port!r}")
        self.host, self.port = host, int(port)
        self._key = key
        self.key_label = key_label
        self.mode = int(mode)
        self.step_timeout = float(step_timeout)
        self.retries = int(retries)
        self.config = complete_config(config) if config is not None else None
        self.step_size = step
        self.stale_after = stale_after
        self.min_rto = min_rto
        self.counters = P.Counters()
        self.session = 0
        self._skey: bytes | None = None
        self._seq = 0
        self._rx = P.SeqWindow()
        self.ack: P.HelloAck | None = None
        self.last: Measurement | None = None
        self._last_rx_wall = 0.0
        self._last_sample_wall = 0.0  # wall time the current measurement was sampled at (estimate)
        self._srtt: float | None = None
        self._rttvar = 0.0
        self.sock: socket.socket | None = None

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
        return max(self.min_rto, self._srtt + 4.0 * self._rttvar)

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

    def _recv(self, deadline: float):
        """Next authenticated in-session datagram before ``deadline``, or None on timeout."""
        while True:
            left = deadline - time.perf_counter()
            if left <= 0.0:
                return None
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(4096)
            except (socket.timeout, TimeoutError):
                return None
            except ConnectionRefusedError:  # bench port closed (ICMP); keep waiting until the deadline
                self.counters["icmp_refused"] += 1
                time.sleep(min(max(deadline - time.perf_counter(), 0.0), 0.002))
                continue
            except OSError:
                self.counters["recv_errors"] += 1
                continue
            try:
                f = P.parse(data)
                if f.type is P.MsgType.ERROR and f.session == 0:
                    return f  # advisory (HELLO refused); authenticated or not, the caller decides
                if f.type is P.MsgType.HELLO_ACK:
                    return f
                if self._skey is None or f.session != self.session:
                    raise P.Rejected("session", f"{f.session:08x}")
                msg = f.verify(self._skey)
                w = self._rx.check(f.seq)
                if w != "new":
                    raise P.Rejected("duplicate" if w in ("latest", "replayed") else "out_of_order", f"seq={f.seq}")
                self._rx.accept(f.seq)
                self.counters.accept(f.type)
                return f, msg
            except P.Rejected as r:
                self.counters.reject(r.reason)

    # ------------------------------------------------------------------ session
    def connect(self) -> P.HelloAck:
        """Handshake: HELLO (long-term key, fresh nonce) until an authenticated HELLO_ACK echoes the nonce.

        Raises
        ------
        GatewayError
            Wrong key (the bench's advisory, or an ACK whose tag does not verify with ours), a
            refused mode or configuration, or no answer after ``retries + 1`` attempts.
        """
        self._open()
        nonce = P.new_nonce()
        hello = P.encode(P.Hello(nonce, self.mode, self.step_size, self.config), self._key, 0, 0)
        per_attempt = max(self.step_timeout, 0.5)
        wrong_key = False
        for attempt in range(self.retries + 1):
            t_sent = time.perf_counter()
            self._send(hello)
            deadline = t_sent + per_attempt
            while True:
                got = self._recv(deadline)
                if got is None:
                    break
                f = got if isinstance(got, P.Frame) else got[0]
                if f.type is P.MsgType.ERROR:
                    try:
                        err = f.verify(self._key)
                    except P.Rejected:
                        err = f.unauthenticated()
                        if err.code == P.ErrorCode.AUTH:
                            raise GatewayError(
                                f"bench at {self.where} rejected the HELLO's HMAC tag: the key in {self.key_label} "
                                f"(key id {P.key_id(self._key)}) is not the bench's key; nothing was actuated") from None
                        self.counters.reject("auth")
                        continue
                    raise GatewayError(f"bench at {self.where} refused the session: {err.text}")
                if f.type is not P.MsgType.HELLO_ACK:
                    continue
                try:
                    ack = f.verify(self._key)
                except P.Rejected:
                    wrong_key = True
                    self.counters.reject("auth")
                    continue
                if ack.nonce != nonce:
                    self.counters.reject("replayed")
                    continue
                self._rtt_sample(time.perf_counter() - t_sent)
                self.counters.accept(f.type)
                self.session = f.session
                self._skey = P.session_key(self._key, nonce, ack.bench_nonce, f.session)
                self.ack = ack
                y = ack.y0
                self.last = Measurement(y[0], y[1], y[2], y[3], 0, 0.0, 0.0)
                self._last_rx_wall = self._last_sample_wall = time.perf_counter()
                return ack
        if wrong_key:
            raise GatewayError(f"the bench at {self.where} answered but its HELLO_ACK does not verify with the key "
                               f"in {self.key_label} (key id {P.key_id(self._key)}): wrong key; nothing was actuated")
        raise GatewayError(f"no authenticated answer from a bench at {self.where} to {self.retries + 1} HELLO(s) "
                           f"in {(self.retries + 1) * per_attempt:g} s: is the bench running, on that port, "
                           f"with the key in {self.key_label}? nothing was actuated")

    def step(self, t: float, h: float, tau: float, d1: float = 0.0, d2: float = 0.0) -> Measurement:
        """Send the command for the step ``[t, t+h)`` and return the measurement the gateway outputs."""
        if self._skey is None:
            raise GatewayError("step before a successful handshake")
        self._seq += 1
        seq = self._seq
        data = P.encode(P.Command(t, h, tau, d1, d2), self._skey, self.session, seq)
        if self.mode == P.Mode.LOCKSTEP:
            return self._step_lockstep(seq, data, t)
        return self._step_realtime(seq, data, t)

    def _accept_reply(self, f, msg, seq: int, t_sent: float, first_send: bool) -> bool:
        if f.type is P.MsgType.ERROR:
            raise GatewayError(f"bench at {self.where} refused COMMAND seq={seq}: {msg.text}")
        if f.type is not P.MsgType.REPLY:
            return False
        if msg.echo_seq != seq:
            self.counters.reject("stale_reply")
            return False
        if first_send:  # Karn's rule: only unambiguous samples
            self._rtt_sample(time.perf_counter() - t_sent)
        return True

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
                if isinstance(got, P.Frame):
                    continue
                f, msg = got
                if self._accept_reply(f, msg, seq, now, attempt == 0):
                    if msg.status & P.Status.FAULT:
                        raise GatewayError(f"bench fault reported in the reply to COMMAND seq={seq} at t={t:.9g} s "
                                           f"(status 0x{msg.status:x}); torque set to 0 by the bench")
                    self.last = Measurement(msg.theta1, msg.dtheta1, msg.theta2, msg.dtheta2, msg.status,
                                            msg.bench_time, 0.0, attempt + 1)
                    self._last_rx_wall = time.perf_counter()
                    return self.last
            rto *= 2.0
        raise GatewayTimeout(f"no reply from the bench at {self.where} to COMMAND seq={seq} at t={t:.9g} s after "
                             f"{attempt + 1} attempt(s) within step_timeout={self.step_timeout:g} s")

    def _step_realtime(self, seq: int, data: bytes, t: float) -> Measurement:
        t_sent = time.perf_counter()
        self._send(data)
        deadline = t_sent + self.stale_after
        fresh = False
        while True:
            got = self._recv(deadline)
            if got is None:
                break
            if isinstance(got, P.Frame):
                continue
            f, msg = got
            if f.type is P.MsgType.ERROR:
                raise GatewayError(f"bench at {self.where} reported an error: {msg.text}")
            if f.type is not P.MsgType.REPLY or msg.bench_time < (self.last.bench_time if self.last else 0.0):
                continue
            now = time.perf_counter()
            rtt = now - t_sent
            self._last_sample_wall = now - rtt / 2.0 - msg.sample_age if msg.echo_seq == seq else \
                now - msg.sample_age
            self.last = Measurement(msg.theta1, msg.dtheta1, msg.theta2, msg.dtheta2, msg.status, msg.bench_time)
            self._last_rx_wall = now
            if msg.echo_seq == seq:
                self._rtt_sample(rtt)
                fresh = True
                break
        now = time.perf_counter()
        m = self.last
        m.data_age = max(0.0, now - self._last_sample_wall)
        if not fresh:
            self.counters["rt.no_reply"] += 1
        m.status = (m.status & ~P.Status.STALE) | (P.Status.STALE if (not fresh or m.data_age > self.stale_after) else 0)
        if m.status & P.Status.STALE:
            self.counters["rt.stale"] += 1
        if now - self._last_rx_wall > self.step_timeout:
            raise GatewayTimeout(f"no reply from the bench at {self.where} for {now - self._last_rx_wall:.3f} s "
                                 f"(step_timeout={self.step_timeout:g} s) at COMMAND seq={seq}, t={t:.9g} s")
        if m.status & P.Status.FAULT:
            raise GatewayError(f"bench fault reported at COMMAND seq={seq}, t={t:.9g} s (status 0x{m.status:x})")
        return m

    def heartbeat(self, timeout: float = 0.5) -> float | None:
        """Send a HEARTBEAT and return the round-trip time [s], or None without an answer."""
        if self._skey is None:
            return None
        self._seq += 1
        t0 = time.perf_counter()
        self._send(P.encode(P.Heartbeat(0.0, 0, 0), self._skey, self.session, self._seq))
        end = t0 + timeout
        while True:
            got = self._recv(end)
            if got is None:
                return None
            if not isinstance(got, P.Frame) and got[0].type is P.MsgType.HEARTBEAT and got[1].echo_seq == self._seq:
                return time.perf_counter() - t0

    def close(self, wait: float = 0.05) -> None:
        """Send BYE (best effort, brief wait for the bench's BYE) and close the socket. Idempotent."""
        if self.sock is None:
            return
        try:
            if self._skey is not None:
                self._seq += 1
                self._send(P.encode(P.Bye(0), self._skey, self.session, self._seq))
                end = time.perf_counter() + wait
                while True:
                    got = self._recv(end)
                    if got is None or (not isinstance(got, P.Frame) and got[0].type is P.MsgType.BYE):
                        break
        finally:
            self._skey = None
            self.sock.close()
            self.sock = None
            self._key = b""

    def __enter__(self) -> "GatewayClient":
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
