"""The C bench (firmware/) on its own: build and C unit tests, a 10 000-datagram fuzz against the
sanitizer build, the wrong key, the command line and key files.

``make -C firmware check`` builds with AddressSanitizer + UndefinedBehaviorSanitizer
(``-fno-sanitize-recover``: any report aborts the process) and runs the C unit tests (SHA-256,
RFC 4231 HMAC cases 1-7, the spec's IWGP/3 test vectors reproduced by the bench itself, parser
edge cases, replay rules, sessions, bounds, FAULT, watchdog, key files).
"""

from __future__ import annotations

import os
import random
import re
import signal
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "firmware" / "tests"))
import fwbuild  # noqa: E402

from iwip_fmu.gateway import protocol as P  # noqa: E402
from iwip_fmu.gateway.client import GatewayClient, GatewayError  # noqa: E402
from iwip_fmu.model.plant import Plant, PlantConfig  # noqa: E402

pytestmark = [pytest.mark.network, pytest.mark.integration]

SANITIZER = re.compile(r"AddressSanitizer|UndefinedBehaviorSanitizer|runtime error|LeakSanitizer")


@pytest.fixture(scope="module")
def key_file(tmp_path_factory):
    return P.write_key(tmp_path_factory.mktemp("keys") / "bench.key")


@pytest.fixture(scope="module")
def asan_bench():
    fwbuild.make_bench(fwbuild.ASAN_BENCH)
    return fwbuild.c_bench_class(fwbuild.ASAN_BENCH)


@pytest.fixture(scope="module")
def c_bench():
    fwbuild.make_bench()
    return fwbuild.c_bench_class()


def test_make_check_runs_the_c_unit_tests():
    """`make -C firmware check`: sanitizer build, every C unit test passes (the count is printed)."""
    fwbuild.make("all")
    r = subprocess.run(
        ["make", "-C", str(fwbuild.FIRMWARE), "check"], capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    m = re.search(r"^unit: (\d+) checks, (\d+) failures", r.stdout, re.M)  # not mcu_unit
    assert m and int(m.group(1)) > 1000 and m.group(2) == "0", r.stdout[-2000:]
    assert not SANITIZER.search(r.stderr), r.stderr[-3000:]
    for exe in (fwbuild.BENCH, fwbuild.ASAN_BENCH):
        assert exe.is_file() and os.access(exe, os.X_OK)


def _fuzz_datagrams(rng: random.Random, live_session: int, captured: list[bytes], n_per: int):
    """(datagram, expected reason) pairs covering every reason the bench can give without the key."""
    out = []
    sizes = {t: P.SIZE[t] for t in P.MsgType}
    for _ in range(n_per):
        out.append((b"XW" + rng.randbytes(rng.randrange(14, 300)), "bad_magic"))
        out.append(
            (
                b"IWGP"[: rng.randrange(0, 4)]
                if rng.random() < 0.3
                else rng.randbytes(rng.randrange(0, 16)),
                "truncated",
            )
        )
        v = rng.choice([0, 1, 2, 255])
        t = rng.choice(list(P.MsgType))
        out.append((b"IWGP" + bytes([v, t]) + rng.randbytes(sizes[t] - 6), "bad_version"))
        bt = rng.choice([0, 9, 10, 100, 255])
        out.append((b"IWGP\x03" + bytes([bt]) + rng.randbytes(rng.randrange(10, 250)), "bad_type"))
        t = rng.choice(list(P.MsgType))
        n = sizes[t]
        if rng.random() < 0.5:
            out.append(
                (b"IWGP\x03" + bytes([t]) + rng.randbytes(rng.randrange(10, n - 6)), "truncated")
            )
        else:
            extra = rng.choice([1, 2, 50, 1500, 4000])
            out.append((b"IWGP\x03" + bytes([t]) + rng.randbytes(n - 6 + extra), "oversized"))
        t = rng.choice([P.MsgType.HELLO_ACK, P.MsgType.REPLY, P.MsgType.ERROR, P.MsgType.COOKIE])
        out.append((b"IWGP\x03" + bytes([t]) + rng.randbytes(sizes[t] - 6), "unexpected"))
        t = rng.choice([P.MsgType.COMMAND, P.MsgType.HEARTBEAT, P.MsgType.BYE])
        sid = rng.randrange(1, 2**32)
        if sid == live_session:
            sid ^= 1
        out.append(
            (
                b"IWGP\x03"
                + bytes([t])
                + b"\0\0"
                + sid.to_bytes(4, "little")
                + rng.randbytes(sizes[t] - 12),
                "session",
            )
        )
        # the live session id with a forged tag, or a HELLO with a random tag: auth
        if rng.random() < 0.5:
            body = bytearray(rng.choice(captured))
            body[rng.randrange(16, len(body))] ^= 1 << rng.randrange(8)
            out.append((bytes(body), "auth"))
        else:
            out.append(
                (
                    b"IWGP\x03\x01"
                    + rng.randbytes(P.SIZE[P.MsgType.HELLO] - 6)[:2]
                    + bytes(8)
                    + rng.randbytes(P.SIZE[P.MsgType.HELLO] - 16),
                    "auth",
                )
            )
        out.append(
            (rng.choice(captured), "replayed")
        )  # an authentic datagram of the live session, from elsewhere
        out.append((b"IWGP\x01\x01" + rng.randbytes(206), "bad_version"))  # an IWGP/1 HELLO (R3)
    return out


def test_fuzz_10000_datagrams_against_the_sanitizer_build(asan_bench, key_file):
    """10 000 garbage, truncated, oversized, wrong-type, wrong-session, forged and replayed datagrams while a
    lockstep session runs: the ASan/UBSan bench never crashes or reports, refuses every one under the reason
    R21 predicts, and the live session stays exact (the core plant, bit for bit)."""
    key = P.load_key(key_file)
    rng = random.Random(16)
    plant = Plant(PlantConfig(), (0.05, 0.0, 0.0, 0.0))

    class Recording(GatewayClient):
        sent: list[bytes] = []

        def _send(self, data):
            self.sent.append(data)
            super()._send(data)

    with asan_bench(key_file) as bench:
        c = Recording("127.0.0.1", bench.port, key, config={"theta1_0": 0.05}, step_timeout=2.0)
        c.connect()
        k = 0
        for k in range(50):
            m = c.step(k * 1e-3, 1e-3, 0.01)
            assert (m.theta1, m.dtheta1, m.theta2, m.dtheta2) == plant.step(0.01, 0.0, 0.0, 1e-3)
        captured = [d for d in c.sent[1:] if P.parse(d).type is P.MsgType.COMMAND]
        cases = _fuzz_datagrams(rng, c.session, captured, 1000)
        assert len(cases) == 10_000
        expected: dict[str, int] = {}
        atk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for i, (d, reason) in enumerate(cases):
            atk.sendto(d, ("127.0.0.1", bench.port))
            expected[reason] = expected.get(reason, 0) + 1
            if (
                i % 20 == 19
            ):  # interleave valid steps; stay below the socket buffer (we count the bench's drops)
                k += 1
                m = c.step(k * 1e-3, 1e-3, 0.01)
                assert (m.theta1, m.dtheta1, m.theta2, m.dtheta2) == plant.step(
                    0.01, 0.0, 0.0, 1e-3
                ), k
        atk.close()
        k += 1
        m = c.step(k * 1e-3, 1e-3, 0.01)
        assert (m.theta1, m.dtheta1, m.theta2, m.dtheta2) == plant.step(0.01, 0.0, 0.0, 1e-3)
        c.close()
        assert bench.proc.poll() is None
        counts = bench.stop()
    assert bench.proc.returncode == 0, bench.stderr[-3000:]
    assert not SANITIZER.search(bench.stderr), bench.stderr[-3000:]
    print("fuzz: bench counts", sorted(counts.items()), "expected", expected)
    for reason, n in expected.items():
        assert counts.get(f"rejected.{reason}", 0) == n, (reason, n, sorted(counts.items()))
    own = counts.get("rejected.duplicate", 0)  # the valid client's late retransmissions, if any
    assert counts["rejected"] == 10_000 + own
    assert counts["accepted.COMMAND"] == k + 1 and counts.get("safety.fault", 0) == 0
    assert counts.get("session.opened") == 1 and counts.get("session.taken_over", 0) == 0


def test_wrong_key_actuates_nothing_c(c_bench, key_file, tmp_path):
    """A gateway with another key: the C bench opens no session, steps nothing, says so with an advisory."""
    wrong = P.write_key(tmp_path / "wrong.key")
    with c_bench(key_file) as bench:
        with pytest.raises(
            GatewayError, match="rejected the HELLO's HMAC tag.*nothing was actuated"
        ):
            GatewayClient(
                "127.0.0.1", bench.port, P.load_key(wrong), step_timeout=0.3, retries=1
            ).connect()
        # a COMMAND forged with the wrong key and a guessed session id is dropped before anything is decoded
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for sid in (0, 1, 0x11223344):
            s.sendto(
                P.encode(P.Command(0.0, 1e-3, 5.0), P.load_key(wrong), sid, 1),
                ("127.0.0.1", bench.port),
            )
        s.close()
        time.sleep(0.1)
        counts = bench.stop()
    for k in (
        "accepted.HELLO",
        "accepted.COMMAND",
        "session.pending",
        "session.opened",
        "rt.ticks",
    ):
        assert counts.get(k, 0) == 0, (k, counts)
    assert (
        counts["rejected.auth"] >= 1
        and counts["rejected.session"] == 3
        and counts["advisory.sent"] >= 1
    )
    for kf in (key_file, wrong):
        assert Path(kf).read_text().strip()[:16] not in bench.stderr


def _run(*args, timeout=20):
    return subprocess.run(
        [str(fwbuild.BENCH), *map(str, args)], capture_output=True, text=True, timeout=timeout
    )


def test_cli_ready_line_flags_and_key_files(c_bench, tmp_path):
    """Flags and messages of the C bench's command line (R60-R63 for key files); every error is one line."""
    r = _run("--help")
    assert r.returncode == 0
    for flag in (
        "--host",
        "--port",
        "--key-file",
        "--gen-key",
        "--force",
        "--mode",
        "--tau-limit",
        "--watchdog",
        "--period",
        "--max-step",
        "--drop",
        "--latency",
        "--jitter",
        "--fault-seed",
        "--stop-after",
        "--crash-after",
        "--exit-after",
        "--stats",
        "--ignore-config",
        "--session-timeout",
    ):
        assert flag in r.stdout, flag
    k = tmp_path / "new.key"
    r = _run(
        "--key-file",
        k,
        "--gen-key",
        "--port",
        "0",
        "--exit-after",
        "0.1",
        "--stats",
        tmp_path / "s.json",
    )
    assert r.returncode == 0, r.stderr
    m = re.match(
        r"bench: ready host=127\.0\.0\.1 port=(\d+) protocol=IWGP/3 modes=lockstep,realtime "
        r"key-id=([0-9a-f]{8})\n$",
        r.stdout,
    )
    assert m and m.group(2) == P.key_id(P.load_key(k)), r.stdout
    assert stat.S_IMODE(k.stat().st_mode) == 0o600 and re.fullmatch(
        r"[0-9a-f]{64}\n", k.read_text()
    )
    assert '"accepted": 0' in (tmp_path / "s.json").read_text()
    old = k.read_text()
    r = _run("--key-file", k, "--gen-key", "--port", "0", "--exit-after", "0.1")
    assert (
        r.returncode == 1 and "exists; refusing to overwrite" in r.stderr and k.read_text() == old
    )
    link = tmp_path / "link.key"
    link.symlink_to(tmp_path / "dangling")
    r = _run("--key-file", link, "--gen-key", "--port", "0", "--exit-after", "0.1")
    assert r.returncode == 1 and "exists" in r.stderr and not (tmp_path / "dangling").exists()
    r = _run("--key-file", k, "--gen-key", "--force", "--port", "0", "--exit-after", "0.1")
    assert r.returncode == 0 and k.read_text() != old and stat.S_IMODE(k.stat().st_mode) == 0o600
    k.chmod(0o644)
    r = _run("--key-file", k, "--port", "0", "--exit-after", "0.1")
    assert r.returncode == 1 and "accessible by group/others" in r.stderr
    k.chmod(0o600)
    for bad_text in (
        "00" * 31 + "\n",
        "00" * 32 + " \n",
        "0O" * 32,
        "00" * 33,
        "passwordpassword\n",
    ):
        bad = tmp_path / "bad.key"
        bad.write_text(bad_text)
        bad.chmod(0o600)
        r = _run("--key-file", bad, "--port", "0", "--exit-after", "0.1")
        assert (
            r.returncode == 1
            and f"key file '{bad}'" in r.stderr
            and len(r.stderr.splitlines()) == 1
        ), bad_text
        assert bad_text.strip() not in r.stderr or len(bad_text.strip()) < 16
    r = _run("--key-file", tmp_path / "none", "--port", "0")
    assert r.returncode == 1 and "cannot read key file" in r.stderr
    for opt, value in (
        ("--watchdog", "inf"),
        ("--tau-limit", "1001"),
        ("--period", "0.001"),
        ("--max-step", "2"),
        ("--session-timeout", "nan"),
        ("--drop", "1"),
        ("--substeps", "1001"),
        ("--port", "70000"),
        ("--mode", "fast"),
        ("--bogus", "1"),
        ("--seed", "2147483648"),
    ):
        r = _run("--key-file", k, "--port", "0", opt, value, "--exit-after", "0.1")
        assert r.returncode != 0 and opt.lstrip("-").split("-")[0] in r.stderr, (opt, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith(
            "iwip-bench: error: "
        ), r.stderr


def test_sigterm_stops_cleanly_with_bye_shutdown(c_bench, key_file):
    """SIGTERM during a session: the peer gets BYE SHUTDOWN, the counts are logged, exit code 0."""
    with c_bench(key_file) as bench:
        c = GatewayClient("127.0.0.1", bench.port, P.load_key(key_file))
        c.connect()
        c.step(0.0, 1e-3, 0.1)
        bench.proc.send_signal(signal.SIGTERM)
        with pytest.raises(GatewayError, match="SHUTDOWN|ended|no reply"):
            for k in range(1, 200):
                c.step(k * 1e-3, 1e-3, 0.1)
                time.sleep(0.005)
        counts = bench.stop()
    assert (
        bench.proc.returncode == 0
        and counts["accepted.COMMAND"] >= 1
        and counts["session.ended"] == 1
    )
