"""The gateway's half of the IWGP/3 handshake (R27-R29, R34 of ``docs/gateway-protocol.md``) and the
gateway's errors.

:class:`ClientHandshake` is mixed into :class:`iwip_fmu.gateway.client.GatewayClient`: one round is
HELLO with a fresh nonce, the bench's COOKIE (R23a), the HELLO again with the cookie until a valid
HELLO_ACK; AUTH advisories are hints only (R34) and "wrong key" is reported only when every attempt
drew one.
"""

from __future__ import annotations

import math
import time

from ..errors import IwipError
from . import protocol as P


class GatewayError(IwipError):
    """The gateway cannot go on (handshake refused, wrong key, bench fault, session ended...)."""


class GatewayTimeout(GatewayError):
    """No valid reply within the step timeout (lost datagrams, bench dead or stopped)."""


class GatewayStale(GatewayError):
    """Real time: the commands reach the bench too late (their measurement older than its watchdog)."""


#: handshake rounds (a fresh nonce each) when the bench does not confirm the session (R27)
HANDSHAKE_ROUNDS = 3
#: COOKIEs followed per handshake attempt (a bench re-issues one for an expired cookie)
COOKIES_PER_ATTEMPT = 4
#: real time: send times and bases of this many recent COMMANDs are kept (R44c)
SENT_WINDOW = 4096


class ClientHandshake:
    """HELLO/COOKIE/HELLO_ACK of one handshake round; needs the attributes of ``GatewayClient``."""

    def _hello_round(self, nonce: bytes, per_attempt: float) -> tuple[P.Frame, P.HelloAck]:
        """HELLO, COOKIE, HELLO with the cookie, ... until a valid HELLO_ACK (R27, R23a, R34)."""
        base = P.Hello(nonce, self.mode, self.step_size, self.config)
        hello = P.encode(base, self._key, 0, 0)
        cookie = None
        hints = 0  # attempts that drew this HELLO's AUTH advisory (R34)
        wrong_key = False
        for attempt in range(self.retries + 1):  # noqa: B007
            t_sent = time.perf_counter()
            self._send(hello)
            deadline, cookies, hinted = t_sent + per_attempt, 0, False
            while True:
                got = self._await_ack(nonce, deadline)
                if isinstance(got, P.Cookie):
                    if cookies >= COOKIES_PER_ATTEMPT or got.cookie == cookie:
                        continue
                    cookies, cookie = cookies + 1, got.cookie
                    self.counters["cookie"] += 1
                    c = P.Hello(
                        nonce, self.mode, self.step_size, self.config, got.cookie_time, cookie
                    )
                    hello = P.encode(c, self._key, 0, 0)
                    t_sent = time.perf_counter()
                    self._send(hello)
                    continue
                if got == "auth_hint":
                    hinted = True
                    continue
                if got == "ack_auth":
                    wrong_key = True
                    continue
                break
            if isinstance(got, tuple):
                self._rtt_sample(time.perf_counter() - t_sent)
                return got
            hints += hinted and cookie is None
        if wrong_key:
            raise GatewayError(
                f"the bench at {self.where} answered but its HELLO_ACK does not verify with the "
                f"key in {self.key_label} (key id {P.key_id(self._key)}): wrong key; nothing was "
                f"actuated"
            )
        if hints == self.retries + 1:  # R34: every attempt drew a hint, none an answer
            raise GatewayError(
                f"bench at {self.where} rejected the HELLO's HMAC tag: the key in {self.key_label} "
                f"(key id {P.key_id(self._key)}) is not the bench's key; nothing was actuated"
            )
        raise GatewayError(
            f"no authenticated answer from a bench at {self.where} to {self.retries + 1} HELLO(s) "
            f"in {(self.retries + 1) * per_attempt:g} s: is the bench running, on that port, "
            f"speaking IWGP/{P.VERSION} (an IWGP/1 or IWGP/2 bench does not answer), with the key in "
            f"{self.key_label}?{' (an AUTH hint came for some attempts)' if hints else ''} nothing "
            f"was actuated"
        )

    def _await_ack(self, nonce: bytes, deadline: float):
        """The next event of a handshake attempt before ``deadline``: ``(frame, ack)`` for a valid
        HELLO_ACK, a :class:`iwip_fmu.gateway.protocol.Cookie`, "auth_hint" (this HELLO's advisory), "ack_auth" (an ACK
        whose tag does not verify), or None at the deadline."""
        while True:
            f = self._recv_frame(deadline)
            if f is None:
                return None
            try:
                if f.type not in P.CLIENT_HANDSHAKE_ACCEPTS:
                    raise P.Rejected("unexpected", f.type.name)
                if f.type is P.MsgType.ERROR and f.zero_tag:
                    err = f.unauthenticated()
                    if err.code != P.ErrorCode.AUTH or err.nonce != nonce:
                        raise P.Rejected(
                            "auth", "zero-tag ERROR that is not this HELLO's AUTH advisory"
                        )
                    self.counters["auth_hint"] += 1
                    return "auth_hint"  # R34: a hint; keep waiting for a valid ACK
                try:
                    msg = f.verify(self._key)
                except P.Rejected:
                    if f.type is P.MsgType.HELLO_ACK:
                        self.counters.reject("auth")
                        return "ack_auth"
                    raise
                if msg.nonce != nonce:
                    raise P.Rejected("replayed", f"{f.type.name} for another HELLO")
            except P.Rejected as r:
                self.counters.reject(r.reason)
                continue
            self.counters.accept(f.type)
            if f.type is P.MsgType.ERROR:
                raise GatewayError(f"bench at {self.where} refused the session: {msg.text}")
            if f.type is P.MsgType.COOKIE:
                return msg
            self._check_ack(f, msg)
            return f, msg

    def _check_ack(self, f: P.Frame, ack: P.HelloAck) -> None:
        """R28: an authentic HELLO_ACK that breaks the rules fails the handshake, naming the field."""
        bad = None
        if ack.mode != self.mode:
            bad = f"mode {ack.mode} instead of the requested {self.mode}"
        elif f.session == 0:
            bad = "session id 0"
        elif not (math.isfinite(ack.period) and ack.period > 0.0):
            bad = f"period {ack.period!r}"
        elif not 0.0 <= ack.tau_limit <= P.TORQUE_BOUND:
            bad = f"tau_limit {ack.tau_limit!r}"
        elif not (math.isfinite(ack.watchdog) and ack.watchdog > 0.0):
            bad = f"watchdog {ack.watchdog!r}"
        elif not 0.0 < ack.max_step <= P.STEP_BOUND:
            bad = f"max_step {ack.max_step!r}"
        elif not P.finite(*ack.y0):
            bad = f"y0 {ack.y0!r}"
        if bad:
            raise GatewayError(
                f"bench at {self.where} sent an invalid HELLO_ACK ({bad}); nothing was actuated"
            )
