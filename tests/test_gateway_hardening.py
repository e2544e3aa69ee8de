"""IWGP/2-3 hardening: one regression test per finding of the gateway review (H1, H2, M1-M7, L1-L12),
plus the in-process receive path of the bench. Benches run in this process (``Bench.handle`` with
explicit arrival times, or ``Bench.serve`` in a thread) or as a real subprocess; 127.0.0.1 only,
every test bounded in time and datagram count. Rule numbers refer to docs/gateway-protocol.md.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time

import pytest

from iwip_fmu.errors import ParameterError
from iwip_fmu.gateway import protocol as P
from iwip_fmu.gateway.bench import ADVISORY_SOURCES, Bench, BenchConfig
from iwip_fmu.gateway.benchproc import BenchProcess, Relay, pythonpath
from iwip_fmu.gateway.client import GatewayClient, GatewayError
from iwip_fmu.gateway.plantcfg import config_dict
from iwip_fmu.model.plant import Plant, PlantConfig

pytestmark = pytest.mark.network

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))
NAN, INF = float("nan"), float("inf")


class Peer:
    """A UDP socket on 127.0.0.1 that talks to an in-process :class:`Bench` through ``handle``."""

    def __init__(self, b: Bench):
        self.b = b
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.addr = self.sock.getsockname()
        self.seq = 0

    def send(self, data: bytes, now: float = 0.0, addr=None) -> None:
        self.b.handle(data, addr or self.addr, now)

    def recv(self, key: bytes):
        return P.decode(self.sock.recv(4096), key)

    def nothing(self) -> bool:
        self.sock.settimeout(0.05)
        try:
            self.sock.recv(4096)
            return False
        except TimeoutError:
            return True
        finally:
            self.sock.settimeout(2.0)

    #: HELLOs are handled a microsecond apart, so that every cookie is later than the last (R23b)
    clock = 0

    def hello(self, mode=P.Mode.LOCKSTEP, config=None, nonce=None, now=0.0, cookie=True) -> bytes:
        """A HELLO; with ``cookie`` the whole round trip (HELLO, COOKIE, HELLO with the cookie, R23a).

        Returns the last HELLO sent (the one with the cookie)."""
        nonce = nonce or P.new_nonce()
        Peer.clock += 1
        now += Peer.clock * 1e-6
        d = P.encode(P.Hello(nonce, mode, 1e-3, config), KEY, 0, 0)
        self.send(d, now)
        if not cookie:
            return d
        f, k = self.recv(KEY)
        assert f.type is P.MsgType.COOKIE and k.nonce == nonce, f.type
        d = P.encode(P.Hello(nonce, mode, 1e-3, config, k.cookie_time, k.cookie), KEY, 0, 0)
        self.send(d, now)
        return d

    def connect(self, mode=P.Mode.LOCKSTEP, config=None, now=0.0):
        """HELLO → HELLO_ACK → HEARTBEAT seq 1 → answer: an active session; sets ``sid``, ``kc``, ``kb``."""
        nonce = P.new_nonce()
        self.hello(mode, config, nonce, now)
        f, ack = self.recv(KEY)
        assert f.type is P.MsgType.HELLO_ACK and ack.nonce == nonce
        self.sid, self.ack, self.nonce = f.session, ack, nonce
        self.kc, self.kb = P.session_keys(KEY, nonce, ack.bench_nonce, f.session)
        self.seq = 0
        self.heartbeat(now)
        f, hb = self.recv(self.kb)
        assert f.type is P.MsgType.HEARTBEAT and self.b.active.id == self.sid
        return self

    def heartbeat(self, now=0.0, deliver=True):
        self.seq += 1
        if deliver:
            self.send(P.encode(P.Heartbeat(0.0, 0, 0), self.kc, self.sid, self.seq), now)

    def basis(self, t: float, now: float) -> float:
        """The basis of an ideal gateway (R44b): lockstep ``t``; real time the latest sample the bench
        has at ``now`` (its ticks due by then run before the COMMAND is handled, R42)."""
        s = self.b.active
        if s is None or s.id != self.sid or s.mode == P.Mode.LOCKSTEP:
            return t
        if not s.started:
            return 0.0
        return int((now - s.t0) / self.b.cfg.period) * self.b.cfg.period

    def command(self, t=0.0, h=1e-3, tau=0.0, d1=0.0, d2=0.0, now=0.0, seq=None, basis=None):
        if seq is None:
            self.seq += 1
            seq = self.seq
        b = self.basis(t, now) if basis is None else basis
        self.send(P.encode(P.Command(t, h, tau, d1, d2, b), self.kc, self.sid, seq), now)
        return seq

    def reply(self):
        f, r = self.recv(self.kb)
        assert f.type is P.MsgType.REPLY, f.type
        return r

    def close(self):
        self.sock.close()


@pytest.fixture
def bench():
    benches = []

    def make(**kw):
        benches.append(Bench(BenchConfig(key=KEY, **kw), log=lambda m: None))
        return benches[-1]

    yield make
    for b in benches:
        b.close()


def serve_in_thread(b: Bench):
    th = threading.Thread(target=b.serve, daemon=True)
    th.start()
    return th


def stop_thread(b: Bench, th) -> None:
    b.stop()
    th.join(5)
    assert not th.is_alive()


# --------------------------------------------------------------------------- H1: a bench that fails safe


def _fault_of(r) -> int:
    assert r.status & P.Status.FAULT, hex(r.status)
    return P.fault_cause(r.status)


@pytest.mark.parametrize(
    "cmd, cause",
    [
        (dict(h=1e300, tau=0.1), P.FaultCause.STEP),
        (dict(h=2.0), P.FaultCause.STEP),
        (dict(h=0.0), P.FaultCause.STEP),
        (dict(h=-1e-3), P.FaultCause.STEP),
        (dict(d1=1e308), P.FaultCause.TORQUE),
        (dict(d2=-1001.0), P.FaultCause.TORQUE),
        (dict(t=INF), P.FaultCause.NONFINITE),
        (dict(t=NAN), P.FaultCause.NONFINITE),
        (dict(tau=NAN), P.FaultCause.NONFINITE),
        (dict(h=INF), P.FaultCause.NONFINITE),
    ],
    ids=[
        "h=1e300",
        "h=2",
        "h=0",
        "h<0",
        "d1=1e308",
        "d2=-1001",
        "t=inf",
        "t=nan",
        "tau=nan",
        "h=inf",
    ],
)
def test_h1_bad_lockstep_command_latches_fault_and_bench_stays_up(bench, cmd, cause):
    """H1, L7, R45/R50: the review's triggers answer FAULT with the cause; the session and bench go on, latched."""
    b = bench(crash_after=5.0, stop_after=4.0)  # t=inf must not reach the fault-injection exit
    p = Peer(b).connect()
    p.command(tau=0.1)
    good = p.reply()
    x = b.active.plant.x
    p.command(**{"t": 1e-3, **cmd})
    r = p.reply()
    assert _fault_of(r) == cause and r.tau_applied == 0.0
    assert b.active.plant.x == x and r.bench_time == good.bench_time  # not stepped
    assert (r.theta1, r.dtheta1) == (good.theta1, good.dtheta1)
    p.command(
        t=2e-3, tau=0.1
    )  # a good command after a fault: still FAULT (latched for the session)
    r2 = p.reply()
    assert _fault_of(r2) == cause and b.active.plant.x == x
    assert b.counters["safety.fault"] == 2 and b.active is not None
    # a new session clears it
    q = Peer(b).connect()
    q.command(tau=0.1)
    assert q.reply().status == 0
    p.close()
    q.close()


def test_h1_torque_bound_applies_after_the_clamp(bench):
    """tau = 1e308 is clamped to tau_limit (no fault); with --tau-limit 0 it exceeds 1000 N.m: FAULT."""
    b = bench(tau_limit=5.0)
    p = Peer(b).connect()
    p.command(tau=1e308)
    r = p.reply()
    assert r.status == P.Status.CLAMPED and r.tau_applied == 5.0
    b2 = bench(tau_limit=0.0)
    q = Peer(b2).connect()
    q.command(tau=1e308)
    assert _fault_of(q.reply()) == P.FaultCause.TORQUE
    p.close()
    q.close()


def test_h1_exception_in_a_handler_latches_fault_internal(bench):
    b = bench()
    p = Peer(b).connect()

    def boom(*a):
        raise RuntimeError("simulated plant failure")

    b.active.plant.step = boom
    p.command(tau=0.1)
    r = p.reply()
    assert _fault_of(r) == P.FaultCause.INTERNAL and b.counters["safety.exception"] == 1
    p.heartbeat()
    f, hb = p.recv(p.kb)
    assert hb.status & P.Status.FAULT and P.fault_cause(hb.status) == P.FaultCause.INTERNAL


def test_h1_bad_hello_is_refused_without_touching_the_live_session(bench):
    """HELLO with theta1_0 = NaN (or out of bounds): ERROR CONFIG bound to its nonce; the live session goes on."""
    b = bench()
    p = Peer(b).connect()
    live = b.active
    for bad, text in ((NAN, "theta1_0"), (INF, "theta1_0"), (2e6, "theta1_0")):
        q = Peer(b)
        nonce = P.new_nonce()
        q.hello(config={**config_dict(), "theta1_0": bad}, nonce=nonce)
        f, err = q.recv(KEY)
        assert f.type is P.MsgType.ERROR and err.code == P.ErrorCode.CONFIG and err.nonce == nonce
        assert text in err.text and (f.session, f.seq) == (0, 0)
        q.close()
    assert b.active is live and b.pending is None
    p.command(tau=0.1)
    assert p.reply().status == 0


def test_h1_real_bench_process_survives_every_trigger(tmp_path):
    """The four triggers of the review against a real ``iwip-fmu bench`` process: it answers FAULT, stays up,
    and logs its counts on SIGTERM (IWGP/1: traceback or os._exit)."""
    kf = P.write_key(tmp_path / "k.key")
    key = P.load_key(kf)
    with BenchProcess(kf, "--crash-after", "10") as bp:
        causes = []
        for cmd in (dict(d1=1e308), dict(h=1e300, tau=0.1), dict(t=INF)):
            with GatewayClient("127.0.0.1", bp.port, key, step_timeout=1.0) as c:
                c._check_step = lambda *a: None  # send what a buggy gateway would send
                with pytest.raises(GatewayError, match=r"bench fault reported .* cause (\d)") as e:
                    c.step(**{"t": 0.0, "h": 1e-3, "tau": 0.0, **cmd})
                causes.append(str(e.value))
        with pytest.raises(
            GatewayError, match="refused the session: parameter 'theta1_0' must be finite"
        ):
            GatewayClient("127.0.0.1", bp.port, key, config={"theta1_0": NAN}).connect()
        assert bp.proc.poll() is None
        counts = bp.stop()
    assert bp.proc.returncode == 0 and counts["safety.fault"] == 3 and counts["refused.HELLO"] == 1
    assert "cause 3" in causes[0] and "cause 2" in causes[1] and "cause 1" in causes[2]
    assert "Traceback" not in bp.stderr


def test_h1_gateway_refuses_to_send_out_of_bound_commands():
    """The gateway side of R45: a 1e308 N.m push (the review's scenario) fails the step with a clear
    message and is never sent; the session stays usable."""
    srv = Bench(BenchConfig(key=KEY, max_step=0.5), log=lambda m: None)
    th = serve_in_thread(srv)
    try:
        c = GatewayClient("127.0.0.1", srv.address[1], KEY)
        c.connect()
        for kw, text in (
            (dict(d1=1e308), "input 'd1' = 1e\\+308 N.m outside \\+-1000"),
            (dict(d2=-2000.0), "input 'd2'"),
            (dict(h=0.6), "h=0.6 s outside \\(0, 0.5\\]"),
            (dict(t=INF), "must be finite"),
            (dict(tau=NAN), "must be finite"),
        ):
            with pytest.raises(GatewayError, match="not sent: .*" + text):
                c.step(**{"t": 0.0, "h": 1e-3, "tau": 0.0, **kw})
        assert c.step(0.0, 1e-3, 0.1).status == 0
        c.close()
    finally:
        stop_thread(srv, th)
    assert srv.counters["accepted.COMMAND"] == 1 and srv.counters.get("safety.fault", 0) == 0


@pytest.mark.core
def test_h1_plant_core_has_the_same_bounds():
    """The core refuses what the bench refuses (the plant FMU turns it into fmi2Error)."""
    pl = Plant()
    for args, text in (
        ((0.0, 1e308, 0.0, 1e-3), "input 'd1'"),
        ((1e308, 0.0, 0.0, 1e-3), "input 'tau'"),
        ((0.0, 0.0, NAN, 1e-3), "input 'd2'"),
        ((0.0, 0.0, 0.0, 1e300), "step size h"),
        ((0.0, 0.0, 0.0, 0.0), "step size h"),
    ):
        with pytest.raises(ParameterError, match=text):
            pl.step(*args)
    assert pl.x == (0.0, 0.0, 0.0, 0.0)
    assert Plant(PlantConfig(tau_max=1.0)).step(1e308, 0.0, 0.0, 1e-3) == Plant(
        PlantConfig(tau_max=1.0)
    ).step(1.0, 0.0, 0.0, 1e-3)  # saturated first, then bounded
    for cfg, text in ((dict(substeps=1001), "substeps"), (dict(delay_steps=10_001), "delay_steps")):
        with pytest.raises(ParameterError, match=text):
            PlantConfig(**cfg).validated()
    with pytest.raises(ParameterError, match="theta1_0"):
        Plant(PlantConfig(), (1e7, 0.0, 0.0, 0.0))


@pytest.mark.fmu
def test_h1_plant_fmu_refuses_out_of_bound_inputs_with_fmi2error(tmp_path):
    build = pytest.importorskip("iwip_fmu.export.builder")
    from fmpy.fmi1 import FMICallException

    from iwip_fmu.host.fmu import close_slave, open_slave

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    fmu = build.build_fmu("IWIPPlant", root / "fmus" / "iwip_plant.py", tmp_path)
    s = open_slave(fmu, "plant")
    try:
        s.initialize(0.0)
        s.fmu.setReal([s.vr["d1"]], [1e308])
        with pytest.raises(FMICallException) as e:
            s.do_step(0.0, 1e-3)
        assert e.value.status == 3  # fmi2Error, not fmi2Fatal
        assert any(
            "fmi2DoStep at t=0.0 s: input 'd1' must be finite and within +-1000 N.m" in m
            for _, _, m in s.messages
        ), s.messages
    finally:
        close_slave(s)


# --------------------------------------------------------------------------- H2: no takeover by a replayed HELLO


def test_h2_replayed_hello_after_restart_keeps_live_session(bench):
    """A HELLO recorded in bench run 1 (with its cookie, and without), replayed into run 2 during a live
    session: IWGP/3 creates no state at all, only COOKIEs to the replayer (R23a)."""
    b1 = bench()
    rec = Peer(b1)
    plain = P.encode(P.Hello(P.new_nonce(), 0, 1e-3, None), KEY, 0, 0)
    recorded = rec.hello()
    assert rec.recv(KEY)[0].type is P.MsgType.HELLO_ACK
    b1.close()
    b2 = bench()  # "restarted", same key, no memory of run 1
    p = Peer(b2).connect()
    plant = Plant()
    live = b2.active
    attacker = Peer(b2)
    for k in range(200):
        if k in (50, 51, 120):
            attacker.send(recorded)  # its cookie is run 1's: invalid, answered with a new COOKIE
            attacker.send(plain)
        p.command(t=k * 1e-3, tau=0.1)
        r = p.reply()
        assert (r.theta1, r.dtheta1, r.theta2, r.dtheta2) == plant.step(0.1, 0.0, 0.0, 1e-3)
        assert b2.active is live and b2.pending is None
    assert b2.counters["session.taken_over"] == 0 and b2.counters["retransmit.HELLO_ACK"] == 0
    assert b2.counters["cookie.invalid"] == 3 and b2.counters["session.pending"] == 1
    for _ in range(6):
        assert attacker.recv(KEY)[0].type is P.MsgType.COOKIE
    # a session datagram for a made-up session id is dropped before any key is tried
    attacker.send(P.encode(P.Heartbeat(0.0, 0, 0), OTHER, live.id ^ 1, 1))
    assert b2.active is live and b2.counters["rejected.session"] == 1
    b2.poll(time.perf_counter() + b2.cfg.session_timeout + 1.0)
    assert b2.pending is None and b2.active is None  # the live one idled out: no datagram for 61 s


def test_h2_takeover_only_after_first_session_datagram_with_bye_to_old_peer():
    """R25, L3: a second gateway's HELLO leaves the first session running until the second confirms;
    the first then gets BYE TAKEN_OVER and fails its next step naming it."""
    b = Bench(BenchConfig(key=KEY), log=lambda m: None)
    th = serve_in_thread(b)
    try:
        c1 = GatewayClient("127.0.0.1", b.address[1], KEY, step_timeout=1.0)
        c1.connect()
        c1.step(0.0, 1e-3, 0.1)
        # a second HELLO, not confirmed: c1 unaffected
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(2.0)
        n = P.new_nonce()
        s.sendto(P.encode(P.Hello(n, 0, 1e-3, None), KEY, 0, 0), b.address)
        _, k = P.decode(s.recv(4096), KEY)
        s.sendto(P.encode(P.Hello(n, 0, 1e-3, None, k.cookie_time, k.cookie), KEY, 0, 0), b.address)
        assert P.parse(s.recv(4096)).type is P.MsgType.HELLO_ACK
        c1.step(1e-3, 1e-3, 0.1)
        s.close()
        c2 = GatewayClient("127.0.0.1", b.address[1], KEY, step_timeout=1.0)
        c2.connect()  # confirmed by its HEARTBEAT: now active
        with pytest.raises(GatewayError, match="taken over by another session"):
            c1.step(2e-3, 1e-3, 0.1)
        assert c2.step(0.0, 1e-3, 0.1).status == 0
        c2.close()
        c1.close()
    finally:
        stop_thread(b, th)
    assert b.counters["session.taken_over"] == 1


# --------------------------------------------------------------------------- M1: reflection


def test_m1_reflection_is_rejected_both_ways():
    """The client's own COMMAND reflected to it (IWGP/1: accepted, session dead) and the bench's datagrams
    reflected to the bench: dropped (`unexpected` / `auth`), the run goes on."""
    b = Bench(BenchConfig(key=KEY), log=lambda m: None)
    th = serve_in_thread(b)
    relay = Relay(b.address[1])
    try:
        c = GatewayClient("127.0.0.1", relay.port, KEY, step_timeout=1.0)
        c.connect()
        plant = Plant()
        for k in range(30):
            if k == 10:  # reflect the client's latest COMMAND, and a future one, back to the client
                relay.inject_to_client(relay.seen_c2b[-1])
                relay.inject_to_client(
                    P.encode(P.Command(0, 1e-3, 0), c._k_c2b, c.session, c._seq + 90)
                )
                relay.inject_to_bench(relay.seen_b2c[-1])  # the bench's REPLY back to the bench
                relay.inject_to_bench(P.encode(P.Heartbeat(0, 0, 1), c._k_b2c, c.session, 10**6))
                time.sleep(0.05)
            m = c.step(k * 1e-3, 1e-3, 0.1)
            assert (m.theta1, m.dtheta1, m.theta2, m.dtheta2) == plant.step(0.1, 0.0, 0.0, 1e-3)
        assert c.counters["rejected.unexpected"] == 2 and c.counters.get("accepted.COMMAND", 0) == 0
        c.close()
    finally:
        relay.close()
        stop_thread(b, th)
    assert b.counters["rejected.unexpected"] == 1 and b.counters["rejected.auth"] == 1


# --------------------------------------------------------------------------- M2: lost heartbeat


def test_m2_lost_heartbeat_does_not_kill_lockstep(bench):
    b = bench()
    p = Peer(b).connect()
    p.command(tau=0.1)
    p.reply()
    p.heartbeat(deliver=False)  # lost on the way
    for k in range(1, 4):
        p.command(t=k * 1e-3, tau=0.1)  # seq = highest + 2 the first time
        assert p.reply().status == 0
    assert b.counters["accepted.COMMAND"] == 4 and b.counters.get("rejected.out_of_order", 0) == 0


def test_m2_client_heartbeats_between_steps_with_drops(tmp_path):
    """Heartbeats between lockstep steps with 20 % drops both ways: the run completes, exact."""
    kf = P.write_key(tmp_path / "k.key")
    with BenchProcess(kf, "--drop", "0.2", "--fault-seed", "3") as bp:
        c = GatewayClient("127.0.0.1", bp.port, P.load_key(kf), step_timeout=2.0, retries=10)
        c.connect()
        plant = Plant()
        lost = 0
        for k in range(150):
            m = c.step(k * 1e-3, 1e-3, 0.05)
            assert (m.theta1, m.dtheta1, m.theta2, m.dtheta2) == plant.step(0.05, 0.0, 0.0, 1e-3)
            lost += c.heartbeat(timeout=0.02) is None
        c.close(wait=0.0)
        counts = bp.stop()
    assert lost > 5 and counts["accepted.COMMAND"] == 150


# --------------------------------------------------------------------------- M3: caps


@pytest.mark.parametrize(
    "field, value",
    [
        ("substeps", 2**32 - 1),
        ("substeps", 1001),
        ("delay_steps", 10_001),
        ("delay_steps", 2**32 - 1),
    ],
)
def test_m3_config_caps_refuse_at_once(bench, field, value):
    b = bench()
    q = Peer(b)
    t0 = time.perf_counter()
    q.hello(config={**config_dict(), field: value})
    f, err = q.recv(KEY)
    assert time.perf_counter() - t0 < 0.5
    assert err.code == P.ErrorCode.CONFIG and field in err.text and b.pending is None


def test_m3_max_step_option(bench):
    b = bench(max_step=0.01)
    p = Peer(b).connect()
    assert p.ack.max_step == 0.01
    p.command(h=0.01, tau=0.1)
    assert p.reply().status == 0
    p.command(t=0.01, h=0.0100001)
    assert _fault_of(p.reply()) == P.FaultCause.STEP


# --------------------------------------------------------------------------- M4: key files through the CLI


def _cli(*args, timeout=60):
    env = dict(os.environ, PYTHONPATH=pythonpath())
    return subprocess.run(
        [sys.executable, "-m", "iwip_fmu.orchestration.cli", "bench", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
    )


def test_m4_gen_key_refuses_existing_file_unless_force(tmp_path):
    k = tmp_path / "prod.key"
    k.write_text("x\n")
    k.chmod(0o644)
    r = _cli("--key-file", str(k), "--gen-key", "--port", "0", "--exit-after", "0.1")
    assert (
        r.returncode == 1
        and "exists; refusing to overwrite" in r.stderr
        and "Traceback" not in r.stderr
    )
    assert k.read_text() == "x\n"
    r = _cli("--key-file", str(k), "--gen-key", "--force", "--port", "0", "--exit-after", "0.1")
    assert r.returncode == 0, r.stderr
    assert k.stat().st_mode & 0o777 == 0o600 and len(P.load_key(k)) == 32
    k.chmod(0o644)
    r = _cli("--key-file", str(k), "--port", "0", "--exit-after", "0.1")
    assert (
        r.returncode == 1
        and "accessible by group/others" in r.stderr
        and len(r.stderr.strip().splitlines()) == 1
    )


# --------------------------------------------------------------------------- M5: injected ERROR / AUTH


def test_m5_injected_error_and_auth_do_not_abort_handshake(bench):
    """A recorded authentic ERROR (another HELLO's), a forged AUTH with another nonce and one with the right
    nonce arrive before the genuine HELLO_ACK: the handshake succeeds (IWGP/1: aborted)."""
    b = Bench(BenchConfig(key=KEY), log=lambda m: None)
    rec = Peer(b)
    rec.hello(config={**config_dict(), "i1": -1.0})
    recorded_error = rec.sock.recv(4096)
    rec.close()
    assert P.parse(recorded_error).type is P.MsgType.ERROR
    th = serve_in_thread(b)

    def b2c(d):
        f = P.parse(d)
        if f.type is not P.MsgType.HELLO_ACK:
            return [d]
        nonce = d[16:32]
        forged = [
            P.encode(P.Error(P.ErrorCode.AUTH, n, "wrong key"), None, 0, 0)
            for n in (b"x" * 16, nonce)
        ]
        return [recorded_error, *forged, 0.05, d]  # 50 ms later, the genuine ACK

    relay = Relay(b.address[1], b2c=b2c)
    try:
        c = GatewayClient("127.0.0.1", relay.port, KEY, step_timeout=1.0)
        ack = c.connect()
        assert ack.mode == 0 and c.step(0.0, 1e-3, 0.1).status == 0
        assert c.counters["rejected.replayed"] == 1 and c.counters["rejected.auth"] == 1
        assert c.counters["auth_hint"] == 1
        c.close()
    finally:
        relay.close()
        stop_thread(b, th)


# --------------------------------------------------------------------------- M6: real time at tick time


def test_m6_stall_trips_watchdog_at_tick_time(bench):
    """A 100 ms stall, then a command: the stalled ticks ran with the old command until the 20.5 ms watchdog,
    then torque 0 and WATCHDOG; the new command only applies after its arrival (IWGP/1: to all 100 ticks)."""
    b = bench(watchdog=0.0205)
    p = Peer(b).connect(mode=P.Mode.REALTIME)
    t0 = 10.0
    p.command(tau=0.3, now=t0)  # starts the clock: tick k at t0 + k ms
    assert p.reply().status == 0
    p.command(tau=2.0, now=t0 + 0.1005)  # arrives after a stall: ticks 1..100 are overdue
    r = p.reply()
    ref = Plant()
    for k in range(1, 101):
        ref.step(0.3 if k <= 20 else 0.0, 0.0, 0.0, 1e-3)
    assert b.active.plant.x == ref.x
    assert r.status & P.Status.WATCHDOG and b.counters["safety.watchdog_trips"] == 1
    assert r.bench_time == pytest.approx(0.1) and r.sample_age == pytest.approx(0.0005, abs=1e-9)
    assert r.tau_applied == 2.0
    p.heartbeat(now=t0 + 0.1035)  # ticks 101..103 with the new command
    f, hb = p.recv(p.kb)
    for _ in range(3):
        ref.step(2.0, 0.0, 0.0, 1e-3)
    assert (
        b.active.plant.x == ref.x and not hb.status & P.Status.WATCHDOG
    )  # cleared by the REPLY above
    assert b.counters["rt.late_ticks"] >= 99


def test_m6_ticks_run_before_each_datagram_of_a_burst(bench):
    """Ticks are evaluated between the datagrams of a burst, each as of its own time."""
    b = bench()
    p = Peer(b).connect(mode=P.Mode.REALTIME)
    p.command(tau=0.3, now=1.0)
    p.reply()
    bad = P.encode(P.Hello(P.new_nonce(), 0, 1e-3, None), OTHER, 0, 0)
    for i in range(1, 51):
        p.send(bad, now=1.0 + i * 0.0002)  # bad-tag HELLOs every 0.2 ms; no advisory storm
    assert b.active.ticks == 10 and b.counters["rt.ticks"] == 10


def test_l6_realtime_fault_is_immediate_and_tau_applied_is_zero(bench):
    b = bench()
    p = Peer(b).connect(mode=P.Mode.REALTIME)
    p.command(tau=0.3, now=1.0)
    assert p.reply().tau_applied == 0.3
    p.command(tau=NAN, now=1.0005)
    r = p.reply()
    assert _fault_of(r) == P.FaultCause.NONFINITE and r.tau_applied == 0.0  # in this very REPLY
    p.command(tau=0.3, now=1.0008)
    assert p.reply().tau_applied == 0.0


# --------------------------------------------------------------------------- M7: HELLO_ACK checks


def _fake_bench(make_ack):
    """A socket answering each HELLO with ``make_ack(nonce)`` (tagged with K)."""
    srv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    srv.bind(("127.0.0.1", 0))
    srv.settimeout(3.0)

    def run():
        try:
            data, addr = srv.recvfrom(4096)
        except OSError:
            return
        msg, session = make_ack(data[16:32])
        srv.sendto(P.encode(msg, KEY, session, 0), addr)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return srv, th


@pytest.mark.parametrize(
    "change, text",
    [
        (dict(mode=1), "mode 1 instead of the requested 0"),
        (dict(session=0), "session id 0"),
        (dict(tau_limit=NAN), "tau_limit nan"),
        (dict(watchdog=-1.0), "watchdog -1.0"),
        (dict(period=0.0), "period 0.0"),
        (dict(max_step=2.0), "max_step 2.0"),
        (dict(y0=(NAN, 0.0, 0.0, 0.0)), "y0"),
    ],
)
def test_m7_client_refuses_bad_acks(change, text):
    def make_ack(nonce):
        f = dict(
            mode=0,
            session=0x1234,
            tau_limit=5.0,
            watchdog=0.02,
            period=1e-3,
            max_step=1.0,
            y0=(0.0,) * 4,
        )
        f.update(change)
        return P.HelloAck(
            nonce,
            P.new_nonce(),
            f["mode"],
            True,
            f["period"],
            f["tau_limit"],
            f["watchdog"],
            f["max_step"],
            f["y0"],
        ), f["session"]

    srv, th = _fake_bench(make_ack)
    c = GatewayClient("127.0.0.1", srv.getsockname()[1], KEY, step_timeout=0.5, retries=0)
    with pytest.raises(GatewayError, match=r"invalid HELLO_ACK \(" + __import__("re").escape(text)):
        c.connect()
    assert c.session == 0
    th.join(5)
    srv.close()


# --------------------------------------------------------------------------- low findings


def test_l1_refused_hello_retry_gets_the_error_again(bench):
    b = bench(modes=(P.Mode.LOCKSTEP,))
    q = Peer(b)
    nonce = P.new_nonce()
    for _ in range(
        3
    ):  # the ERROR was lost: every retry (same nonce) is refused again, not dropped as replayed
        q.hello(mode=P.Mode.REALTIME, nonce=nonce)
        f, err = q.recv(KEY)
        assert err.code == P.ErrorCode.MODE and err.nonce == nonce
    assert b.counters["refused.HELLO"] == 3 and b.counters.get("rejected.replayed", 0) == 0


def test_l1_hello_retry_and_replay(bench):
    """R23: a retried HELLO gets the same ACK bytes; the same HELLO from elsewhere is dropped."""
    b = bench()
    q = Peer(b)
    d = q.hello()
    first = q.sock.recv(4096)
    q.send(d)
    assert q.sock.recv(4096) == first
    other = Peer(b)
    other.send(d)
    assert other.nothing() and b.counters["rejected.replayed"] == 1


def test_l2_retransmit_is_bounded_and_does_not_refresh_idle(bench):
    b = bench()
    p = Peer(b).connect()
    seq = p.command(tau=0.1, now=1.0)
    first = p.sock.recv(4096)
    for i in range(P.RETRANSMIT_MAX + 4):
        p.command(tau=0.1, now=2.0 + i, seq=seq)
        if i < P.RETRANSMIT_MAX:
            assert p.sock.recv(4096) == first
    assert (
        b.counters["retransmit.REPLY"] == P.RETRANSMIT_MAX and b.counters["rejected.duplicate"] == 4
    )
    assert b.active.last_rx == 1.0


def test_l3_idle_session_gets_bye(bench):
    b = bench(session_timeout=5.0)
    p = Peer(b).connect(now=100.0)
    b.poll(106.0)
    f, bye = p.recv(p.kb)
    assert f.type is P.MsgType.BYE and bye.reason == P.ByeReason.IDLE and b.active is None


def test_l4_sequence_numbers_do_not_wrap(bench):
    """Bench: BYE SEQ_EXHAUSTED instead of wrapping; client: a clear error before 2^32 - 1."""
    b = bench()
    p = Peer(b).connect()
    b.active.tx_seq = P.SEQ_MAX - 2
    p.command(tau=0.1)
    f = P.parse(p.sock.recv(4096))
    assert f.type is P.MsgType.REPLY and f.seq == P.SEQ_MAX - 1
    p.command(t=1e-3, tau=0.1)
    f, bye = p.recv(p.kb)
    assert (
        f.type is P.MsgType.BYE and f.seq == P.SEQ_MAX and bye.reason == P.ByeReason.SEQ_EXHAUSTED
    )
    assert b.active is None
    srv = Bench(BenchConfig(key=KEY), log=lambda m: None)
    th = serve_in_thread(srv)
    try:
        c = GatewayClient("127.0.0.1", srv.address[1], KEY)
        c.connect()
        c._seq = P.SEQ_MAX - 2
        c.step(0.0, 1e-3, 0.1)  # seq 2^32 - 2: fine
        with pytest.raises(GatewayError, match="sequence numbers .* are used up"):
            c.step(1e-3, 1e-3, 0.1)
        with pytest.raises(GatewayError, match="used up"):
            c.step(2e-3, 1e-3, 0.1)
        c.close()
        time.sleep(0.1)
        assert srv.active is None  # the final BYE (seq 2^32 - 1) ended the bench's side too
    finally:
        stop_thread(srv, th)


def test_l8_one_connect_per_client():
    srv = Bench(BenchConfig(key=KEY), log=lambda m: None)
    th = serve_in_thread(srv)
    try:
        c = GatewayClient("127.0.0.1", srv.address[1], KEY)
        c.connect()
        with pytest.raises(GatewayError, match="already called"):
            c.connect()
        c.close()
    finally:
        stop_thread(srv, th)


def test_l9_signed_seed_travels_and_out_of_range_is_a_clear_error():
    srv = Bench(BenchConfig(key=KEY), log=lambda m: None)
    th = serve_in_thread(srv)
    try:
        cfg = {"seed": -1, "noise_std": 1e-3}
        c = GatewayClient("127.0.0.1", srv.address[1], KEY, config=cfg)
        ack = c.connect()
        assert (
            ack.config_applied
            and ack.y0 == Plant(PlantConfig(seed=-1, noise_std=1e-3)).measurement()
        )
        c.close()
        for bad in ({"seed": 2**31}, {"substeps": -1}):
            with pytest.raises(GatewayError, match="must be an integer in"):
                GatewayClient("127.0.0.1", srv.address[1], KEY, config=bad)
    finally:
        stop_thread(srv, th)


@pytest.mark.parametrize(
    "opt, value",
    [
        ("tau_limit", INF),
        ("tau_limit", 1001.0),
        ("watchdog", INF),
        ("session_timeout", NAN),
        ("session_timeout", -1.0),
        ("period", 1e-6),
        ("max_step", 2.0),
        ("max_step", 0.0),
        ("drop", 1.0),
    ],
)
def test_l10_operator_options_are_validated(opt, value):
    with pytest.raises(ParameterError, match="--" + opt.replace("_", "-")):
        BenchConfig(key=KEY, **{opt: value}).validated()


def test_l10_cli_option_error_is_one_line(tmp_path):
    kf = P.write_key(tmp_path / "k.key")
    r = _cli("--key-file", str(kf), "--port", "0", "--watchdog", "inf")
    assert r.returncode != 0 and "--watchdog" in r.stderr and "Traceback" not in r.stderr


def test_l12_auth_advisory_rate_limit_is_per_source(bench):
    b = bench()
    flood, victim = Peer(b), Peer(b)
    bad = P.encode(P.Hello(P.new_nonce(), 0, 1e-3, None), OTHER, 0, 0)
    for i in range(200):
        flood.send(bad, now=1.0 + i * 1e-4)
    n = 0
    flood.sock.settimeout(0.1)
    try:
        while True:
            flood.sock.recv(4096)
            n += 1
    except TimeoutError:
        pass
    assert n == 1  # one per 100 ms from that source
    nonce = P.new_nonce()
    victim.send(P.encode(P.Hello(nonce, 0, 1e-3, None), OTHER, 0, 0), now=1.02)
    f = P.parse(victim.sock.recv(4096))
    err = f.unauthenticated()
    assert f.zero_tag and err.code == P.ErrorCode.AUTH and err.nonce == nonce


def test_l12_advisory_flood_from_more_sources_than_the_table_never_gives_two_per_100ms(bench):
    """R33 (A3): a bad-tag HELLO flood from more distinct sources than the advisory table holds.

    Source i sends at ``t_i = 1 + 12 ms * i`` and again 15 ms later, after source i+1 (so a table
    that forgot everything when full would forget source i just before its second HELLO). Every
    source must get exactly one advisory: two would be 15 ms apart.
    """
    b = bench()
    n = ADVISORY_SOURCES + 44
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        events = sorted([(1.0 + 0.012 * i + dt, i) for i in range(n) for dt in (0.0, 0.015)])
        nonces = [P.new_nonce() for _ in range(n)]
        for now, i in events:
            b.handle(
                P.encode(P.Hello(nonces[i], 0, 1e-3, None), OTHER, 0, 0),
                socks[i].getsockname(),
                now,
            )
        assert b.counters["rejected.auth"] == 2 * n
        got = []
        for i, s in enumerate(socks):
            s.settimeout(1.0)
            err = P.parse(
                s.recv(4096)
            ).unauthenticated()  # the first HELLO of every source is answered
            assert err.code == P.ErrorCode.AUTH and err.nonce == nonces[i]
            s.setblocking(False)
            try:
                s.recv(4096)
                got.append(i)
            except BlockingIOError:
                pass
        assert got == [], f"sources with two advisories 15 ms apart: {got}"
    finally:
        for s in socks:
            s.close()


def test_s_fault_injection_only_for_finite_times(bench):
    """H1 (4): --crash-after / --stop-after compare only finite bench times (t = inf faults, never exits)."""
    b = bench(crash_after=1.0, stop_after=0.5)
    p = Peer(b).connect()
    p.command(t=INF)
    assert _fault_of(p.reply()) == P.FaultCause.NONFINITE and not b._stopped_answering


# ---------------------------------------------------------------------- bench receive path, in process


@pytest.fixture
def bench_and_peer():
    import socket

    from iwip_fmu.gateway.bench import Bench, BenchConfig

    b = Bench(BenchConfig(key=KEY))
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(2.0)
    yield b, peer
    peer.close()
    b.close()


def _handshake(b, peer, mode=P.Mode.LOCKSTEP):
    """HELLO → COOKIE → HELLO → HELLO_ACK, then the confirming HEARTBEAT seq 1 (R27): the session is
    active."""
    addr = peer.getsockname()
    nonce = P.new_nonce()
    b.handle(P.encode(P.Hello(nonce, mode, 1e-3, None), KEY, 0, 0), addr, 0.0)
    _, k = P.decode(peer.recv(4096), KEY)
    b.handle(
        P.encode(P.Hello(nonce, mode, 1e-3, None, k.cookie_time, k.cookie), KEY, 0, 0), addr, 0
    )
    f, ack = P.decode(peer.recv(4096), KEY)
    assert f.type is P.MsgType.HELLO_ACK and ack.nonce == nonce and ack.mode == mode
    kc, kb = P.session_keys(KEY, nonce, ack.bench_nonce, f.session)
    assert (
        b.active is None and b.pending.id == f.session
    )  # pending until its first session datagram
    b.handle(P.encode(P.Heartbeat(0.0, 0, 0), kc, f.session, 1), addr, 0.0)
    hf, hb = P.decode(peer.recv(4096), kb)
    assert hf.type is P.MsgType.HEARTBEAT and hb.echo_seq == 1 and b.active.id == f.session
    return addr, f.session, kc, kb, nonce


@pytest.mark.network
def test_bench_drops_per_reason_in_lockstep(bench_and_peer):
    b, peer = bench_and_peer
    addr, sid, kc, kb, nonce = _handshake(b, peer)
    other = (
        "127.0.0.1",
        9,
    )  # never answered: every datagram from there is dropped before any reply

    def cmd(seq, tau=0.1, session=sid, key=kc):
        return P.encode(P.Command((seq - 2) * 1e-3, 1e-3, tau), key, session, seq)

    def reply():
        return P.decode(peer.recv(4096), kb)

    b.handle(cmd(2), addr, 0.0)
    f2, r2 = reply()
    assert r2.echo_seq == 2
    b.handle(cmd(2), other, 0.0)  # captured datagram replayed from elsewhere
    b.handle(cmd(3), other, 0.0)  # next seq, but not from the session's address
    b.handle(cmd(3, session=sid ^ 1), addr, 0.0)  # unknown session
    b.handle(cmd(3, key=OTHER), addr, 0.0)  # wrong key
    b.handle(cmd(3, key=kb), addr, 0.0)  # tagged with the bench's own direction key (a reflection)
    b.handle(
        P.encode(P.Reply(1, 0, 0, 0, 0, 0, 0, 0, 0), kb, sid, 9), addr, 0.0
    )  # a type the bench never takes
    b.handle(
        P.encode(P.Hello(nonce, 0, 1e-3, None), KEY, 0, 0), other, 0.0
    )  # the session's HELLO from elsewhere
    b.handle(cmd(2), addr, 0.0)  # the client's retry: cached reply, no second step
    f2b, _ = reply()
    assert f2b.data == f2.data
    b.handle(cmd(3), addr, 0.0)
    _, r3 = reply()
    assert r3.echo_seq == 3 and r3.bench_time == pytest.approx(2e-3)
    b.handle(
        cmd(5), addr, 0.0
    )  # a gap is fine in lockstep (R37): seq 4 may have been a lost HEARTBEAT
    _, r5 = reply()
    assert r5.echo_seq == 5
    b.handle(cmd(4), addr, 0.0)  # older than the highest, never seen
    b.handle(cmd(3), addr, 0.0)  # a late duplicate of an older command from the client itself
    c = b.counters
    assert (
        c["accepted.COMMAND"] == 3 and c["accepted.HEARTBEAT"] == 1 and c["retransmit.REPLY"] == 1
    )
    assert {k: v for k, v in c.items() if k.startswith("rejected.")} == {
        "rejected.replayed": 2,
        "rejected.peer": 1,
        "rejected.session": 1,
        "rejected.auth": 2,
        "rejected.unexpected": 1,
        "rejected.out_of_order": 1,
        "rejected.duplicate": 1,
    }


@pytest.mark.network
def test_bench_realtime_takes_newest_and_drops_late_commands(bench_and_peer):
    b, peer = bench_and_peer
    addr, sid, kc, kb, _ = _handshake(b, peer, P.Mode.REALTIME)
    for seq in (2, 6, 4):  # 4 arrives after 6: late, not seen, inside the window
        b.handle(P.encode(P.Command(0.0, 1e-3, 0.01 * seq), kc, sid, seq), addr, 0.0)
    assert b.counters["accepted.COMMAND"] == 2 and b.counters["rejected.out_of_order"] == 1
    assert b.active.cmd[0] == pytest.approx(0.06)
