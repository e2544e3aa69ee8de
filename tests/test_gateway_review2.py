"""IWGP/3: one regression test per finding of the second gateway review (F1-F12,
``../shared/notes/gateway-review-2.md``), each on the Python bench and the C bench: the same
datagram sequence, the same decisions. The benches run as real subprocesses on 127.0.0.1 (port 0);
every test is bounded in time and datagram count. Rule numbers refer to docs/gateway-protocol.md.
"""

from __future__ import annotations

import heapq
import math
import os
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from iwip_fmu.gateway import protocol as P
from iwip_fmu.gateway.benchproc import BenchProcess, Relay, pythonpath
from iwip_fmu.gateway.client import GatewayClient, GatewayError, GatewayStale
from iwip_fmu.gateway.plantcfg import config_dict
from iwip_fmu.model.plant import Plant, PlantConfig

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "firmware" / "tests"))
import fwbuild  # noqa: E402

pytestmark = [pytest.mark.network, pytest.mark.integration]

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))
NAN, INF = float("nan"), float("inf")


@pytest.fixture(scope="module")
def key_file(tmp_path_factory):
    return P.write_key(tmp_path_factory.mktemp("keys") / "bench.key")


@pytest.fixture(params=["python", "c"])
def bench_cls(request):
    """The bench process class: ``iwip-fmu bench`` or the C bench (firmware/build/iwip-bench)."""
    if request.param == "python":
        return BenchProcess
    fwbuild.make_bench()
    return fwbuild.c_bench_class()


class Wire:
    """A UDP socket that speaks IWGP/3 to a bench process by hand (the key is the test's)."""

    def __init__(self, port: int, key: bytes):
        self.bench = ("127.0.0.1", port)
        self.key = key
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.seq = 0

    def send(self, d: bytes) -> None:
        self.sock.sendto(d, self.bench)

    def recv(self, timeout: float = 2.0) -> bytes | None:
        r, _, _ = select.select([self.sock], [], [], timeout)
        return self.sock.recv(4096) if r else None

    def answer(self, key: bytes | None = None, timeout: float = 2.0):
        d = self.recv(timeout)
        if d is None:
            return None, None
        f = P.parse(d)
        if f.type is P.MsgType.ERROR and f.zero_tag:
            return f, f.unauthenticated()
        return f, f.verify(key or self.key)

    def hello(self, nonce: bytes, mode=0, config=None, cookie=None) -> bytes:
        ct, ck = cookie if cookie else (0, None)
        d = P.encode(P.Hello(nonce, mode, 1e-3, config, ct, ck), self.key, 0, 0)
        self.send(d)
        return d

    def offer(self, mode=0, config=None, nonce=None):
        """HELLO → COOKIE → HELLO with the cookie; returns (nonce, cookie HELLO, frame, answer)."""
        nonce = nonce or P.new_nonce()
        self.hello(nonce, mode, config)
        f, k = self.answer()
        assert f is not None and f.type is P.MsgType.COOKIE and k.nonce == nonce
        d = self.hello(nonce, mode, config, (k.cookie_time, k.cookie))
        f, a = self.answer()
        return nonce, d, f, a

    def connect(self, mode=0, config=None):
        nonce, d, f, ack = self.offer(mode, config)
        assert f.type is P.MsgType.HELLO_ACK, (f.type, ack)
        self.sid, self.ack, self.nonce, self.recorded = f.session, ack, nonce, d
        self.kc, self.kb = P.session_keys(self.key, nonce, ack.bench_nonce, f.session)
        self.seq = 0
        return self

    def confirm(self):
        self.seq += 1
        self.send(P.encode(P.Heartbeat(0.0, 0, 0), self.kc, self.sid, self.seq))
        f, hb = self.answer(self.kb)
        assert f is not None and f.type is P.MsgType.HEARTBEAT and hb.echo_seq == self.seq
        return hb

    def command(self, t=0.0, h=1e-3, tau=0.0, d1=0.0, d2=0.0, basis=0.0, seq=None, wait=2.0):
        if seq is None:
            self.seq += 1
            seq = self.seq
        self.send(P.encode(P.Command(t, h, tau, d1, d2, basis), self.kc, self.sid, seq))
        f, r = self.answer(self.kb, wait)
        return r if f is not None and f.type is P.MsgType.REPLY else None

    def close(self):
        self.sock.close()


def _bad_config():
    """Passes every bound but its initial measurement overflows (the review's F3/F4 trigger)."""
    return {**config_dict(), "theta1_0": 0.3, "noise_std": 1e308, "seed": 2}


# --------------------------------------------------------------------------- F1


def test_f1_replayed_hello_creates_and_evicts_nothing(bench_cls, key_file):
    """R23a, R23b: recorded HELLOs (plain and with their cookie), replayed from another address, by the
    path with the gateway's address after a newer handshake, and after a bench restart: COOKIEs or
    drops, never a pending session; the real client confirms its pending session."""
    key = P.load_key(key_file)
    with bench_cls(key_file) as b:
        a = Wire(b.port, key)
        old = a.connect()  # a pending session; its cookie-HELLO is recorded
        rec_plain = P.encode(P.Hello(old.nonce, 0, 1e-3, None), key, 0, 0)
        rec_cookie = old.recorded
        a2 = Wire(b.port, key)
        a2.sock.close()
        a2.sock = a.sock  # the client restarts its handshake from the same address (fresh nonce)
        a2.connect()
        attacker = Wire(b.port, key)
        for _ in range(3):
            attacker.send(rec_plain)
            attacker.send(rec_cookie)  # bound to a's address: invalid here
        kinds = [P.parse(attacker.recv()).type for _ in range(6)]
        assert kinds == [P.MsgType.COOKIE] * 6
        a.send(rec_cookie)  # from the path, with the gateway's address: older than the pending one
        assert a.recv(0.3) is None
        a2.confirm()  # the pending session survived every replay
        assert a2.command(tau=0.1, basis=0.0) is not None
        a2.close()
        attacker.close()
        counts = b.stop()
    assert counts["session.opened"] == 1 and counts["session.pending"] == 2
    assert counts["cookie.sent"] == 2 + 6 and counts["cookie.invalid"] == 3
    assert counts["rejected.replayed"] == 1 and counts.get("session.taken_over", 0) == 0
    # after a restart (same key) the recordings are worth nothing
    with bench_cls(key_file) as b:
        w = Wire(b.port, key)
        w.send(rec_cookie)
        w.send(rec_plain)
        assert [P.parse(w.recv()).type for _ in range(2)] == [P.MsgType.COOKIE] * 2
        w.close()
        counts = b.stop()
    assert counts.get("session.pending", 0) == 0 and counts["cookie.invalid"] == 1


class Injector(Relay):
    """The review's F1 attacker: forwards everything and, right after each HELLO it sees, sends a
    recorded HELLO from its own socket (and the recorded cookie-HELLO with the gateway's address)."""

    def __init__(self, bench_port: int, recorded: list[bytes]):
        self.recorded, self.injected = recorded, 0
        self.side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.side.bind(("127.0.0.1", 0))
        super().__init__(bench_port, c2b=self._c2b)

    def _c2b(self, d: bytes):
        out = [d]
        if len(d) == P.SIZE[P.MsgType.HELLO] and d[5] == P.MsgType.HELLO:
            for r in self.recorded:
                self.side.sendto(r, ("127.0.0.1", self.back.getpeername()[1]))
                out.append(r)  # and through the path, as the gateway
                self.injected += 2
        return out

    def close(self):
        super().close()
        self.side.close()


def test_f1_gateway_connects_despite_hello_injection(bench_cls, key_file):
    """End to end with the real GatewayClient: an observer injecting recorded HELLOs after each HELLO
    it sees (from its own socket and through the path) no longer blocks the handshake."""
    key = P.load_key(key_file)
    with bench_cls(key_file) as b:
        relay = Relay(b.port)
        c = GatewayClient("127.0.0.1", relay.port, key, step_timeout=1.0, retries=5)
        c.connect()
        c.step(0.0, 1e-3, 0.1)
        c.close()
        recorded = [d for d in relay.seen_c2b if d[5] == P.MsgType.HELLO]
        relay.close()
        assert len(recorded) == 2  # the plain HELLO and the one with the cookie
        inj = Injector(b.port, recorded)
        c = GatewayClient("127.0.0.1", inj.port, key, step_timeout=1.0, retries=5)
        t0 = time.perf_counter()
        c.connect()
        took = time.perf_counter() - t0
        assert c.step(0.0, 1e-3, 0.1).status == 0
        c.close()
        inj.close()
        counts = b.stop()
    assert inj.injected >= 4 and took < 3.0
    assert c.counters.get("handshake.unconfirmed", 0) == 0
    assert counts["session.opened"] == 2 and counts.get("session.taken_over", 0) == 0


def test_f1_gateway_restarts_with_a_fresh_nonce_when_not_confirmed(bench_cls, key_file):
    """R27: the path drops every HEARTBEAT of the first offered session (as if a replay had replaced
    it): the gateway starts a new handshake with a fresh nonce and connects; when no round is ever
    confirmed, the error names the sessions and says what happened."""
    key = P.load_key(key_file)
    state = {"first": None, "nonces": set()}

    def c2b(d):
        f = P.parse(d)
        if f.type is P.MsgType.HELLO:
            state["nonces"].add(d[16:32])
        if f.type is P.MsgType.HEARTBEAT and f.session in (state["first"], state.get("all")):
            return []
        return [d]

    def b2c(d):
        f = P.parse(d)
        if f.type is P.MsgType.HELLO_ACK and state["first"] is None:
            state["first"] = f.session
        return [d]

    with bench_cls(key_file) as b:
        relay = Relay(b.port, c2b=c2b, b2c=b2c)
        c = GatewayClient("127.0.0.1", relay.port, key, step_timeout=0.5, retries=1)
        c.connect()
        assert c.session != state["first"] and c.step(0.0, 1e-3, 0.1).status == 0
        assert c.counters["handshake.unconfirmed"] == 1 and len(state["nonces"]) == 2
        c.close()
        relay.c2b = lambda d: [] if P.parse(d).type is P.MsgType.HEARTBEAT else [d]
        c = GatewayClient("127.0.0.1", relay.port, key, step_timeout=0.5, retries=1)
        with pytest.raises(GatewayError) as e:
            c.connect()
        relay.close()
        b.stop()
    msg = str(e.value)
    assert "did not answer in session(s)" in msg and "3 handshakes" in msg, msg
    assert "fresh nonce" in msg and "replaced" in msg and "nothing was actuated" in msg, msg


# --------------------------------------------------------------------------- F2


class DelayRelay(Relay):
    """Holds every COMMAND for ``delay`` seconds, in order (nothing dropped or forged); the rest passes."""

    def __init__(self, bench_port: int, delay: float):
        self.delay, self._q, self._n = delay, [], 0
        self.replies: list[P.Reply] = []
        super().__init__(bench_port, c2b=self._hold, b2c=self._seen)
        self._pump = threading.Thread(target=self._release, daemon=True)
        self._pump.start()

    def _hold(self, d: bytes):
        if d[5] != P.MsgType.COMMAND:
            return [d]
        self._n += 1
        heapq.heappush(self._q, (time.perf_counter() + self.delay, self._n, d))
        return []

    def _seen(self, d: bytes):
        f = P.parse(d)
        if f.type is P.MsgType.REPLY:
            self.replies.append(f.unauthenticated())
        return [d]

    def _release(self):
        while not self._stop:
            now = time.perf_counter()
            while self._q and self._q[0][0] <= now:
                try:
                    self.back.send(heapq.heappop(self._q)[2])
                except OSError:
                    pass
            time.sleep(0.0002)


def _rt_loop(c: GatewayClient, seconds: float):
    """Drive the real-time client at 1 kHz for ``seconds`` with a PD-like torque on theta1."""
    t0 = time.perf_counter()
    k = 0
    m = c.last
    while time.perf_counter() - t0 < seconds:
        tau = max(-1.0, min(1.0, 20.0 * m.theta1 + 2.0 * m.dtheta1))
        m = c.step(k * 1e-3, 1e-3, tau)
        k += 1
        time.sleep(
            max(0.0, t0 + k * 1e-3 - time.perf_counter())
        )  # (sleep: the relay needs the GIL)
    return k


def test_f2_delayed_commands_are_never_actuated_and_the_gateway_fails(bench_cls, key_file):
    """R44, R44c: every COMMAND held 150 ms on the path: the bench applies torque 0 with WATCHDOG for
    every command whose sample is older than its 20 ms watchdog, and the gateway fails naming the
    stale torque (age and limit) instead of going on."""
    key = P.load_key(key_file)
    with bench_cls(key_file, "--mode", "realtime") as b:
        relay = DelayRelay(b.port, 0.150)
        c = GatewayClient(
            "127.0.0.1", relay.port, key, mode=1, step_timeout=0.5, stale_after=1.5e-3
        )
        c.connect()
        with pytest.raises(GatewayStale) as e:
            _rt_loop(c, 5.0)
        c.close()
        relay.close()
        counts = b.stop()
    msg = str(e.value)
    assert "stale torque" in msg and "watchdog 0.02 s" in msg and "old" in msg, msg
    age = float(msg.split("measurement ")[1].split(" s old")[0])
    assert 0.12 < age < 1.0, msg
    late = [r for r in relay.replies if r.bench_time > 0.030]
    assert late and all(r.tau_applied == 0.0 for r in late)
    assert any(r.status & P.Status.WATCHDOG for r in late)
    assert counts["safety.watchdog_trips"] >= 1


def test_f2_without_delay_the_realtime_loop_runs(bench_cls, key_file):
    """The control of the test above: the same loop through a relay without delay does not fail."""
    key = P.load_key(key_file)
    with bench_cls(key_file, "--mode", "realtime") as b:
        relay = DelayRelay(b.port, 0.0)
        c = GatewayClient("127.0.0.1", relay.port, key, mode=1, step_timeout=0.5)
        c.connect()
        n = _rt_loop(c, 1.0)
        c.close()
        relay.close()
        b.stop()
    assert n > 500 and c.command_age < 0.02


def test_f2_basis_bounds_the_age_at_the_bench(bench_cls, key_file):
    """R44: a real-time COMMAND naming a sample older than the watchdog gets WATCHDOG and tau_applied
    0 (whatever its arrival); a fresh basis actuates again; a basis naming no sample yet is FAULT 6;
    lockstep ignores the basis."""
    key = P.load_key(key_file)
    with bench_cls(key_file) as b:
        w = Wire(b.port, key).connect(mode=1)
        first = w.command(tau=0.5, basis=0.0)
        assert first.tau_applied == 0.5 and first.status == 0
        time.sleep(0.040)
        r = w.command(tau=0.5, basis=0.0)  # computed from the first sample, now 40 ms old
        assert r.tau_applied == 0.0 and r.status & P.Status.WATCHDOG
        r = w.command(tau=0.5, basis=r.bench_time)  # from the latest sample: applied
        assert r.tau_applied == 0.5 and not r.status & P.Status.FAULT
        r = w.command(tau=0.5, basis=r.bench_time + 1.0)
        assert r.status & P.Status.FAULT and P.fault_cause(r.status) == P.FaultCause.BASIS
        assert r.tau_applied == 0.0
        w.close()
        ls = Wire(b.port, key).connect(mode=0)
        ls.confirm()
        r = ls.command(tau=0.5, basis=1e300)
        assert r.status == 0 and r.tau_applied == 0.5
        ls.close()
        b.stop()


# --------------------------------------------------------------------------- F3, F4


def test_f3_refused_hello_leaves_the_other_clients_pending_session(bench_cls, key_file):
    """R22a: client A has a pending session; client B's HELLO with a configuration whose y0 overflows
    is refused; A confirms and steps on its own plant (the core plant's numbers)."""
    key = P.load_key(key_file)
    cfg = {**config_dict(), "theta1_0": 0.05}
    with bench_cls(key_file) as b:
        a = Wire(b.port, key).connect(config=cfg)
        bw = Wire(b.port, key)
        _, _, f, err = bw.offer(config=_bad_config())
        assert f.type is P.MsgType.ERROR and err.code == P.ErrorCode.CONFIG
        assert err.text == "initial measurement is not finite"
        a.confirm()
        r = a.command(tau=0.1)
        plant = Plant(PlantConfig(), (0.05, 0.0, 0.0, 0.0))
        assert r.status == 0
        assert (r.theta1, r.dtheta1, r.theta2, r.dtheta2) == plant.step(0.1, 0.0, 0.0, 1e-3)
        a.close()
        bw.close()
        counts = b.stop()
    assert counts["refused.HELLO"] == 1 and counts.get("session.pending_discarded", 0) == 0


def test_f4_nonfinite_y0_is_refused_on_both_benches(bench_cls, key_file):
    """R22: the HELLO whose y0 overflows gets ERROR CONFIG (never a HELLO_ACK) and takes no slot."""
    key = P.load_key(key_file)
    with bench_cls(key_file) as b:
        w = Wire(b.port, key)
        _, _, f, err = w.offer(config=_bad_config())
        assert f.type is P.MsgType.ERROR and err.code == P.ErrorCode.CONFIG
        assert "not finite" in err.text
        w.close()
        counts = b.stop()
    assert counts.get("session.pending", 0) == 0 and counts["refused.HELLO"] == 1


# --------------------------------------------------------------------------- F5


def test_f5_state_overflow_is_cause_state_once(bench_cls, key_file):
    """R50: an overflowing state is FAULT cause 4 STATE on both benches; the REPLY repeats the last
    finite measurement; in real time it is logged once and the ticks go on counting."""
    key = P.load_key(key_file)
    cfg = {**config_dict(), "g": 1e308, "theta1_0": 0.05}  # the first step overflows
    with bench_cls(key_file) as b:
        w = Wire(b.port, key).connect(config=cfg)
        w.confirm()
        r = w.command(tau=0.0, d1=100.0)
        assert r.status == P.Status.FAULT | (P.FaultCause.STATE << P.FAULT_CAUSE_SHIFT)
        assert P.finite(r.theta1, r.dtheta1, r.theta2, r.dtheta2) and r.tau_applied == 0.0
        w.close()
        rt = Wire(b.port, key).connect(mode=1, config=cfg)
        r = rt.command(tau=0.0, d1=100.0)
        time.sleep(0.5)
        r = rt.command(tau=0.0, basis=r.bench_time)
        assert P.fault_cause(r.status) == P.FaultCause.STATE and P.finite(r.theta1, r.dtheta1)
        assert r.bench_time > 0.3  # the clock goes on
        rt.close()
        counts = b.stop()
        lines = [ln for ln in b.stderr.splitlines() if "FAULT" in ln]
    assert counts.get("safety.exception", 0) == 0 and counts["rt.ticks"] > 300
    assert len(lines) == 2, lines  # one per session


# --------------------------------------------------------------------------- F6


class ForgingRelay(Relay):
    """Holds ``K`` (the test's): derives the session's K_b2c from the handshake it forwards and
    rewrites the first REPLY with a non-finite measurement, re-tagged (a K_b2c holder, F6)."""

    def __init__(self, bench_port: int, key: bytes):
        self.key, self.nonce, self.kb, self.forged = key, None, None, 0
        super().__init__(bench_port, c2b=self._c2b, b2c=self._b2c)

    def _c2b(self, d):
        if d[5] == P.MsgType.HELLO:
            self.nonce = d[16:32]
        return [d]

    def _b2c(self, d):
        f = P.parse(d)
        if f.type is P.MsgType.HELLO_ACK:
            ack = f.verify(self.key)
            self.kb = P.session_keys(self.key, self.nonce, ack.bench_nonce, f.session)[1]
        elif f.type is P.MsgType.REPLY and not self.forged:
            r = f.verify(self.kb)
            bad = P.Reply(r.echo_seq, 0, r.bench_time, NAN, r.theta2, INF, r.dtheta2, 0.0, 0.0)
            self.forged += 1
            return [P.encode(bad, self.kb, f.session, f.seq)]
        return [d]


def test_f6_nonfinite_reply_fails_the_step(bench_cls, key_file):
    """R28a: an authentic REPLY with NaN/inf fails the gateway's step naming it; nothing non-finite
    reaches the outputs."""
    key = P.load_key(key_file)
    with bench_cls(key_file) as b:
        relay = ForgingRelay(b.port, key)
        c = GatewayClient("127.0.0.1", relay.port, key, step_timeout=0.5)
        c.connect()
        with pytest.raises(GatewayError, match="non-finite value"):
            c.step(0.0, 1e-3, 0.1)
        assert P.finite(c.last.theta1, c.last.dtheta1)
        c.close()
        relay.close()
        b.stop()
    assert relay.forged == 1 and c.counters["rejected.nonfinite"] == 1


# --------------------------------------------------------------------------- F7


def test_f7_replays_cause_no_log_flood(bench_cls, key_file):
    """R22b: 1000 replays of a recorded refused HELLO without its cookie: 1000 COOKIEs, no log line;
    300 replays of its cookie-HELLO from the path (within the cookie's 2 s): a few lines, the rest
    counted log.suppressed."""
    key = P.load_key(key_file)
    cfg = {**config_dict(), "i1": -1.0}
    with bench_cls(key_file) as b:
        w = Wire(b.port, key)
        nonce, rec, f, err = w.offer(config=cfg)
        assert f.type is P.MsgType.ERROR
        plain = P.encode(P.Hello(nonce, 0, 1e-3, cfg), key, 0, 0)
        t0 = time.perf_counter()
        for i in range(300):
            w.send(rec)
            if i % 50 == 0:
                time.sleep(0.002)
        took = time.perf_counter() - t0
        for _ in range(1000):
            w.send(plain)
        time.sleep(0.3)
        w.close()
        counts = b.stop()
        lines = [ln for ln in b.stderr.splitlines() if "refused" in ln and "counts" not in ln]
    assert counts["cookie.sent"] >= 1 + 900  # (a few datagrams may be lost on a loaded loopback)
    assert len(lines) <= 2 + took / 0.1, (len(lines), took)
    assert counts["log.suppressed"] + len(lines) == counts["refused.HELLO"]


# --------------------------------------------------------------------------- F8


def test_f8_forged_auth_hint_and_a_lost_answer_do_not_blame_the_key(bench_cls, key_file):
    """R34: the path forges this HELLO's AUTH advisory and drops the first COOKIE: the gateway keeps
    retrying and connects (it blames the key only when every attempt drew a hint)."""
    key = P.load_key(key_file)
    state = {"dropped": 0}

    def b2c(d):
        if d[5] == P.MsgType.COOKIE and not state["dropped"]:
            state["dropped"] += 1
            return []
        return [d]

    with bench_cls(key_file) as b:
        relay = Relay(b.port, b2c=b2c)

        def c2b(d):
            if d[5] == P.MsgType.HELLO and not state.get("hinted"):
                state["hinted"] = True
                err = P.Error(P.ErrorCode.AUTH, d[16:32], "HELLO tag does not verify: wrong key")
                relay.inject_to_client(P.encode(err, None, 0, 0))
            return [d]

        relay.c2b = c2b
        c = GatewayClient("127.0.0.1", relay.port, key, step_timeout=0.5, retries=3)
        c.connect()
        assert c.step(0.0, 1e-3, 0.1).status == 0
        c.close()
        relay.close()
        b.stop()
    assert state["dropped"] == 1 and c.counters["auth_hint"] == 1


# --------------------------------------------------------------------------- F9, F10


def _bench_cli(bench_cls, *args, timeout=30):
    if bench_cls is BenchProcess:
        cmd = [sys.executable, "-m", "iwip_fmu.orchestration.cli", "bench", *args]
    else:
        cmd = [str(fwbuild.BENCH), *args]
    env = dict(os.environ, PYTHONPATH=pythonpath())
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def test_f9_force_rotation_uses_an_unpredictable_temporary_name(bench_cls, tmp_path):
    """R63: the names an attacker can predict (``FILE.tmp-PID``, ``FILE.tmp``) pre-created as links
    do not block --gen-key --force; the key changes, nothing is written through a link, no
    temporary file is left."""
    path = tmp_path / "k.key"
    P.write_key(path)
    old = path.read_text()
    victim = tmp_path / "victim"
    victim.write_text("untouched")
    for pid in range(os.getpid(), os.getpid() + 200):
        os.symlink(victim, tmp_path / f"k.key.tmp-{pid}")
    os.symlink(victim, tmp_path / "k.key.tmp")
    before = set(os.listdir(tmp_path))
    r = _bench_cli(
        bench_cls,
        "--key-file",
        str(path),
        "--gen-key",
        "--force",
        "--port",
        "0",
        "--exit-after",
        "0",
    )
    assert r.returncode == 0, r.stderr
    assert path.read_text() != old and len(P.load_key(path)) == 32
    assert victim.read_text() == "untouched" and set(os.listdir(tmp_path)) == before


@pytest.mark.parametrize(
    "args, opt",
    [(["--host", ""], "--host"), (["--host", "localhost"], "--host")]
    + [(["--port", p], "--port") for p in ("-1", "65536")],
)
def test_f10_host_and_port_are_validated(bench_cls, key_file, args, opt):
    """Both benches refuse an empty or non-numeric --host and a --port outside 0..65535 with one line
    naming the option (no traceback), before binding anything."""
    r = _bench_cli(bench_cls, "--key-file", str(key_file), *args, "--exit-after", "0")
    err = r.stderr.strip().splitlines()
    assert r.returncode != 0 and "ready" not in r.stdout
    assert len(err) == 1 and opt in err[0] and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("args", [["--host", "localhost"], ["--port", "65536"]])
def test_f10_a_refused_option_writes_no_key(bench_cls, tmp_path, args):
    """--gen-key with a refused --host or --port: one line naming the option, and no key file left
    behind (the options are checked before the key is written), on both benches."""
    path = tmp_path / "new.key"
    r = _bench_cli(bench_cls, "--key-file", str(path), "--gen-key", *args, "--exit-after", "0")
    assert r.returncode != 0 and args[0] in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not path.exists() and list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- F11, F12


def test_f11_advisories_per_fixed_window(bench_cls, key_file):
    """R33 (fixed window, as the spec now says): 150 bad-tag HELLOs from 150 sources within one window
    give at most 100 advisories, every HELLO is counted, and the counts add up on both benches."""
    with bench_cls(key_file) as b:
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(150)]
        bad = P.encode(P.Hello(P.new_nonce(), 0, 1e-3, None), OTHER, 0, 0)
        for s in socks:
            s.bind(("127.0.0.1", 0))
            s.sendto(bad, ("127.0.0.1", b.port))
        time.sleep(0.3)
        got = 0
        for s in socks:
            s.setblocking(False)
            try:
                s.recv(4096)
                got += 1
            except BlockingIOError:
                pass
            s.close()
        counts = b.stop()
    assert 0 < got == counts["advisory.sent"] <= 100
    assert counts["advisory.sent"] + counts["advisory.suppressed"] == counts["rejected.auth"]
    assert counts["rejected.auth"] >= 140


def test_f12_reserved_seq_is_dropped(bench_cls, key_file):
    """R36b: a COMMAND with seq 2^32-1 is dropped (replayed) and the session goes on with the next."""
    key = P.load_key(key_file)
    with bench_cls(key_file) as b:
        w = Wire(b.port, key).connect()
        w.confirm()
        assert w.command(tau=0.1, seq=P.SEQ_MAX, wait=0.3) is None
        r = w.command(tau=0.1)
        assert r is not None and r.status == 0 and r.echo_seq == 2
        w.close()
        counts = b.stop()
    assert counts["rejected.replayed"] == 1 and counts["accepted.COMMAND"] == 1


def test_same_datagrams_same_decisions_on_both_benches(key_file):
    """One scripted sequence (F1, F3, F4, F12 and the basis of F2) against both benches: the
    answers' types, codes, statuses and torques are equal, and so are the decision counts."""
    fwbuild.make_bench()
    key = P.load_key(key_file)
    logs, keep = [], ("accepted", "rejected", "cookie.sent", "cookie.invalid", "refused.HELLO")
    for cls in (BenchProcess, fwbuild.c_bench_class()):
        out = []
        with cls(key_file) as b:
            a = Wire(b.port, key).connect(config={**config_dict(), "theta1_0": 0.05})
            x = Wire(b.port, key)
            x.send(a.recorded)  # the pending session's HELLO from another address: dropped (R23)
            out.append(x.recv(0.3))
            x.send(P.encode(P.Hello(P.new_nonce(), 0, 1e-3, None), key, 0, 0))
            out.append(P.parse(x.recv()).type.name)
            _, _, f, e = x.offer(config=_bad_config())
            out.append((f.type.name, e.code, e.text))
            a.confirm()
            for k, tau in enumerate((0.1, 7.0, -9.0, 1e308, 0.2)):
                r = a.command(t=k * 1e-3, tau=tau, basis=math.nan)
                out.append((r.status, r.tau_applied, r.theta1, r.dtheta1))
            out.append(a.command(tau=0.1, seq=P.SEQ_MAX, wait=0.3))
            a.close()
            x.close()
            counts = b.stop()
        logs.append((out, {k: v for k, v in counts.items() if k.startswith(keep)}))
    assert logs[0] == logs[1]


# --------------------------------------------------------------------------- end to end (HIL runs)


@pytest.fixture(scope="module")
def loop_dir(tmp_path_factory):
    """The loop FMUs and HardwareGateway.fmu (as tests/test_gateway_master.py builds them)."""
    from test_gateway_master import loop_dir as make_loop_dir

    return make_loop_dir.__wrapped__(tmp_path_factory)


def _hil(loop_dir, key_file, port, stop_time, **plant):
    import dataclasses

    from iwip_fmu.orchestration.scenario import load_scenario

    sc = load_scenario("paper_dostw_gateway", fmu_dir=loop_dir)
    sv = {c: dict(v) for c, v in sc.start_values.items()}
    sv.setdefault("plant", {}).update(key_file=str(key_file), port=port, **plant)
    return dataclasses.replace(sc, start_values=sv, stop_time=stop_time)


def test_f1_hil_run_with_replayed_hello_injection_is_byte_identical(
    bench_cls, key_file, loop_dir, tmp_path
):
    """F1 end to end: `paper_dostw_gateway` (2 s) through an observer that injects a recorded HELLO
    pair after every HELLO it sees completes, and its results are bit for bit the plant-FMU run's."""
    import dataclasses

    import numpy as np

    from iwip_fmu.orchestration.master import Master
    from iwip_fmu.orchestration.scenario import load_scenario

    plant_sc = dataclasses.replace(load_scenario("paper_dostw", fmu_dir=loop_dir), stop_time=2.0)
    want = Master(ROOT / "orchestration" / "SystemStructure.ssd", loop_dir)
    want = want.run(plant_sc, out_dir=tmp_path / "plant", figure=False).results
    key = P.load_key(key_file)
    with bench_cls(key_file) as b:
        rec = Relay(b.port)
        c = GatewayClient("127.0.0.1", rec.port, key, step_timeout=1.0)
        c.connect()  # run 1, recorded by the observer
        c.close()
        recorded = [d for d in rec.seen_c2b if d[5] == P.MsgType.HELLO]
        rec.close()
        inj = Injector(b.port, recorded)
        sc = _hil(loop_dir, key_file, inj.port, 2.0)
        t0 = time.perf_counter()
        got = Master(sc.system, loop_dir).run(sc, out_dir=tmp_path / "hil", figure=False).results
        took = time.perf_counter() - t0
        inj.close()
        counts = b.stop()
    for col in want:
        np.testing.assert_array_equal(got[col], want[col], err_msg=col)
    assert inj.injected >= 4 and counts["session.opened"] == 2 and took < 60
    assert counts.get("session.pending_discarded", 0) == 0


def test_f2_hil_realtime_run_with_delayed_commands_stops_naming_the_stale_torque(
    bench_cls, key_file, loop_dir, tmp_path
):
    """F2 end to end: the HIL run in real time (paced to wall time), every COMMAND held 150 ms on the
    path: the master stops with the gateway's fmi2Error naming the stale torque, its age and the
    limit, instead of exiting 0; the rows before the failing step are kept."""
    from iwip_fmu.orchestration.master import CosimError, Master
    from iwip_fmu.orchestration.pacing import Pacer

    with bench_cls(key_file, "--mode", "realtime") as b:
        relay = DelayRelay(b.port, 0.150)
        sc = _hil(loop_dir, key_file, relay.port, 4.0, mode=1, step_timeout=0.5)
        out = tmp_path / "rt"
        with pytest.raises(CosimError) as e:
            Master(sc.system, loop_dir).run(sc, out_dir=out, figure=False, pacer=Pacer(1e-3))
        relay.close()
        counts = b.stop()
    msg = str(e.value)
    assert "stale torque" in msg and "watchdog 0.02 s" in msg and "s old" in msg, msg
    assert counts["safety.watchdog_trips"] >= 1
    assert all(r.tau_applied == 0.0 for r in relay.replies if r.bench_time > 0.030)
    rows = (out / "results.csv").read_text().splitlines()
    assert 1 < len(rows) < 4001, len(rows)  # stopped early, the rows before the step kept
