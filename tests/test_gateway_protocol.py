"""IWGP/3 protocol unit tests: layouts, round trips, rejection reasons, sequence windows, test vectors
(against the code and against ``openssl dgst -mac HMAC``), key files, pacing, the in-process bench."""

from __future__ import annotations

import math
import os
import random
import re
import shutil
import struct
import subprocess
from pathlib import Path

import pytest

from iwip_fmu.gateway import protocol as P
from iwip_fmu.gateway.plantcfg import config_dict
from iwip_fmu.orchestration.pacing import Pacer

pytestmark = pytest.mark.core

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))
DOC = Path(__file__).resolve().parents[1] / "docs" / "gateway-protocol.md"

MESSAGES = [
    P.Hello(b"n" * 16, P.Mode.LOCKSTEP, 1e-3, None),
    P.Hello(
        b"m" * 16,
        P.Mode.REALTIME,
        2e-3,
        {
            **{k: float(i) + 0.5 for i, k in enumerate(P.CONFIG_F64)},
            **{k: i + 1 for i, k in enumerate(P.CONFIG_U32)},
        },
    ),
    P.Hello(
        b"s" * 16,
        P.Mode.LOCKSTEP,
        1e-3,
        {**{k: 1.0 for k in P.CONFIG_F64}, **{k: 3 for k in P.CONFIG_U32}, "seed": -7},
    ),
    P.Hello(b"c" * 16, P.Mode.REALTIME, 1e-3, None, 123456789, b"k" * 16),
    P.HelloAck(b"n" * 16, b"b" * 16, 1, True, 1e-3, 5.0, 0.02, 0.5, (0.05, -0.1, 1.5, 2.5)),
    P.Command(0.123, 1e-3, -0.25, 0.5, -0.125, 0.122),
    P.Cookie(b"n" * 16, 2**40 + 5, b"q" * 16),
    P.Reply(7, P.Status.CLAMPED | P.Status.WATCHDOG, 1.0, 0.1, 0.2, 0.3, 0.4, 0.5, 1e-4),
    P.Heartbeat(2.5, 3, 9),
    P.Bye(2),
    P.Error(P.ErrorCode.CONFIG, b"n" * 16, "parameter 'i1' must be finite and > 0"),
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
    d = P.encode(P.Command(1.0, 1e-3, 2.0, basis=0.999), KEY, 0x01020304, 0x0A0B0C0D)
    assert d[:4] == b"IWGP" and d[4] == 3 and d[5] == P.MsgType.COMMAND and d[6:8] == b"\0\0"
    assert d[8:12] == bytes([4, 3, 2, 1]) and d[12:16] == bytes([0x0D, 0x0C, 0x0B, 0x0A])
    assert struct.unpack_from("<6d", d, 16) == (1.0, 1e-3, 2.0, 0.0, 0.0, 0.999)
    # sizes in docs/gateway-protocol.md
    assert {t.name: s for t, s in P.SIZE.items()} == {
        "HELLO": 236,
        "HELLO_ACK": 148,
        "COMMAND": 96,
        "REPLY": 112,
        "HEARTBEAT": 64,
        "BYE": 56,
        "ERROR": 120,
        "COOKIE": 88,
    }
    # the HELLO's cookie: hflags bit 1, time (u64) at 180, MAC at 188; the COOKIE's at 32 and 40
    h = P.encode(MESSAGES[3], KEY, 0, 0)
    assert h[33] == P.HELLO_COOKIE and struct.unpack_from("<Q", h, 180) == (123456789,)
    assert h[188:204] == b"k" * 16 and P.encode(MESSAGES[0], KEY, 0, 0)[180:204] == bytes(24)
    k = P.encode(MESSAGES[6], KEY, 0, 0)
    assert k[16:32] == b"n" * 16 and struct.unpack_from("<Q", k, 32) == (2**40 + 5,)
    assert k[40:56] == b"q" * 16
    text = DOC.read_text()
    for t, s in P.SIZE.items():
        assert re.search(rf"\| {t.name} \|.*\| {s} \|", text), t.name
    # the seed is a signed int32 at offset 172 of HELLO; the ERROR's nonce at offset 24
    h = P.encode(MESSAGES[2], KEY, 0, 0)
    assert struct.unpack_from("<i", h, 172) == (-7,)
    e = P.encode(MESSAGES[-1], KEY, 0, 0)
    assert e[24:40] == b"n" * 16 and e[87] == 0


def test_error_text_is_printable_ascii_and_nul_terminated():
    raw = P.encode_text("é" + "x" * 100 + "\x07")
    assert len(raw) == 48 and raw[47] == 0 and raw[0:1] == b"?"
    assert P.decode_text(b"ab\x01c" + bytes(44)) == "ab?c"
    assert P.decode_text(b"z" * 48) == "z" * 48  # no NUL: read 48 bytes, never past them


def test_sequence_numbers_are_never_masked():
    with pytest.raises(ValueError, match="sequence number"):
        P.encode(P.Bye(0), KEY, 1, P.SEQ_MAX + 1)
    assert P.parse(P.encode(P.Bye(0), KEY, 1, P.SEQ_MAX)).seq == P.SEQ_MAX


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
    assert _reason(good[:4] + b"\x01" + good[5:]) == "bad_version"  # IWGP/1 is refused
    assert _reason(good[:4] + b"\x02" + good[5:]) == "bad_version"  # and IWGP/2
    assert _reason(good[:4] + b"\x04" + good[5:]) == "bad_version"
    assert _reason(good[:5] + b"\x63" + good[6:]) == "bad_type"
    assert _reason(good, OTHER) == "auth"
    flipped = bytearray(good)
    flipped[30] ^= 1
    assert _reason(bytes(flipped)) == "auth"
    # a changed header field (the sequence number, the reserved flags) breaks the tag too
    assert _reason(good[:12] + struct.pack("<I", 2) + good[16:]) == "auth"
    assert _reason(good[:6] + b"\x01\x00" + good[8:]) == "auth"
    with pytest.raises(P.Rejected, match="IWGP/1, this side speaks IWGP/3"):
        P.parse(good[:4] + b"\x01" + good[5:])


def test_reasons_are_listed_in_check_order():
    assert (
        P.REASONS.index("unexpected")
        < P.REASONS.index("session")
        < P.REASONS.index("auth")
        < P.REASONS.index("replayed")
        < P.REASONS.index("peer")
    )


def test_random_bytes_never_accepted():
    rng = random.Random(1)
    for _ in range(2000):
        n = rng.randrange(0, 300)
        with pytest.raises(P.Rejected):
            P.decode(bytes(rng.randrange(256) for _ in range(n)), KEY)


def test_zero_tag_advisory_is_unauthenticated():
    d = P.encode(P.Error(P.ErrorCode.AUTH, b"q" * 16, "wrong key"), None, 0, 0)
    f = P.parse(d)
    assert f.zero_tag
    with pytest.raises(P.Rejected):
        f.verify(KEY)
    err = f.unauthenticated()
    assert err.code == P.ErrorCode.AUTH and err.nonce == b"q" * 16


def test_session_keys_differ_per_direction_nonce_and_session():
    c2b, b2c = P.session_keys(KEY, b"c" * 16, b"b" * 16, 1)
    assert c2b != b2c
    assert c2b != P.session_keys(KEY, b"c" * 16, b"b" * 16, 2)[0]
    assert c2b != P.session_keys(KEY, b"d" * 16, b"b" * 16, 1)[0]
    assert c2b != P.session_keys(OTHER, b"c" * 16, b"b" * 16, 1)[0]
    # a datagram of one direction does not verify in the other, nor in another session
    d = P.encode(P.Command(0, 1e-3, 0), c2b, 1, 1)
    assert _reason(d, b2c) == "auth"
    assert _reason(d, P.session_keys(KEY, b"c" * 16, b"x" * 16, 1)[0]) == "auth"
    assert len(P.kdf_input(P.LABEL_C2B, b"c" * 16, b"b" * 16, 1)) == 46 and len(P.LABEL_C2B) == 10


def test_seq_window_accepts_only_higher_and_classifies_drops():
    w = P.SeqWindow()
    assert w.check(0) == "latest"  # seq 0 is never accepted
    for s in (1, 2, 3, 5):
        assert w.check(s) == "new"
        w.accept(s)
    assert w.check(5) == "latest"
    assert w.check(3) == "replayed"
    assert w.check(4) == "out_of_order"  # older than the newest, never seen: late, still dropped
    with pytest.raises(ValueError):
        w.accept(4)  # an older seq is never accepted (not "IPsec style")
    w.accept(200)
    assert w.check(100) == "replayed" and w.check(5) == "replayed"  # 64 or more below: replays
    assert w.check(199) == "out_of_order"
    assert w.check(200) == "latest" and w.check(201) == "new"
    w.accept(200 + 64)  # d = 64: the bitmap is reset, no shift by >= 64
    assert w.bits == 1 and w.check(200) == "replayed"


def test_counters_summary():
    c = P.Counters()
    c.accept(P.MsgType.COMMAND)
    c.reject("auth")
    c.reject("auth")
    assert (c.accepted, c.rejected) == (1, 2)
    assert "rejected.auth=2" in c.summary()


def test_fault_cause_in_status_bits():
    s = P.Status.FAULT | (P.FaultCause.STEP << P.FAULT_CAUSE_SHIFT)
    assert P.fault_cause(s) == 2 and "step h" in P.describe_fault(s)
    s = P.Status.FAULT | (P.FaultCause.BASIS << P.FAULT_CAUSE_SHIFT)
    assert P.fault_cause(s) == 6 and "basis" in P.describe_fault(s)
    assert P.BENCH_STATUS_MASK & P.Status.STALE == 0


# ---------------------------------------------------------------------- test vectors (docs)


def doc_vectors() -> dict[str, str]:
    """The ``name = hex`` lines of the test-vector block of docs/gateway-protocol.md."""
    text = DOC.read_text()
    block = text.split("<!-- iwgp3-test-vectors -->", 1)[1].split("```", 2)[1]
    out = {}
    for line in block.strip().splitlines():
        name, value = (s.strip() for s in line.split("=", 1))
        out[name] = value
    return out


VEC_CONFIG = {**config_dict(), "theta1_0": 0.05, "seed": -1}
VEC_COOKIE_TIME = 5_000_000  #: [us], the bench clock of the C unit test that replays the vectors


def _vec_cookie(nc: bytes) -> bytes:
    v = doc_vectors()
    return P.cookie_mac(
        bytes.fromhex(v["bench_secret"]), bytes.fromhex(v["cookie_addr"]), nc, VEC_COOKIE_TIME
    )


VEC_MESSAGES = {
    "HELLO": (lambda nc, nb: P.Hello(nc, 0, 1e-3, VEC_CONFIG), "K", 0, 0),
    "COOKIE": (lambda nc, nb: P.Cookie(nc, VEC_COOKIE_TIME, _vec_cookie(nc)), "K", 0, 0),
    "HELLO_COOKIE": (
        lambda nc, nb: P.Hello(nc, 0, 1e-3, VEC_CONFIG, VEC_COOKIE_TIME, _vec_cookie(nc)),
        "K",
        0,
        0,
    ),
    "HELLO_ACK": (
        lambda nc, nb: P.HelloAck(nc, nb, 0, True, 1e-3, 5.0, 0.02, 1.0, (0.05, 0.0, 0.0, 0.0)),
        "K",
        None,
        0,
    ),
    "ERROR_CONFIG": (
        lambda nc, nb: P.Error(P.ErrorCode.CONFIG, nc, "parameter 'i1' must be finite and > 0"),
        "K",
        0,
        0,
    ),
    "ERROR_AUTH": (
        lambda nc, nb: P.Error(P.ErrorCode.AUTH, nc, "HELLO tag does not verify: wrong key"),
        None,
        0,
        0,
    ),
    "HEARTBEAT_c2b": (lambda nc, nb: P.Heartbeat(0.0, 0, 0), "K_c2b", None, 1),
    "HEARTBEAT_b2c": (lambda nc, nb: P.Heartbeat(0.0, 0, 1), "K_b2c", None, 1),
    "COMMAND": (lambda nc, nb: P.Command(0.0, 1e-3, 0.25, 0.0, 0.0, 0.0), "K_c2b", None, 2),
    "REPLY": (
        lambda nc, nb: P.Reply(2, 0, 1e-3, 0.05, 0.0, 0.5, -0.25, 0.25, 0.0),
        "K_b2c",
        None,
        2,
    ),
    "BYE_c2b": (lambda nc, nb: P.Bye(0), "K_c2b", None, 3),
    "BYE_b2c": (lambda nc, nb: P.Bye(0), "K_b2c", None, 3),
}


def _vec_keys(v):
    K, nc, nb = bytes.fromhex(v["K"]), bytes.fromhex(v["nonce_c"]), bytes.fromhex(v["nonce_b"])
    S = int(v["session"], 16)
    c2b, b2c = P.session_keys(K, nc, nb, S)
    return K, nc, nb, S, {"K": K, "K_c2b": c2b, "K_b2c": b2c, None: None}


def test_vectors_match_code():
    """Every vector of the spec is what this implementation computes, byte for byte (and decodes back)."""
    v = doc_vectors()
    K, nc, nb, S, keys = _vec_keys(v)
    assert v["K_c2b"] == keys["K_c2b"].hex() and v["K_b2c"] == keys["K_b2c"].hex()
    assert v["kdf_c2b"] == P.kdf_input(P.LABEL_C2B, nc, nb, S).hex()
    assert v["kdf_b2c"] == P.kdf_input(P.LABEL_B2C, nc, nb, S).hex()
    assert v["key_id"] == P.key_id(K)
    addr = P.address_bytes(("127.0.0.1", 0x1234))
    assert (
        v["cookie_addr"] == addr.hex()
        and v["cookie_time_le"] == struct.pack("<Q", VEC_COOKIE_TIME).hex()
    )
    assert v["cookie_input"] == P.cookie_input(addr, nc, VEC_COOKIE_TIME).hex()
    assert v["cookie"] == _vec_cookie(nc).hex()
    assert set(VEC_MESSAGES) | {n + ".tag" for n in VEC_MESSAGES} <= set(v)
    for name, (make, kname, session, seq) in VEC_MESSAGES.items():
        d = P.encode(make(nc, nb), keys[kname], S if session is None else session, seq)
        assert d[:-32].hex() == v[name], name
        assert d[-32:].hex() == v[name + ".tag"], name
        f = P.parse(d)
        msg = f.unauthenticated() if kname is None else f.verify(keys[kname])
        assert msg == make(nc, nb) or name.startswith("HELLO"), name
    # the two BYEs: same bytes, different tags (direction keys)
    assert v["BYE_c2b"] == v["BYE_b2c"] and v["BYE_c2b.tag"] != v["BYE_b2c.tag"]


def _openssl_hmac(hexkey: str, data: bytes) -> str:
    exe = shutil.which("openssl")
    if exe is None:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail("openssl is required in CI (Debian package 'openssl')")
        pytest.skip("openssl not installed")
    r = subprocess.run(
        [exe, "dgst", "-sha256", "-mac", "HMAC", "-macopt", f"hexkey:{hexkey}"],
        input=data,
        capture_output=True,
        timeout=30,
        check=True,
    )
    return r.stdout.decode().strip().rsplit(" ", 1)[-1]


def test_vectors_match_openssl():
    """The spec's session keys and tags, recomputed from the spec's bytes by an independent HMAC (OpenSSL)."""
    v = doc_vectors()
    keyhex = {"K": v["K"], "K_c2b": v["K_c2b"], "K_b2c": v["K_b2c"]}
    assert _openssl_hmac(v["K"], bytes.fromhex(v["kdf_c2b"])) == v["K_c2b"]
    assert _openssl_hmac(v["K"], bytes.fromhex(v["kdf_b2c"])) == v["K_b2c"]
    assert (
        bytes.fromhex(v["kdf_c2b"])[:10] == b"IWGP/3 c2b" and len(bytes.fromhex(v["kdf_b2c"])) == 46
    )
    # the cookie: the first 16 bytes of HMAC(bench secret, cookie_input), 43 bytes of input
    ci = bytes.fromhex(v["cookie_input"])
    assert ci[:13] == b"IWGP/3 cookie" and len(ci) == 43
    assert _openssl_hmac(v["bench_secret"], ci)[:32] == v["cookie"]
    assert v["cookie"] in v["COOKIE"] and v["cookie"] in v["HELLO_COOKIE"]
    for name, (_, kname, _, _) in VEC_MESSAGES.items():
        if kname is None:
            assert v[name + ".tag"] == "00" * 32
            continue
        assert _openssl_hmac(keyhex[kname], bytes.fromhex(v[name])) == v[name + ".tag"], name
    import hashlib

    assert hashlib.sha256(b"IWGP/1 key-id" + bytes.fromhex(v["K"])).hexdigest()[:8] == v["key_id"]


# ---------------------------------------------------------------------- key files


def test_key_file_round_trip_and_mode(tmp_path):
    k = P.write_key(tmp_path / "k")
    assert (k.stat().st_mode & 0o777) == 0o600
    text = k.read_bytes()
    assert len(text) == 65 and text.endswith(b"\n") and re.fullmatch(rb"[0-9a-f]{64}\n", text)
    assert P.load_key(k) == bytes.fromhex(text.decode())
    crlf = tmp_path / "crlf"
    crlf.write_bytes(text[:-1] + b"\r\n")
    crlf.chmod(0o600)
    assert P.load_key(crlf) == P.load_key(k)


@pytest.mark.parametrize(
    "content",
    [
        b"ab" * 16 + b"\n",
        b"ab" * 31 + b"a\n",
        b"ab" * 31 + b"aO\n",
        b" " + b"ab" * 32,
        b"ab" * 32 + b"\n\n",
        b"ab" * 33,
        b"passwordpassword",
        b"\x00\xff" * 16,
        b"",
    ],
    ids=[
        "32hex",
        "63hex",
        "typo",
        "leading-space",
        "two-newlines",
        "66hex",
        "password",
        "raw",
        "empty",
    ],
)
def test_key_file_format_is_exact(tmp_path, content):
    """L5: only 64 hex digits and an optional newline; every other content is an error, never a raw key."""
    p = tmp_path / "bad.key"
    p.write_bytes(content)
    p.chmod(0o600)
    with pytest.raises(P.KeyFileError, match="is not 64 hex digits") as e:
        P.load_key(p)
    assert content.decode("latin-1").strip() not in str(e.value) or not content.strip()


def test_key_file_loading_checks(tmp_path):
    """M4: a regular file, no group/other bits, size capped; a FIFO does not hang; names the file only."""
    good = P.write_key(tmp_path / "good.key")
    secret = good.read_text().strip()
    loose = tmp_path / "loose.key"
    loose.write_text(secret + "\n")
    for mode in (0o644, 0o640, 0o604, 0o660, 0o602):
        loose.chmod(mode)
        with pytest.raises(
            P.KeyFileError,
            match=r"accessible by group/others \(mode 0%o\)" % mode,  # noqa: UP031
        ) as e:
            P.load_key(loose)
        assert secret[:16] not in str(e.value)
    with pytest.raises(P.KeyFileError, match="not a regular file"):
        P.load_key(tmp_path)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo, 0o600)
    with pytest.raises(P.KeyFileError, match="not a regular file"):
        P.load_key(fifo)  # opened non-blocking: no hang waiting for a writer
    big = tmp_path / "big.key"
    big.write_bytes(b"0" * 5000)
    big.chmod(0o600)
    with pytest.raises(P.KeyFileError, match="more than 4096"):
        P.load_key(big)
    with pytest.raises(P.KeyFileError, match="cannot read key file"):
        P.load_key(tmp_path / "missing")
    link = tmp_path / "link.key"
    link.symlink_to(good)
    assert P.load_key(link) == P.load_key(good)  # links are followed on load, the target is checked


def test_gen_key_never_overwrites_or_follows_links(tmp_path):
    """M4: O_EXCL|O_NOFOLLOW: an existing file (even 0644) or a link is refused; --force replaces the link itself."""
    existing = tmp_path / "prod.key"
    existing.write_text("keep me\n")
    existing.chmod(0o644)
    with pytest.raises(P.KeyFileError, match="exists; refusing to overwrite"):
        P.write_key(existing)
    assert existing.read_text() == "keep me\n" and existing.stat().st_mode & 0o777 == 0o644
    target = tmp_path / "target.key"
    target.write_text("target\n")
    link = tmp_path / "link.key"
    link.symlink_to(target)
    with pytest.raises(P.KeyFileError, match="exists"):
        P.write_key(link)
    dangling = tmp_path / "dangling.key"
    dangling.symlink_to(tmp_path / "nowhere")
    with pytest.raises(P.KeyFileError, match="exists"):
        P.write_key(dangling)
    assert not (tmp_path / "nowhere").exists()
    # --force: a new 0600 file renamed over the path; the link's target is untouched
    P.write_key(link, force=True)
    assert (
        not link.is_symlink()
        and link.stat().st_mode & 0o777 == 0o600
        and len(P.load_key(link)) == 32
    )
    assert target.read_text() == "target\n"
    P.write_key(existing, force=True)
    assert existing.stat().st_mode & 0o777 == 0o600 and len(P.load_key(existing)) == 32
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "dangling.key",
        "link.key",
        "prod.key",
        "target.key",
    ]


def test_key_material_not_in_reprs():
    """L11: BenchConfig and Session reprs carry no key."""
    from iwip_fmu.gateway.bench import BenchConfig, Session
    from iwip_fmu.model.plant import Plant

    cfg = BenchConfig(key=KEY)
    assert KEY.hex() not in repr(cfg) and repr(KEY) not in repr(cfg)
    kc, kb = P.session_keys(KEY, b"c" * 16, b"b" * 16, 5)
    s = Session(5, kc, kb, ("127.0.0.1", 1), 0, b"c" * 16, Plant(), b"ack")
    for k in (kc, kb):
        assert repr(k) not in repr(s) and k.hex() not in repr(s)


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


def test_conformance_checklist_names_existing_tests():
    """Every test the spec's conformance checklist names exists in tests/test_gateway_*.py."""
    import fnmatch

    text = DOC.read_text()
    checklist = text.split("## Conformance checklist", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"`(test_[a-z0-9_*]+)`", checklist))
    assert len(named) > 20
    defined = set()
    for f in DOC.parents[1].joinpath("tests").glob("test_gateway_*.py"):
        defined |= set(re.findall(r"^def (test_\w+)", f.read_text(), re.M))
    missing = [n for n in named if not fnmatch.filter(defined, n)]
    assert missing == []
