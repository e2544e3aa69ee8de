"""IWGP/1 protocol unit tests: layouts, round trips, rejection reasons, anti-replay window, keys, pacing."""
from __future__ import annotations

import math
import random
import struct

import pytest

from iwip_fmu.gateway import protocol as P
from iwip_fmu.orchestration.pacing import Pacer

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))

MESSAGES = [
    P.Hello(b"n" * 16, P.Mode.LOCKSTEP, 1e-3, None),
    P.Hello(b"m" * 16, P.Mode.REALTIME, 2e-3, {**{k: float(i) + 0.5 for i, k in enumerate(P.CONFIG_F64)},
                                               **{k: i + 1 for i, k in enumerate(P.CONFIG_U32)}}),
    P.HelloAck(b"n" * 16, b"b" * 16, 1, True, 1e-3, 5.0, 0.02, (0.05, -0.1, 1.5, 2.5)),
    P.Command(0.123, 1e-3, -0.25, 0.5, -0.125),
    P.Reply(7, P.Status.CLAMPED | P.Status.WATCHDOG, 1.0, 0.1, 0.2, 0.3, 0.4, 0.5, 1e-4),
    P.Heartbeat(2.5, 3, 9),
    P.Bye(2),
    P.Error(P.ErrorCode.CONFIG, 3, "parameter 'i1' must be finite and > 0"),
]


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: type(m).__name__)
def test_round_trip_fixed_size(msg):
    d = P.encode(msg, KEY, 0x12345678, 42)
    t = P._TYPE_OF[type(msg)]
    assert len(d) == P.SIZE[t] <= P.MAX_SIZE
    f, back = P.decode(d, KEY)
    assert (f.type, f.session, f.seq) == (t, 0x12345678, 42)
    assert back == msg


def test_header_layout_is_little_endian_and_documented():
    d = P.encode(P.Command(1.0, 1e-3, 2.0), KEY, 0x01020304, 0x0A0B0C0D)
    assert d[:4] == b"IWGP" and d[4] == 1 and d[5] == P.MsgType.COMMAND
    assert d[8:12] == bytes([4, 3, 2, 1]) and d[12:16] == bytes([0x0D, 0x0C, 0x0B, 0x0A])
    assert struct.unpack_from("<5d", d, 16) == (1.0, 1e-3, 2.0, 0.0, 0.0)
    # sizes in docs/gateway-protocol.md
    assert {t.name: s for t, s in P.SIZE.items()} == {
        "HELLO": 212, "HELLO_ACK": 140, "COMMAND": 88, "REPLY": 112, "HEARTBEAT": 64, "BYE": 56, "ERROR": 104}


def _reason(data, key=KEY):
    with pytest.raises(P.Rejected) as e:
        P.decode(data, key)
    return e.value.reason


def test_rejections_per_reason():
    good = P.encode(P.Command(0.0, 1e-3, 0.1), KEY, 5, 1)
    assert _reason(good[:10]) == "truncated"
    assert _reason(good[:-1]) == "truncated"
    assert _reason(good + b"\0") == "oversized"
    assert _reason(good + bytes(2000)) == "oversized"
    assert _reason(b"XXXX" + good[4:]) == "bad_magic"
    assert _reason(good[:4] + b"\x02" + good[5:]) == "bad_version"
    assert _reason(good[:5] + b"\x63" + good[6:]) == "bad_type"
    assert _reason(good, OTHER) == "auth"
    flipped = bytearray(good)
    flipped[30] ^= 1
    assert _reason(bytes(flipped)) == "auth"
    # a changed header field (e.g. the sequence number) breaks the tag too
    assert _reason(good[:12] + struct.pack("<I", 2) + good[16:]) == "auth"


def test_random_bytes_never_accepted():
    rng = random.Random(1)
    for _ in range(2000):
        n = rng.randrange(0, 300)
        with pytest.raises(P.Rejected):
            P.decode(bytes(rng.randrange(256) for _ in range(n)), KEY)


def test_zero_tag_advisory_is_unauthenticated():
    d = P.encode(P.Error(P.ErrorCode.AUTH, 0, "wrong key"), None, 0, 0)
    f = P.parse(d)
    with pytest.raises(P.Rejected):
        f.verify(KEY)
    assert f.unauthenticated().code == P.ErrorCode.AUTH


def test_session_keys_differ_per_nonce_and_session():
    a = P.session_key(KEY, b"c" * 16, b"b" * 16, 1)
    assert a != P.session_key(KEY, b"c" * 16, b"b" * 16, 2)
    assert a != P.session_key(KEY, b"d" * 16, b"b" * 16, 1)
    assert a != P.session_key(OTHER, b"c" * 16, b"b" * 16, 1)
    # a datagram of one session does not verify in another
    d = P.encode(P.Command(0, 1e-3, 0), a, 1, 1)
    assert _reason(d, P.session_key(KEY, b"c" * 16, b"x" * 16, 1)) == "auth"


def test_seq_window_replay_and_out_of_order():
    w = P.SeqWindow()
    for s in (1, 2, 3, 5):
        assert w.check(s) == "new"
        w.accept(s)
    assert w.check(5) == "latest"
    assert w.check(3) == "replayed"
    assert w.check(4) == "out_of_order"  # older than the newest, never seen: late
    w.accept(4)
    assert w.check(4) == "replayed"
    w.accept(200)
    assert w.check(100) == "replayed" and w.check(5) == "replayed"  # beyond the window: taken as replays
    assert w.check(199) == "out_of_order"
    assert w.check(200) == "latest" and w.check(201) == "new"


def test_counters_summary():
    c = P.Counters()
    c.accept(P.MsgType.COMMAND)
    c.reject("auth")
    c.reject("auth")
    assert (c.accepted, c.rejected) == (1, 2)
    assert "rejected.auth=2" in c.summary()


def test_key_file(tmp_path):
    k = P.write_key(tmp_path / "k")
    assert (k.stat().st_mode & 0o777) == 0o600
    key = P.load_key(k)
    assert len(key) == 32
    raw = tmp_path / "raw"
    raw.write_bytes(b"\x00\xff" * 10)
    assert P.load_key(raw) == b"\x00\xff" * 10
    short = tmp_path / "short"
    short.write_text("abcd")
    with pytest.raises(P.KeyFileError, match="at least 16"):
        P.load_key(short)
    with pytest.raises(P.KeyFileError, match="cannot read key file"):
        P.load_key(tmp_path / "missing")
    # messages never carry key material
    secret = tmp_path / "secret"
    secret.write_text("00" * 8)
    with pytest.raises(P.KeyFileError) as e:
        P.load_key(secret)
    assert "00000000" not in str(e.value)


# ---------------------------------------------------------------------- pacing


class FakeClock:
    """Deterministic clock: sleep advances time by the request plus an overshoot."""

    def __init__(self, overshoot=50e-6):
        self.t, self.overshoot = 100.0, overshoot

    def clock(self):
        self.t += 1e-6  # every reading costs 1 us (so spinning terminates)
        return self.t

    def sleep(self, d):
        self.t += d + self.overshoot


def test_pacer_absolute_deadlines_no_drift():
    fc = FakeClock(overshoot=150e-6)  # less than the spin margin: always on time
    p = Pacer(1e-3, rtf=1.0, clock=fc.clock, sleep=fc.sleep)
    for k in range(1000):
        p.wait(k)
        fc.t += 300e-6  # work per step
    st = p.stats()
    assert st.steps == 1000 and st.missed == 0 and st.max < 5e-6
    # 1000 steps end at t0 + 999 ms, no accumulated sleep overshoot
    assert abs((fc.t - 300e-6) - (p.t0 + 0.999)) < 1e-5


def test_pacer_rtf_and_missed_deadlines():
    fc = FakeClock()
    p = Pacer(1e-3, rtf=2.0, clock=fc.clock, sleep=fc.sleep)
    assert p.wall_step == 0.5e-3
    for k in range(100):
        p.wait(k)
        fc.t += 2e-3 if k == 50 else 1e-4  # one overrun of 4 wall steps
    st = p.stats()
    assert st.missed >= 3 and st.max >= 1.4e-3
    assert 0.0 < st.met_fraction < 1.0
    assert math.isclose(st.p99, sorted(p.lateness)[98])
    with pytest.raises(ValueError):
        Pacer(0.0)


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
    addr = peer.getsockname()
    nonce = P.new_nonce()
    b.handle(P.encode(P.Hello(nonce, mode, 1e-3, None), KEY, 0, 0), addr, 0.0)
    f, ack = P.decode(peer.recv(4096), KEY)
    assert f.type is P.MsgType.HELLO_ACK and ack.nonce == nonce
    return addr, f.session, P.session_key(KEY, nonce, ack.bench_nonce, f.session), nonce


@pytest.mark.network
def test_bench_drops_out_of_order_replayed_wrong_peer_and_session(bench_and_peer):
    b, peer = bench_and_peer
    addr, sid, ks, nonce = _handshake(b, peer)
    other = ("127.0.0.1", 9)  # never answered: every datagram from there is dropped before any reply

    def cmd(seq, tau=0.1, session=sid, key=ks):
        return P.encode(P.Command((seq - 1) * 1e-3, 1e-3, tau), key, session, seq)

    def reply():
        f, r = P.decode(peer.recv(4096), ks)
        return f, r

    b.handle(cmd(1), addr, 0.0)
    f1, r1 = reply()
    assert r1.echo_seq == 1
    b.handle(cmd(3), addr, 0.0)  # gap in lockstep
    b.handle(cmd(1), other, 0.0)  # captured datagram replayed from elsewhere
    b.handle(cmd(2), ("127.0.0.1", 9), 0.0)  # next seq, but not from the session's address
    b.handle(cmd(2, session=sid ^ 1), addr, 0.0)  # unknown session
    b.handle(cmd(2, key=OTHER), addr, 0.0)  # wrong key
    b.handle(P.encode(P.Reply(1, 0, 0, 0, 0, 0, 0, 0, 0), ks, sid, 9), addr, 0.0)  # a type the bench never takes
    b.handle(P.encode(P.Hello(nonce, 0, 1e-3, None), KEY, 0, 0), other, 0.0)  # HELLO replayed from elsewhere
    b.handle(cmd(1), addr, 0.0)  # the client's retry: cached reply, no second step
    f1b, r1b = reply()
    assert f1b.data == f1.data
    b.handle(cmd(2), addr, 0.0)
    _, r2 = reply()
    assert r2.echo_seq == 2 and r2.bench_time == pytest.approx(2e-3)
    b.handle(cmd(1), addr, 0.0)  # a late duplicate of an older command from the client itself
    c = b.counters
    assert c["accepted.COMMAND"] == 2 and c["retransmit.REPLY"] == 1
    assert {k: v for k, v in c.items() if k.startswith("rejected.")} == {
        "rejected.out_of_order": 1, "rejected.replayed": 2, "rejected.peer": 1, "rejected.session": 1,
        "rejected.auth": 1, "rejected.unexpected": 1, "rejected.duplicate": 1}


@pytest.mark.network
def test_bench_realtime_takes_newest_and_drops_late_commands(bench_and_peer):
    b, peer = bench_and_peer
    addr, sid, ks, _ = _handshake(b, peer, P.Mode.REALTIME)
    for seq in (1, 5, 3):  # 3 arrives after 5: late, not seen, inside the window
        b.handle(P.encode(P.Command(0.0, 1e-3, 0.01 * seq), ks, sid, seq), addr, 0.0)
    assert b.counters["accepted.COMMAND"] == 2 and b.counters["rejected.out_of_order"] == 1
    assert b.session.cmd[0] == pytest.approx(0.05)
