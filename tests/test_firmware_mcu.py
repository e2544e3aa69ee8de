"""The bench on a microcontroller: the Cortex-M7 firmware image (firmware/port/mps2) booted in
qemu-system-arm (mps2-an500), its UART on a TCP socket, reached through ``iwip-fmu serial-bridge``.

* the shipped ``paper_dostw_gateway`` scenario in lockstep through bridge and board, up to and
  through the first push: within 1e-9 of the plant-FMU run (the board's doubles are IEEE-754
  binary64 on the M7's FPU; only newlib's ``sin``/``cos`` can differ from glibc's, in the last bit;
  benchmarks/mcu_lockstep.py runs the full 30 s);
* gateway process tests of the Linux C bench rerun unchanged against the board (wrong key,
  clamp/config refusal, the review's H1 triggers with torque 0 on every fault) and the
  C bench's datagram fuzz (1 000 datagrams) during a live session;
* the serial link itself hostile: truncated, overlong, badly escaped and corrupted frames injected
  both ways during a live session: dropped and counted by the board and by the bridge, the
  session exact, the board always answering;
* randomness: the emulator build refuses to start without a boot seed, the board build refuses a
  seed (no TRNG on the MPS2: it never serves).
Real time is not judged here: QEMU runs the guest as fast as the host lets it, its clocks follow
the host's, and a busy host stretches the emulated CPU arbitrarily (firmware/README.md).
"""

from __future__ import annotations

import csv
import os
import random
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "firmware" / "tests"))
import fwbuild  # noqa: E402
import mcubench  # noqa: E402
import test_firmware_bench as fb  # noqa: E402
import test_gateway_bench as gb  # noqa: E402
import test_gateway_hardening as gh  # noqa: E402
import test_gateway_master as gm  # noqa: E402
from test_gateway_bench import gateway_fmu, key_file, wrong_key_file  # noqa: E402,F401  (fixtures)
from test_gateway_master import loop_dir  # noqa: E402,F401  (fixture)

from iwip_fmu.gateway import protocol as P  # noqa: E402
from iwip_fmu.gateway import serial_bridge as SB  # noqa: E402
from iwip_fmu.gateway.client import GatewayClient  # noqa: E402
from iwip_fmu.model.plant import Plant, PlantConfig  # noqa: E402

pytestmark = [pytest.mark.network, pytest.mark.integration]

BOARD_IMAGE = fwbuild.FIRMWARE / "build" / "mps2-board" / "iwip-bench.elf"
_built: set[str] = set()


def make_image(target: str = "mps2") -> None:
    """``make -C firmware mps2``; a missing cross compiler or QEMU fails under CI=true, skips elsewhere."""
    if target in _built:
        return
    missing = [t for t in ("arm-none-eabi-gcc", mcubench.QEMU) if shutil.which(t) is None]
    if missing:
        msg = f"cannot run the mps2 firmware: {', '.join(missing)} not found (scripts/setup.sh installs them)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg)
        pytest.skip(msg)
    fwbuild.make(target)
    _built.add(target)


def rerun_with_board(module, names, namespace: dict) -> None:
    """``test_mcu_<name>`` for every test ``name`` of ``module``, its ``BenchProcess`` the emulated board."""
    import functools

    for name in names:
        fn = getattr(module, name)

        def make(fn=fn):
            @functools.wraps(fn)
            def wrapper(*a, **kw):
                make_image()
                orig = module.BenchProcess
                module.BenchProcess = cls = mcubench.mcu_bench_class()
                try:
                    result = fn(*a, **kw)
                finally:
                    module.BenchProcess = orig
                assert cls.started > 0, f"{fn.__name__} booted no board"
                return result

            wrapper.__name__ = "test_mcu_" + fn.__name__[len("test_") :]
            return wrapper

        namespace[make().__name__] = make()


# Process tests that hold under emulation: they judge answers and counts, not how fast they come.
# Not rerun here: the Linux tests with sub-second step timeouts (a bench that stops answering, the
# hostile UDP relay with its pauses), the dying bench (40 s of waiting for timeouts; the bridge
# adds nothing to it), 10 000-datagram floods (1.5 MB through a UART that QEMU
# feeds one byte per main-loop iteration: minutes), and the 1 500-step random-torque lockstep run,
# which swings theta1 to 1 rad where newlib's sin/cos and glibc's differ in the last bit (README).
rerun_with_board(
    gb,
    [
        "test_wrong_key_actuates_nothing",
        "test_torque_clamp_and_config_refusal",
    ],
    globals(),
)
rerun_with_board(gh, ["test_h1_real_bench_process_survives_every_trigger"], globals())


def test_mcu_fuzz_datagrams_during_a_live_session(key_file):  # noqa: F811
    """The Linux C bench's fuzz (tests/test_firmware_bench.py: garbage, truncated, oversized, wrong
    version and type, unexpected, wrong session, forged tag, wrong-key HELLO, replays), 1 000
    datagrams through the bridge interleaved with a live lockstep session: every one refused under
    the reason R21 predicts, the session exact, no FAULT, the board answering to the end."""
    make_image()
    key = P.load_key(key_file)
    rng = random.Random(26)
    plant = Plant(PlantConfig(), (0.05, 0.0, 0.0, 0.0))

    class Recording(GatewayClient):
        sent: list[bytes] = []

        def _send(self, data):
            self.sent.append(data)
            super()._send(data)

    with mcubench.mcu_bench_class()(key_file) as bench:
        c = Recording("127.0.0.1", bench.port, key, config={"theta1_0": 0.05}, step_timeout=10.0)
        c.connect()
        k = 0
        for k in range(20):
            m = c.step(k * 1e-3, 1e-3, 0.01)
            assert (m.theta1, m.dtheta1, m.theta2, m.dtheta2) == plant.step(0.01, 0.0, 0.0, 1e-3)
        captured = [d for d in c.sent[1:] if P.parse(d).type is P.MsgType.COMMAND]
        cases = fb._fuzz_datagrams(rng, c.session, captured, 100)
        expected: dict[str, int] = {}
        atk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for i, (d, reason) in enumerate(cases):
            atk.sendto(d, ("127.0.0.1", bench.port))
            expected[reason] = expected.get(reason, 0) + 1
            if i % 10 == 9:  # a valid step after every 10: paces the attack to the UART
                k += 1
                m = c.step(k * 1e-3, 1e-3, 0.01)
                y = plant.step(0.01, 0.0, 0.0, 1e-3)
                assert (m.theta1, m.dtheta1, m.theta2, m.dtheta2) == y, k
        atk.close()
        c.close()
        counts = bench.stop()
    print("mcu fuzz: board counts", sorted(counts.items()), "expected", expected)
    for reason, n in expected.items():
        assert counts.get(f"rejected.{reason}", 0) == n, (reason, n, sorted(counts.items()))
    own = counts.get("rejected.duplicate", 0)  # the valid client's late retransmissions, if any
    assert counts["rejected"] == len(cases) + own
    assert counts["accepted.COMMAND"] == k + 1 and counts.get("safety.fault", 0) == 0
    assert counts.get("session.opened") == 1 and counts.get("serial.dropped.bad_crc", 0) == 0


def _max_diff(a: Path, b: Path) -> tuple[float, int]:
    """Largest absolute difference over every numeric cell of two results.csv, and the rows."""
    with a.open() as fa, b.open() as fb_:
        ra, rb = list(csv.reader(fa)), list(csv.reader(fb_))
    assert ra[0] == rb[0] and len(ra) == len(rb)
    worst = 0.0
    for x, y in zip(ra[1:], rb[1:], strict=True):
        for u, v in zip(x, y, strict=True):
            if u != v:
                worst = max(worst, abs(float(u) - float(v)))
    return worst, len(ra) - 1


#: the lockstep run in the suite: the shipped scenario up to here (the first push, 10.5-10.55 s,
#: included); the full 30 s (about 7 minutes on a loaded 2-core host, one UART byte per QEMU
#: main-loop iteration) with --full-length or IWIP_MCU_FULL=1 ... see benchmarks/mcu_lockstep.py
MCU_LOCKSTEP_STOP = 11.0
#: the bound the board's run holds against the plant FMU (newlib's sin/cos vs glibc's, README)
MCU_LOCKSTEP_BOUND = 1e-9


def run_mcu_lockstep(loop_dir, key_file, out: Path, stop_time: float | None = None) -> dict:  # noqa: F811
    """`paper_dostw_gateway` against the emulated board and `paper_dostw` in the plant FMU, both cut at
    ``stop_time`` (None: as shipped); the largest difference, rows, wall time and the board's counts."""
    import dataclasses

    from iwip_fmu.orchestration.master import Master
    from iwip_fmu.orchestration.scenario import load_scenario

    make_image()
    sc = load_scenario("paper_dostw_gateway", fmu_dir=loop_dir)
    plant_sc = load_scenario("paper_dostw", fmu_dir=loop_dir)
    if stop_time is not None:
        sc = dataclasses.replace(sc, stop_time=stop_time)
        plant_sc = dataclasses.replace(plant_sc, stop_time=stop_time)
    Master(gm.SSD, loop_dir).run(plant_sc, out_dir=out / "plant", figure=False)
    t0 = time.monotonic()
    with mcubench.mcu_bench_class()(key_file) as bench:
        # a longer step_timeout than the shipped 1 s: an emulated UART on a loaded host can stall
        # for longer (results do not depend on it in lockstep)
        Master(sc.system, loop_dir).run(
            gm.with_gateway(sc, key_file, bench.port, step_timeout=10.0),
            out_dir=out / "gateway",
            figure=False,
        )
        counts = bench.stop()
    wall = time.monotonic() - t0
    want, got = out / "plant" / "results.csv", out / "gateway" / "results.csv"
    diff, rows = _max_diff(want, got)
    return dict(
        diff=diff,
        rows=rows,
        wall=wall,
        identical=want.read_bytes() == got.read_bytes(),
        counts=counts,
        steps=round(sc.stop_time / sc.step),
    )


def test_mcu_shipped_gateway_scenario_lockstep(loop_dir, key_file, tmp_path):  # noqa: F811
    """`paper_dostw_gateway` (lockstep, through the first push) against the emulated board through the
    serial bridge: every value of results.csv within 1e-9 of the plant-FMU run (byte-identical so far:
    the printed line says), every COMMAND accepted, no fault, no frame lost."""
    r = run_mcu_lockstep(loop_dir, key_file, tmp_path, MCU_LOCKSTEP_STOP)
    print(
        f"mcu lockstep: {r['rows']} rows, byte-identical={r['identical']}, max |difference| vs the "
        f"plant FMU {r['diff']:.3e}, {r['wall']:.1f} s wall"
    )
    c = r["counts"]
    assert c["accepted.COMMAND"] == r["steps"] and c["rejected"] == 0, c
    assert c.get("safety.fault", 0) == 0 and c.get("serial.dropped.bad_crc", 0) == 0, c
    assert r["rows"] == r["steps"] + 1 and r["diff"] <= MCU_LOCKSTEP_BOUND, r


class _Tamper:
    """Bytes written to the board (c2b) with a bad frame put in front of every ``every``-th frame."""

    KINDS = ("truncated", "overlong", "bad_escape", "bad_crc", "noise")

    def __init__(self, every: int = 7, seed: int = 26):
        self.every, self.n, self.rng = every, 0, random.Random(seed)
        self.injected = dict.fromkeys(self.KINDS, 0)

    def bad_frame(self, frame: bytes) -> tuple[str, bytes]:
        kind = self.KINDS[self.n // self.every % len(self.KINDS)]
        body = SB.datagram_frame(("127.0.0.1", 9), self.rng.randbytes(60))
        if kind == "truncated":  # the frame cut by a lost byte run: two bytes, then END
            return kind, body[:3] + bytes((SB.END,))
        if kind == "overlong":
            return kind, bytes((SB.END,)) + bytes([0x41]) * (SB.FRAME_MAX + 10) + bytes((SB.END,))
        if kind == "bad_escape":
            return kind, body[:10] + bytes((SB.ESC, 0x41)) + body[10:]
        if kind == "bad_crc":  # a copy of the real frame with one bit flipped: never parsed
            b = bytearray(frame)
            i = self.rng.randrange(2, len(b) - 6)
            while b[i] in (SB.END, SB.ESC) or b[i] ^ 1 in (SB.END, SB.ESC):
                i += 1
            b[i] ^= 1
            return kind, bytes(b)
        return kind, bytes((SB.END, SB.END))  # line noise between frames: an empty frame, ignored

    def __call__(self, frame: bytes) -> bytes:
        self.n += 1
        if self.n % self.every:
            return frame
        kind, bad = self.bad_frame(frame)
        self.injected[kind] += 1
        return bad + frame


def test_mcu_hostile_serial_link_frames_dropped_and_counted(key_file):  # noqa: F811
    """A live lockstep session while the link corrupts frames both ways: every truncated, overlong,
    badly escaped or corrupted frame is dropped and counted (board: serial.dropped.*, bridge: its
    decoder), never parsed; the session stays bit-exact and the board never stops answering."""
    make_image()
    key = P.load_key(key_file)
    tamper = _Tamper()
    b2c_bad = {"bad_crc": 0, "truncated": 0}
    rest = bytearray()
    seen = [0]

    def b2c(d: bytes) -> bytes:
        """The board's stream, re-framed: every real frame passes intact; before every 13th a cut
        copy (truncated), before every 17th a copy with one bit flipped (bad CRC)."""
        rest.extend(d)
        out = bytearray()
        while SB.END in rest:
            i = rest.index(SB.END)
            body = bytes(rest[:i])
            del rest[: i + 1]
            if not body:
                continue
            seen[0] += 1
            if seen[0] % 13 == 0 and SB.ESC not in body[:3]:
                out += bytes((SB.END,)) + body[:3] + bytes((SB.END,))
                b2c_bad["truncated"] += 1
            if seen[0] % 17 == 0:
                j = next(
                    k
                    for k in range(4, len(body))
                    if body[k - 1] != SB.ESC and SB.ESC not in (body[k], body[k] ^ 4)
                )
                bad = bytearray(body)
                bad[j] ^= 4
                out += bytes((SB.END,)) + bad + bytes((SB.END,))
                b2c_bad["bad_crc"] += 1
            out += bytes((SB.END,)) + body + bytes((SB.END,))
        return bytes(out)

    board = mcubench.Board(key)
    bridge = SB.SerialBridge(board.serial, c2b=tamper, b2c=b2c, log=lambda line: None)
    try:
        bridge.start(30)
        plant = Plant(PlantConfig(), (0.05, 0.0, 0.0, 0.0))
        c = GatewayClient(
            "127.0.0.1", bridge.port, key, config={"theta1_0": 0.05}, step_timeout=10.0, retries=20
        )
        c.connect()
        for k in range(300):
            m = c.step(k * 1e-3, 1e-3, 0.01)
            assert (m.theta1, m.dtheta1, m.theta2, m.dtheta2) == plant.step(0.01, 0.0, 0.0, 1e-3), k
        c.close()
        counts = bridge.board_counts()
        mine = bridge.all_counts()
    finally:
        bridge.stop()
        board.close()
    print("hostile serial: injected", tamper.injected, b2c_bad, "board", counts, "bridge", mine)
    assert sum(tamper.injected.values()) >= 40
    for kind in ("truncated", "overlong", "bad_escape", "bad_crc"):
        assert counts.get(f"serial.dropped.{kind}", 0) == tamper.injected[kind] > 0, kind
    assert counts["accepted.COMMAND"] == 300 and counts.get("safety.fault", 0) == 0
    assert counts.get("serial.rx_overruns", 0) == 0
    # the board->host direction: the bridge's decoder dropped exactly the broken copies
    for kind in ("truncated", "bad_crc"):
        assert mine.get(f"serial.dropped.{kind}", 0) == b2c_bad[kind] > 0, (kind, mine)
    assert mine.get("serial.dropped.bad_escape", 0) == mine.get("serial.dropped.overlong", 0) == 0


def _boot_output(
    image: Path, *args: str, seed: bool = True, timeout: float = 20.0
) -> tuple[int | None, str]:
    """Boot ``image`` without a bridge: QEMU's exit code (None if it still runs) and all it printed,
    plus the board's first answer to an INFO frame on its serial port."""
    board = mcubench.Board(b"k" * 32, *args, image=image, seed=None if seed else b"")
    text = ""
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and board.proc.poll() is None:
            try:
                with socket.create_connection(("127.0.0.1", board.serial_port), 1) as s:
                    s.settimeout(0.5)
                    dec = SB.FrameDecoder()
                    s.sendall(SB.encode_frame(SB.KIND_INFO))
                    end = time.monotonic() + 3
                    while time.monotonic() < end and not text:
                        try:
                            for p in dec.feed(s.recv(4096)):
                                if p[0] == SB.KIND_LOG:
                                    text = p[1:].decode()
                        except TimeoutError:
                            s.sendall(SB.encode_frame(SB.KIND_INFO))
                    break
            except OSError:
                time.sleep(0.1)
        try:
            rc = board.proc.wait(3)
        except subprocess.TimeoutExpired:
            rc = None
    finally:
        board.close()
    return rc, text + "".join(board.output)


def test_mcu_entropy_the_boot_seed_is_the_emulators_only():
    """The emulator build does not start without its boot seed; the board build (no semihosting, no
    TRNG on the MPS2) refuses to serve and says why on every INFO request; with a seed the emulator
    build serves and says where its entropy came from."""
    make_image()
    make_image("mps2-board")
    rc, out = _boot_output(mcubench.IMAGE, seed=False)
    assert rc == 1 and "needs --emulator-seed" in out, out
    rc, out = _boot_output(BOARD_IMAGE)
    assert (
        rc is None and "bench: error: no entropy source" in out and "emulator build only" in out
    ), out
    rc, out = _boot_output(mcubench.IMAGE, "--mode", "lockstep")
    assert rc is None and "bench: ready protocol=IWGP/" in out and "entropy=emulator-seed" in out, (
        out
    )
    rc, out = _boot_output(mcubench.IMAGE, "--latency", "2")
    assert rc == 1 and "--latency: unknown option" in out, out
