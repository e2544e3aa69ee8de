"""Gateway + virtual bench on 127.0.0.1: exactness, faults, hostile traffic, wrong key, real time.

The bench always runs as a real subprocess (``python -m iwip_fmu.orchestration.cli bench --port 0``, see
``iwip_fmu.gateway.benchproc``); every test is bounded in time and datagram count.
"""

from __future__ import annotations

import math
import os
import random
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from iwip_fmu import reference
from iwip_fmu.gateway import protocol as P
from iwip_fmu.gateway.benchproc import BenchProcess, Relay
from iwip_fmu.gateway.client import GatewayClient, GatewayError, GatewayTimeout
from iwip_fmu.model.controller import PRESETS, ControllerConfig
from iwip_fmu.model.events import Pulse
from iwip_fmu.model.observer import ObserverConfig
from iwip_fmu.model.plant import Plant, PlantConfig

pytestmark = pytest.mark.network

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def key_file(tmp_path_factory):
    return P.write_key(tmp_path_factory.mktemp("keys") / "bench.key")


@pytest.fixture(scope="module")
def wrong_key_file(tmp_path_factory):
    return P.write_key(tmp_path_factory.mktemp("keys") / "wrong.key")


@pytest.fixture(scope="module")
def gateway_fmu(tmp_path_factory):
    """HardwareGateway.fmu built the way ``iwip-fmu build`` builds every FMU (vendored core)."""
    build = pytest.importorskip("iwip_fmu.export.builder")
    out = tmp_path_factory.mktemp("fmus")
    return build.build_fmu("HardwareGateway", ROOT / "fmus" / "hardware_gateway.py", out)


# --------------------------------------------------------------------------- FMU driver


class GatewaySlave:
    """The HardwareGateway FMU through ``iwip_fmu.host.fmu`` (fmpy), with the Plant interface of the core."""

    def __init__(self, fmu: Path, port: int, key_file, x0=(0.0, 0.0, 0.0, 0.0), **params):
        from iwip_fmu.host.fmu import open_slave

        self.slave = sl = open_slave(fmu, "plant")
        self.s = sl.fmu
        self.vr, self.types = sl.vr, sl.types
        vals = dict(
            port=port, theta1_0=x0[0], dtheta1_0=x0[1], theta2_0=x0[2], dtheta2_0=x0[3], **params
        )
        self.out = [self.vr[n] for n in ("theta1", "dtheta1", "theta2", "dtheta2")]
        try:
            self.s.setString([self.vr["key_file"]], [str(key_file)])
            sl.initialize(0.0, **vals)
        except Exception:
            self.close()
            raise
        self.k = 0

    @property
    def messages(self) -> list[str]:
        return [m for _, _, m in self.slave.messages]

    def measurement(self):
        return tuple(self.s.getReal(self.out))

    def step(self, tau, d1, d2, h):
        self.s.setReal([self.vr["tau"], self.vr["d1"], self.vr["d2"]], [tau, d1, d2])
        self.slave.do_step(self.k * h, h)
        self.k += 1
        return self.measurement()

    def get(self, name):
        return (self.s.getInteger if self.types[name] == "Integer" else self.s.getReal)(
            [self.vr[name]]
        )[0]

    def close(self):
        from iwip_fmu.host.fmu import close_slave

        close_slave(self.slave)


def loop_config(stop_time=2.0, pulses=(Pulse("plant.d1", 0.5, 0.05, 0.5),)):
    """A DO-STW closed loop like the paper's (shortened): tilt 0.05 rad, pushes on the body."""
    return reference.LoopConfig(
        plant=PlantConfig(),
        controller=ControllerConfig(gains=PRESETS["paper-torque"], use_observer=True),
        observer=ObserverConfig(phi=5.0),
        x0=(0.05, 0.0, 0.0, 0.0),
        stop_time=stop_time,
        step=1e-3,
        pulses=tuple(pulses),
    )


def simulate_through(make_plant, cfg):
    """:func:`reference.simulate` with its plant replaced by ``make_plant(plant_cfg, x0)``."""
    orig = reference.Plant
    reference.Plant = make_plant
    try:
        return reference.simulate(cfg)
    finally:
        reference.Plant = orig


# --------------------------------------------------------------------------- lockstep exactness


def test_lockstep_client_equals_core_plant(key_file):
    """Every plant option, pushes included: the bench's measurements are the core's, bit for bit."""
    opts = dict(
        substeps=3,
        tau_max=0.3,
        b_visc=1e-4,
        tau_coulomb=2e-4,
        encoder_cpr=4096,
        noise_std=1e-3,
        seed=7,
        delay_steps=2,
    )
    x0 = (0.03, -0.01, 0.5, 1.0)
    plant = Plant(PlantConfig(**opts), x0)
    rng = random.Random(3)
    with BenchProcess(key_file) as bench:
        c = GatewayClient(
            "127.0.0.1",
            bench.port,
            P.load_key(key_file),
            config=dict(opts, theta1_0=x0[0], dtheta1_0=x0[1], theta2_0=x0[2], dtheta2_0=x0[3]),
        )
        ack = c.connect()
        assert ack.config_applied and ack.y0 == plant.measurement()
        h = 1e-3
        for k in range(1500):
            tau, d1, d2 = (
                rng.uniform(-0.5, 0.5),
                (0.4 if 300 <= k < 350 else 0.0),
                rng.uniform(-0.01, 0.01),
            )
            m = c.step(k * h, h, tau, d1, d2)
            y = plant.step(tau, d1, d2, h)
            assert (m.theta1, m.dtheta1, m.theta2, m.dtheta2) == y, k
        c.close()
        counts = bench.stop()
    assert counts["accepted.COMMAND"] == 1500 and counts["rejected"] == 0


def test_fmu_closed_loop_equals_reference(key_file, gateway_fmu):
    """HardwareGateway FMU + bench in lockstep inside the reference loop == the reference loop, exactly."""
    cfg = loop_config(stop_time=2.0)
    ref = reference.simulate(cfg)
    with BenchProcess(key_file) as bench:
        slaves = []

        def make(pc, x0):
            slaves.append(GatewaySlave(gateway_fmu, bench.port, key_file, x0))
            return slaves[-1]

        res = simulate_through(make, cfg)
        slaves[0].close()
        counts = bench.stop()
    for col in reference.COLUMNS:
        np.testing.assert_array_equal(res[col], ref[col], err_msg=col)
    assert counts["accepted.COMMAND"] == cfg.n_steps


def test_drops_and_latency_still_exact(key_file, gateway_fmu):
    """5 % of the datagrams dropped each way, 2 ms latency (+- 0.5 ms jitter, so replies may reorder): exact."""
    cfg = loop_config(stop_time=2.0)
    ref = reference.simulate(cfg)
    t0 = time.perf_counter()
    with BenchProcess(
        key_file, "--drop", "0.05", "--latency", "2", "--jitter", "0.5", "--fault-seed", "11"
    ) as bench:
        slaves = []

        def make(pc, x0):
            slaves.append(
                GatewaySlave(gateway_fmu, bench.port, key_file, x0, step_timeout=2.0, retries=8)
            )
            return slaves[-1]

        res = simulate_through(make, cfg)
        slaves[0].close()
        counts = bench.stop()
    elapsed = time.perf_counter() - t0
    for col in ("theta1", "dtheta1", "theta2", "dtheta2", "tau", "d1_hat", "d2_hat"):
        np.testing.assert_array_equal(res[col], ref[col], err_msg=col)
    # commands lost on the way in were stepped when the retry arrived; replies lost on the way
    # back were re-sent from the cache without stepping again
    assert counts["injected.drop_rx"] > 50 and counts["injected.drop_tx"] > 50
    assert counts["retransmit.REPLY"] >= counts["injected.drop_tx"] - 5
    assert counts["accepted.COMMAND"] == cfg.n_steps
    assert elapsed < 60


@pytest.mark.integration
def test_hostile_relay_lockstep_still_exact(key_file, gateway_fmu):
    """Through an on-path relay that duplicates, replays old datagrams (of this and an earlier session),
    flips bits, reflects datagrams to their sender and replays an earlier session's HELLO mid-run: the
    closed loop through the HardwareGateway FMU still equals the reference (= plant FMU) run byte for byte,
    and the live session is never displaced."""
    cfg = loop_config(stop_time=2.0)
    ref = reference.simulate(cfg)
    rng = random.Random(7)
    armed = threading.Event()
    hist = {"c2b": [], "b2c": []}
    n = {"c2b": 0, "b2c": 0}
    recorded = {}

    def tamper(d, side):
        if not armed.is_set():
            if P.parse(d).type is P.MsgType.HELLO:
                recorded.setdefault("hello", d)
            return [d]
        n[side] += 1
        k, h = n[side], hist[side]
        out = []
        if k % 13 == 0:  # a copy with one bit flipped, before the genuine datagram
            f = bytearray(d)
            f[rng.randrange(len(f))] ^= 1 << rng.randrange(8)
            out.append(bytes(f))
        out.append(d)
        if k % 7 == 0:
            out.append(d)  # duplicate
        if k % 11 == 0 and len(h) > 20:
            out.append(h[rng.randrange(len(h) - 10)])  # replay of an older datagram
        if k % 17 == 0:  # reflection to the sender
            (relay.inject_to_client if side == "c2b" else relay.inject_to_bench)(d)
        if side == "c2b" and k == 700:
            out.append(recorded["hello"])  # the earlier session's HELLO, replayed mid-run
        h.append(d)
        return out

    with BenchProcess(key_file) as bench:
        relay = Relay(bench.port, c2b=lambda d: tamper(d, "c2b"), b2c=lambda d: tamper(d, "b2c"))
        try:
            early = GatewayClient(
                "127.0.0.1", relay.port, P.load_key(key_file)
            )  # an earlier session
            early.connect()
            early.step(0.0, 1e-3, 0.1)
            early.close()
            hist["c2b"].extend(relay.seen_c2b)  # its datagrams get replayed later too
            armed.set()
            slaves = []

            def make(pc, x0):
                slaves.append(
                    GatewaySlave(gateway_fmu, relay.port, key_file, x0, step_timeout=2.0, retries=8)
                )
                return slaves[-1]

            res = simulate_through(make, cfg)
            slaves[0].close()
        finally:
            relay.close()
        counts = bench.stop()
    for col in reference.COLUMNS:
        np.testing.assert_array_equal(res[col], ref[col], err_msg=col)
    assert counts["accepted.COMMAND"] == cfg.n_steps + 1  # + the earlier session's one
    assert (
        counts.get("session.taken_over", 0) == 0 and counts["session.opened"] == 2
    )  # never displaced
    # IWGP/3 (R23a): the replayed HELLOs got COOKIEs and created no pending session
    assert counts["session.pending"] == 2 and counts["cookie.sent"] >= 3
    assert counts["retransmit.REPLY"] > 50
    for reason in ("auth", "duplicate", "unexpected", "session"):
        assert counts.get(f"rejected.{reason}", 0) > 0, (reason, counts)
    assert sum(n.values()) > 2 * cfg.n_steps
    print("hostile relay: bench counts", {k: v for k, v in sorted(counts.items()) if v})


# --------------------------------------------------------------------------- dying bench


def test_bench_killed_mid_run_fails_within_timeout(key_file, gateway_fmu):
    """SIGKILL at t = 1 s: the next doStep fails within step_timeout naming seq and time; rows so far are exact."""
    from fmpy.fmi1 import FMICallException

    cfg = loop_config(stop_time=2.0)
    ref = reference.simulate(cfg)
    n_ok = 1000
    with BenchProcess(key_file) as bench:
        g = GatewaySlave(gateway_fmu, bench.port, key_file, cfg.x0, step_timeout=0.5, retries=3)
        rows = [g.measurement()]
        for k in range(n_ok):
            rows.append(g.step(ref["tau"][k], ref["d1"][k], ref["d2"][k], 1e-3))
        bench.kill()
        t0 = time.perf_counter()
        with pytest.raises(FMICallException):
            g.step(ref["tau"][n_ok], 0.0, 0.0, 1e-3)
        waited = time.perf_counter() - t0
        g.close()
    assert waited < 0.5 + 0.3
    msg = "\n".join(g.messages)
    assert (
        f"seq={n_ok + 2}" in msg
    )  # seq 1 was the confirming HEARTBEAT and "t=1 s" in msg and "step_timeout=0.5" in msg, msg
    got = np.array(rows)
    want = np.column_stack([ref[c][: n_ok + 1] for c in ("theta1", "dtheta1", "theta2", "dtheta2")])
    np.testing.assert_array_equal(got, want)


def test_stop_answering_gives_timeout_naming_seq_and_time(key_file):
    with BenchProcess(key_file, "--stop-after", "0.25") as bench:
        c = GatewayClient(
            "127.0.0.1", bench.port, P.load_key(key_file), step_timeout=0.3, retries=4
        )
        c.connect()
        with pytest.raises(GatewayTimeout, match=r"seq=251 at t=0\.249 s after \d attempt"):
            for k in range(1000):
                c.step(k * 1e-3, 1e-3, 0.0)
        assert k == 249
        c.close(wait=0.0)
        counts = bench.stop()
    assert counts["accepted.COMMAND"] == 250 and counts["ignored.stopped"] >= 1


# --------------------------------------------------------------------------- keys and safety


def test_wrong_key_actuates_nothing(key_file, wrong_key_file, gateway_fmu):
    from fmpy.fmi1 import FMICallException

    with BenchProcess(key_file) as bench:
        with pytest.raises(FMICallException):
            GatewaySlave(gateway_fmu, bench.port, wrong_key_file)
        # the client library says the same, clearly
        with pytest.raises(GatewayError, match="rejected the HELLO's HMAC tag"):
            GatewayClient(
                "127.0.0.1", bench.port, P.load_key(wrong_key_file), step_timeout=0.5
            ).connect()
        counts = bench.stop()
        log = bench.stderr
    assert counts.get("accepted.COMMAND", 0) == 0 and counts.get("accepted.HELLO", 0) == 0
    assert counts["rejected.auth"] >= 2
    for k in (key_file, wrong_key_file):
        secret = Path(k).read_text().strip()
        assert secret not in log and secret[:16] not in log


def test_wrong_key_message_from_fmu(key_file, wrong_key_file, gateway_fmu):
    from fmpy.fmi1 import FMICallException

    with BenchProcess(key_file) as bench:
        holder = {}
        orig = GatewaySlave.__init__

        def init(self, *a, **kw):
            holder["self"] = self
            orig(self, *a, **kw)

        GatewaySlave.__init__ = init
        try:
            with pytest.raises(FMICallException):
                GatewaySlave(gateway_fmu, bench.port, wrong_key_file)
        finally:
            GatewaySlave.__init__ = orig
        bench.stop()
    msg = "\n".join(holder["self"].messages)
    assert (
        "handshake failed" in msg and "not the bench's key" in msg and "nothing was actuated" in msg
    ), msg
    assert Path(wrong_key_file).read_text().strip()[:16] not in msg


def test_no_bench_and_bad_key_file(tmp_path, key_file):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    c = GatewayClient("127.0.0.1", port, P.load_key(key_file), step_timeout=0.1, retries=1)
    t0 = time.perf_counter()
    with pytest.raises(GatewayError, match="no authenticated answer .* is the bench running"):
        c.connect()
    assert time.perf_counter() - t0 < 2.0


def test_torque_clamp_and_config_refusal(key_file):
    with BenchProcess(key_file, "--tau-limit", "0.5") as bench:
        key = P.load_key(key_file)
        c = GatewayClient("127.0.0.1", bench.port, key)
        c.connect()
        plant = Plant(PlantConfig())
        m = c.step(0.0, 1e-3, 2.0)
        assert m.status & P.Status.CLAMPED
        assert (m.theta1, m.dtheta1, m.theta2, m.dtheta2) == plant.step(0.5, 0.0, 0.0, 1e-3)
        m = c.step(1e-3, 1e-3, -0.1)
        assert not m.status & P.Status.CLAMPED
        c.close()
        with pytest.raises(
            GatewayError, match="refused the session: parameter 'i1' must be finite and > 0"
        ):
            GatewayClient("127.0.0.1", bench.port, key, config={"i1": -1.0}).connect()
        counts = bench.stop()
    assert counts["safety.clamped"] == 1


# --------------------------------------------------------------------------- hostile traffic


class RecordingClient(GatewayClient):
    """A client that keeps a copy of every datagram it sends (what an eavesdropper would capture)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.sent: list[bytes] = []
        self._lock = threading.Lock()

    def _send(self, data):
        with self._lock:
            self.sent.append(data)
        super()._send(data)


def test_flood_of_bad_datagrams_is_counted_and_harmless(key_file, wrong_key_file):
    """10 000 random, truncated, oversized, wrong-key and replayed datagrams during a valid lockstep run."""
    key, bad_key = P.load_key(key_file), P.load_key(wrong_key_file)
    plant = Plant(PlantConfig(), (0.05, 0.0, 0.0, 0.0))
    per_kind = 2000
    sent = {"bad_magic": 0, "truncated": 0, "oversized": 0, "auth": 0, "replayed": 0}
    with BenchProcess(key_file) as bench:
        c = RecordingClient(
            "127.0.0.1", bench.port, key, config={"theta1_0": 0.05}, step_timeout=2.0
        )
        c.connect()
        attack_done = threading.Event()
        mismatch = []
        steps = [0]

        def valid_run():
            h = 1e-3
            k = 0
            while k < 1500 or (not attack_done.is_set() and k < 60000):
                tau = 0.05 * math.sin(0.01 * k)
                m = c.step(k * h, h, tau)
                if (m.theta1, m.dtheta1, m.theta2, m.dtheta2) != plant.step(tau, 0.0, 0.0, h):
                    mismatch.append(k)
                k += 1
            steps[0] = k

        th = threading.Thread(target=valid_run)
        th.start()
        while len(c.sent) < 20:
            time.sleep(0.001)
        rng = random.Random(5)
        atk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        target = ("127.0.0.1", bench.port)
        kinds = [k for k in sent for _ in range(per_kind)]
        rng.shuffle(kinds)
        for i, kind in enumerate(kinds):
            captured = c.sent[
                rng.randrange(1, len(c.sent) - 1)
            ]  # a past COMMAND of the live session
            if kind == "bad_magic":
                d = b"XW" + bytes(rng.randrange(256) for _ in range(rng.randrange(14, 250)))
            elif kind == "truncated":
                d = captured[: rng.randrange(0, len(captured))]
            elif kind == "oversized":
                d = captured + bytes(rng.randrange(1, 64))
            elif kind == "auth":
                if i % 2:  # forged COMMAND in the live session with a wrong key
                    d = P.encode(P.Command(0.0, 1e-3, 10.0), bad_key, c.session, 10**6 + i)
                else:  # HELLO with a wrong key
                    d = P.encode(P.Hello(P.new_nonce(), 0, 1e-3, None), bad_key, 0, 0)
            else:  # replay of a captured, authentic datagram
                d = captured
            atk.sendto(d, target)
            sent[kind] += 1
            if i % 25 == 24:
                time.sleep(
                    0.002
                )  # stay below the socket buffer; we count the bench's drops, not the kernel's
        attack_done.set()
        th.join(120)
        assert not th.is_alive()
        atk.close()
        c.close()
        counts = bench.stop()
    assert mismatch == [] and steps[0] >= 1500
    assert sum(sent.values()) == 10_000
    for reason, n in sent.items():
        assert counts.get(f"rejected.{reason}", 0) == n, (reason, counts)
    own = counts.get("rejected.duplicate", 0)  # the valid client's own late retransmissions, if any
    assert counts["rejected"] == 10_000 + own
    assert counts["accepted.COMMAND"] == steps[0]


# --------------------------------------------------------------------------- real time


def test_realtime_mode_pacing_watchdog_and_age(key_file):
    from iwip_fmu.orchestration.pacing import Pacer

    with BenchProcess(key_file, "--watchdog", "150") as bench:
        # generous stale_after: this test checks flags and clocks, not latency (benchmarks/realtime_pacing.py does)
        c = GatewayClient(
            "127.0.0.1",
            bench.port,
            P.load_key(key_file),
            mode=P.Mode.REALTIME,
            step_timeout=2.0,
            stale_after=20e-3,
        )
        ack = c.connect()
        assert ack.mode == P.Mode.REALTIME and ack.period == 1e-3
        pacer = Pacer(1e-3)
        ages, times, status = [], [], 0
        for k in range(500):
            pacer.wait(k)
            m = c.step(k * 1e-3, 1e-3, 0.01)
            ages.append(m.data_age)
            times.append(m.bench_time)
            status |= m.status
        # the bench's own clock advanced with wall time; the measurements are fresh
        assert 0.3 < times[-1] <= 0.7
        assert np.median(ages) < 3e-3
        assert not status & P.Status.WATCHDOG
        time.sleep(0.5)  # no command for 500 ms > 150 ms watchdog: torque 0, WATCHDOG latched
        seen = 0
        for k in range(20):
            m = c.step(0.5 + k * 1e-3, 1e-3, 0.01)
            seen |= m.status
            if seen & P.Status.WATCHDOG and not m.status & (P.Status.STALE | P.Status.WATCHDOG):
                break
        assert seen & P.Status.WATCHDOG  # reported once ...
        assert not m.status & P.Status.WATCHDOG  # ... and cleared by the valid commands since
        assert c.heartbeat() is not None
        c.close()
        counts = bench.stop()
    assert counts["safety.watchdog_trips"] >= 1 and counts["rt.ticks"] > 400
    print(pacer.stats())


def test_sigint_logs_counts(key_file):
    import signal

    with BenchProcess(key_file) as bench:
        c = GatewayClient("127.0.0.1", bench.port, P.load_key(key_file))
        c.connect()
        c.step(0.0, 1e-3, 0.0)
        c.close()
        bench.proc.send_signal(signal.SIGINT)
        counts = bench.stop()
        assert bench.proc.returncode == 0
    assert (
        counts["accepted.COMMAND"] == 1
        and counts["accepted.HELLO"] == 1
        and counts["accepted.BYE"] == 1
    )


def test_impostor_bench_with_another_key_is_refused(key_file, wrong_key_file):
    """The other side with the wrong key: an 'ACK' that does not verify is never taken for a session."""
    srv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    srv.bind(("127.0.0.1", 0))
    srv.settimeout(5.0)
    bad = P.load_key(wrong_key_file)

    def impostor():
        for _ in range(2):
            try:
                data, addr = srv.recvfrom(4096)
            except OSError:
                return
            f = P.parse(data)
            nonce = data[16:32]
            srv.sendto(
                P.encode(
                    P.HelloAck(nonce, P.new_nonce(), 0, True, 1e-3, 5.0, 0.02, 1.0, (0, 0, 0, 0)),
                    bad,
                    1234,
                    0,
                ),
                addr,
            )
            assert f.type is P.MsgType.HELLO

    th = threading.Thread(target=impostor, daemon=True)
    th.start()
    c = GatewayClient(
        "127.0.0.1", srv.getsockname()[1], P.load_key(key_file), step_timeout=0.2, retries=1
    )
    with pytest.raises(
        GatewayError, match="HELLO_ACK does not verify .* wrong key; nothing was actuated"
    ):
        c.connect()
    assert c.counters["rejected.auth"] == 2 and c.session == 0
    th.join(5)
    srv.close()


def test_cli_help_and_gen_key(tmp_path):
    import subprocess
    import sys

    from iwip_fmu.gateway.benchproc import pythonpath

    env = dict(os.environ, PYTHONPATH=pythonpath())
    r = subprocess.run(
        [sys.executable, "-m", "iwip_fmu.orchestration.cli", "bench", "--help"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert r.returncode == 0 and "--stop-after" in r.stdout and "--tau-limit" in r.stdout
    k = tmp_path / "new.key"
    with BenchProcess(k, "--gen-key", "--exit-after", "0.2") as bench:
        bench.proc.wait(10)
    assert len(P.load_key(k)) == 32 and (k.stat().st_mode & 0o777) == 0o600
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "iwip_fmu.orchestration.cli",
            "bench",
            "--key-file",
            str(tmp_path / "none"),
            "--port",
            "0",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert r.returncode == 1 and "cannot read key file" in r.stderr and "Traceback" not in r.stderr
