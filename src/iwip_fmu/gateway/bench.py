"""``iwip-fmu bench``: the virtual test bench, a UDP server of the core plant speaking IWGP/1.

It runs the same :class:`iwip_fmu.plant.Plant` as the ``IWIPPlant`` FMU, so a lockstep run
through the ``HardwareGateway`` FMU equals the plant-FMU run bit for bit. One session at a
time (a new authenticated HELLO with a fresh nonce takes the bench over; the old session's
torque drops to 0).

Modes (chosen by the client's HELLO, ``--mode`` restricts them):

* **lockstep**: one communication step per COMMAND, with the COMMAND's ``h``, ``tau``,
  ``d1``, ``d2``; a COMMAND repeating the latest sequence number gets the cached REPLY
  datagram again without stepping (that is what makes the client's retries exact).
* **real-time**: the bench's own clock (``--period``, default 1 ms) steps the plant with
  the latest command; every COMMAND is answered at once with the latest sample and its
  age; no valid COMMAND for ``--watchdog`` ms → torque 0 and the WATCHDOG flag.

Safety: ``--tau-limit`` clamps the applied torque (CLAMPED flag); a non-finite command or
state → torque 0 and the FAULT flag. Unauthenticated, malformed, replayed or out-of-order
datagrams are dropped and counted per reason; on exit (SIGTERM/SIGINT, ``--exit-after``)
the counts are logged as one ``bench: counts {json}`` line on stderr (and ``--stats``).

Fault injection: ``--drop P`` drops each received and each sent datagram with probability
P (seeded by ``--fault-seed``), ``--latency``/``--jitter`` [ms] delay the replies,
``--stop-after T`` stops answering once the bench time reaches T seconds.
"""
from __future__ import annotations

import argparse
import gc
import heapq
import json
import math
import os
import random
import select
import signal
import socket
import sys
import time
from dataclasses import dataclass, field

from ..errors import IwipError, ParameterError
from ..model.params import PARAM_INFO
from ..model.plant import Plant, PlantConfig
from . import protocol as P
from .plantcfg import PLANT_OPTIONS, X0_NAMES, plant_from_config

@dataclass
class BenchConfig:
    """Everything the bench needs; see ``iwip-fmu bench --help`` for the meaning of each field."""

    key: bytes
    host: str = "127.0.0.1"
    port: int = 0
    modes: tuple[int, ...] = (P.Mode.LOCKSTEP, P.Mode.REALTIME)
    plant: PlantConfig = field(default_factory=PlantConfig)
    x0: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    accept_config: bool = True
    tau_limit: float = 5.0
    watchdog: float = 0.020
    period: float = 1e-3
    session_timeout: float = 60.0
    drop: float = 0.0
    latency: float = 0.0
    jitter: float = 0.0
    fault_seed: int = 0
    stop_after: float = math.inf
    crash_after: float = math.inf
    exit_after: float = math.inf


@dataclass
class Session:
    id: int
    key: bytes
    peer: tuple
    mode: int
    client_nonce: bytes
    plant: Plant
    ack: bytes  #: the HELLO_ACK datagram, re-sent for a repeated HELLO
    rx: P.SeqWindow = field(default_factory=P.SeqWindow)
    tx_seq: int = 0
    last_rx: float = 0.0
    cached_reply: bytes | None = None
    bench_time: float = 0.0
    # real-time state
    started: bool = False
    t0: float = 0.0
    ticks: int = 0
    cmd: tuple[float, float, float] = (0.0, 0.0, 0.0)
    last_cmd: float = 0.0
    sample_wall: float = 0.0
    status: int = 0
    watchdog_tripped: bool = False


class Bench:
    """The virtual bench; :meth:`serve` runs until :meth:`stop` (or a signal, ``exit_after``)."""

    def __init__(self, cfg: BenchConfig, log=None):
        self.cfg = cfg
        self.log = log or (lambda msg: print(f"bench: {msg}", file=sys.stderr, flush=True))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((cfg.host, cfg.port))
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self.counters = P.Counters()
        self.session: Session | None = None
        self._seen_nonces: dict[bytes, None] = {}
        self._rng = random.Random(cfg.fault_seed)
        self._txq: list[tuple[float, int, bytes, tuple]] = []
        self._txn = 0
        self._stop = False
        self._stopped_answering = False
        self._last_auth_advisory = 0.0
        # the physics of the bench's own configuration, used when a HELLO brings none
        self._own = (cfg.plant.validated(), cfg.x0)

    # ------------------------------------------------------------------ plumbing
    def stop(self, *_):
        """Ask :meth:`serve` to return (signal-handler compatible)."""
        self._stop = True

    def _send(self, data: bytes, addr, delay: bool = True) -> None:
        c = self.cfg
        if c.drop > 0.0 and self._rng.random() < c.drop:
            self.counters["injected.drop_tx"] += 1
            return
        d = 0.0
        if delay and (c.latency > 0.0 or c.jitter > 0.0):
            d = max(0.0, c.latency + (self._rng.uniform(-c.jitter, c.jitter) if c.jitter else 0.0)) / 1000.0
        if d > 0.0:
            self._txn += 1
            heapq.heappush(self._txq, (time.perf_counter() + d, self._txn, data, addr))
        else:
            self._sendto(data, addr)

    def _sendto(self, data: bytes, addr) -> None:
        try:
            self.sock.sendto(data, addr)
            self.counters["sent"] += 1
        except OSError:
            self.counters["send_errors"] += 1

    def _flush_tx(self, now: float) -> None:
        while self._txq and self._txq[0][0] <= now:
            _, _, data, addr = heapq.heappop(self._txq)
            self._sendto(data, addr)

    def _to_session(self, s: Session, msg) -> bytes:
        s.tx_seq += 1
        return P.encode(msg, s.key, s.id, s.tx_seq)

    def _end_session(self, why: str) -> None:
        s = self.session
        if s is not None:
            self.log(f"session {s.id:08x} ended ({why}); bench time {s.bench_time:.6f} s")
            self.session = None

    # ------------------------------------------------------------------ receive path
    def handle(self, data: bytes, addr, now: float) -> None:
        """Process one received datagram (public for tests)."""
        c = self.cfg
        if c.drop > 0.0 and self._rng.random() < c.drop:
            self.counters["injected.drop_rx"] += 1
            return
        if self._stopped_answering:
            self.counters["ignored.stopped"] += 1
            return
        try:
            f = P.parse(data)
            if f.type is P.MsgType.HELLO:
                self._hello(f, addr, now)
            elif f.type in (P.MsgType.COMMAND, P.MsgType.HEARTBEAT, P.MsgType.BYE):
                self._in_session(f, addr, now)
            else:
                raise P.Rejected("unexpected", f.type.name)
        except P.Rejected as r:
            self.counters.reject(r.reason)

    def _hello(self, f: P.Frame, addr, now: float) -> None:
        c = self.cfg
        try:
            msg = f.verify(c.key)
        except P.Rejected:
            # unauthenticated advisory so that a client with the wrong key fails fast and clearly;
            # rate-limited (10/s), same size as the request: no amplification
            if now - self._last_auth_advisory > 0.1:
                self._last_auth_advisory = now
                self._sendto(P.encode(P.Error(P.ErrorCode.AUTH, f.seq, "HELLO tag does not verify: wrong key"),
                                      None, 0, 0), addr)
            raise
        s = self.session
        if msg.nonce in self._seen_nonces:
            if s is not None and msg.nonce == s.client_nonce and addr == s.peer:
                self.counters["retransmit.HELLO_ACK"] += 1
                self._send(s.ack, addr)
                return
            raise P.Rejected("replayed", "HELLO nonce already used")
        self._seen_nonces[msg.nonce] = None
        if len(self._seen_nonces) > 4096:
            self._seen_nonces.pop(next(iter(self._seen_nonces)))
        self.counters.accept(f.type)

        def refuse(code, text):
            self._send(P.encode(P.Error(code, f.seq, text), c.key, 0, 0), addr)
            self.log(f"HELLO from {addr[0]}:{addr[1]} refused: {text}")

        if msg.mode not in c.modes:
            return refuse(P.ErrorCode.MODE, f"mode {msg.mode} not offered (bench offers {list(c.modes)})")
        applied = False
        pc, x0 = self._own
        if msg.config is not None and c.accept_config:
            try:
                pc, x0 = plant_from_config(msg.config)
                applied = True
            except (ParameterError, ValueError, OverflowError) as e:
                return refuse(P.ErrorCode.CONFIG, str(e))
        if s is not None:
            self._end_session("taken over by a new HELLO")
        sid = 0
        while sid == 0:
            sid = int.from_bytes(P.new_nonce()[:4], "little")
        bnonce = P.new_nonce()
        plant = Plant(pc, x0)
        y0 = plant.measurement()
        ack = P.encode(P.HelloAck(msg.nonce, bnonce, msg.mode, applied, c.period, c.tau_limit, c.watchdog, y0),
                       c.key, sid, 0)
        self.session = Session(sid, P.session_key(c.key, msg.nonce, bnonce, sid), addr, msg.mode, msg.nonce,
                               plant, ack, last_rx=now)
        self.log(f"session {sid:08x} opened by {addr[0]}:{addr[1]}: mode={P.Mode(msg.mode).name.lower()} "
                 f"config={'from HELLO' if applied else 'bench'}")
        self._send(ack, addr)

    def _in_session(self, f: P.Frame, addr, now: float) -> None:
        s = self.session
        if s is None or f.session != s.id:
            raise P.Rejected("session", f"{f.session:08x}")
        msg = f.verify(s.key)
        w = s.rx.check(f.seq)
        if w == "latest" and addr == s.peer and f.type is P.MsgType.COMMAND \
                and s.mode == P.Mode.LOCKSTEP and s.cached_reply is not None:
            self.counters["retransmit.REPLY"] += 1
            s.last_rx = now
            self._send(s.cached_reply, addr)
            return
        if w in ("latest", "replayed"):
            raise P.Rejected("duplicate" if addr == s.peer else "replayed", f"seq={f.seq}")
        if w == "out_of_order":
            raise P.Rejected("out_of_order", f"seq={f.seq} highest={s.rx.highest}")
        if addr != s.peer:
            raise P.Rejected("peer", f"{addr}")
        if f.type is P.MsgType.COMMAND and s.mode == P.Mode.LOCKSTEP and f.seq != s.rx.highest + 1:
            raise P.Rejected("out_of_order", f"lockstep gap: seq={f.seq} highest={s.rx.highest}")
        s.rx.accept(f.seq)
        s.last_rx = now
        self.counters.accept(f.type)
        if f.type is P.MsgType.COMMAND:
            if s.mode == P.Mode.LOCKSTEP:
                self._lockstep(s, f.seq, msg, addr)
            else:
                self._rt_command(s, f.seq, msg, addr, now)
        elif f.type is P.MsgType.HEARTBEAT:
            self._send(self._to_session(s, P.Heartbeat(s.bench_time, s.status, f.seq)), addr)
        else:  # BYE
            self._send(self._to_session(s, P.Bye(0)), addr, delay=False)
            self._end_session("BYE")

    def _safe_torque(self, tau: float, d1: float, d2: float) -> tuple[float, float, float, int]:
        """Bench-side safety: non-finite → 0 and FAULT; |tau| > limit → clamp and CLAMPED."""
        status = 0
        if not (math.isfinite(tau) and math.isfinite(d1) and math.isfinite(d2)):
            return 0.0, 0.0, 0.0, P.Status.FAULT
        lim = self.cfg.tau_limit
        if lim > 0.0 and abs(tau) > lim:
            tau = math.copysign(lim, tau)
            status |= P.Status.CLAMPED
            self.counters["safety.clamped"] += 1
        return tau, d1, d2, status

    def _lockstep(self, s: Session, seq: int, cmd: P.Command, addr) -> None:
        tau, d1, d2, status = self._safe_torque(cmd.tau, cmd.d1, cmd.d2)
        if not (math.isfinite(cmd.h) and cmd.h > 0.0):
            status |= P.Status.FAULT
        if status & P.Status.FAULT or s.status & P.Status.FAULT:
            tau = 0.0
            s.status |= P.Status.FAULT
            self.counters["safety.fault"] += 1
            y = s.plant.measurement()
        else:
            y = s.plant.step(tau, d1, d2, cmd.h)
            s.bench_time = cmd.t + cmd.h
            if not all(map(math.isfinite, y)):
                s.status |= P.Status.FAULT
        rep = P.Reply(seq, status | s.status, s.bench_time, y[0], y[2], y[1], y[3], tau, 0.0)
        self._check_faults(s.bench_time)
        if self._stopped_answering:  # the step reaching --stop-after is computed but never answered
            return
        s.cached_reply = self._to_session(s, rep)
        self._send(s.cached_reply, addr)

    def _check_faults(self, bench_time: float) -> None:
        if bench_time >= self.cfg.crash_after - 1e-9:
            self.log(f"fault injection: crashing at bench time {bench_time:.6f} s (no exit log)")
            sys.stderr.flush()
            os._exit(3)
        if bench_time >= self.cfg.stop_after - 1e-9:
            self._stop_answering()

    def _stop_answering(self) -> None:
        if not self._stopped_answering:
            self._stopped_answering = True
            self.log(f"fault injection: stopped answering at bench time "
                     f"{self.session.bench_time if self.session else 0.0:.6f} s")

    # ------------------------------------------------------------------ real time
    def _rt_command(self, s: Session, seq: int, cmd: P.Command, addr, now: float) -> None:
        if not s.started:
            s.started, s.t0, s.sample_wall = True, now, now
        s.cmd = (cmd.tau, cmd.d1, cmd.d2)
        s.last_cmd = now
        y = s.plant.measurement()
        tau = self._safe_torque(*s.cmd)[0]
        # the WATCHDOG bit is latched until it has been reported once
        rep = P.Reply(seq, s.status, s.bench_time, y[0], y[2], y[1], y[3], tau, max(0.0, now - s.sample_wall))
        if s.watchdog_tripped:
            s.watchdog_tripped = False
            s.status &= ~P.Status.WATCHDOG
        self._send(self._to_session(s, rep), addr)

    def _rt_ticks(self, s: Session, now: float) -> None:
        """Advance the real-time plant to wall time, one ``period`` per tick (catching up if late)."""
        c = self.cfg
        due = int((now - s.t0) / c.period)
        if due - s.ticks > 1:
            self.counters["rt.late_ticks"] += due - s.ticks - 1
        while s.ticks < due:
            if now - s.last_cmd > c.watchdog:
                if not s.watchdog_tripped:
                    s.watchdog_tripped = True
                    self.counters["safety.watchdog_trips"] += 1
                s.status |= P.Status.WATCHDOG
                tau = d1 = d2 = 0.0
                flags = 0
            else:
                tau, d1, d2, flags = self._safe_torque(*s.cmd)
            s.status = (s.status & ~P.Status.CLAMPED) | (flags & P.Status.CLAMPED)
            if flags & P.Status.FAULT:
                s.status |= P.Status.FAULT
            if s.status & P.Status.FAULT:
                tau = d1 = d2 = 0.0
            y = s.plant.step(tau, d1, d2, c.period)
            if not all(map(math.isfinite, y)):
                s.status |= P.Status.FAULT
            s.ticks += 1
            s.bench_time = s.ticks * c.period
            self.counters["rt.ticks"] += 1
        s.sample_wall = now
        self._check_faults(s.bench_time)

    # ------------------------------------------------------------------ main loop
    def serve(self) -> P.Counters:
        """Serve until stopped; returns the counters."""
        c = self.cfg
        t_start = time.perf_counter()
        buf = 4096
        while not self._stop:
            now = time.perf_counter()
            s = self.session
            rt = s is not None and s.mode == P.Mode.REALTIME and s.started and not self._stopped_answering
            timeout = 0.05
            if rt:
                timeout = min(timeout, max(0.0, s.t0 + (s.ticks + 1) * c.period - now))
            if self._txq:
                timeout = min(timeout, max(0.0, self._txq[0][0] - now))
            try:
                r, _, _ = select.select([self.sock], [], [], timeout)
            except InterruptedError:  # pragma: no cover - PEP 475 retries, kept for safety
                r = []
            if r:
                for _ in range(256):
                    try:
                        data, addr = self.sock.recvfrom(buf)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:  # ICMP errors surfacing on the socket
                        self.counters["recv_errors"] += 1
                        break
                    self.handle(data, addr, time.perf_counter())
            now = time.perf_counter()
            self._flush_tx(now)
            s = self.session
            if s is not None:
                if s.mode == P.Mode.REALTIME and s.started and not self._stopped_answering:
                    self._rt_ticks(s, now)
                if now - s.last_rx > c.session_timeout:
                    self._end_session(f"idle for more than {c.session_timeout:g} s")
            if now - t_start > c.exit_after:
                self.log(f"exit after {c.exit_after:g} s")
                break
        self._flush_tx(math.inf)
        return self.counters

    def close(self) -> None:
        self.sock.close()


# ---------------------------------------------------------------------- CLI

def add_bench_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``iwip-fmu bench``."""
    p.add_argument("--key-file", required=True, help="shared key file (hex or raw, >= 16 bytes); never logged")
    p.add_argument("--gen-key", action="store_true", help="write a new random key to --key-file (mode 0600) first")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=47800, help="UDP port (0 = any free one; see the 'ready' line)")
    p.add_argument("--mode", choices=("any", "lockstep", "realtime"), default="any",
                   help="modes the bench offers (the client's HELLO chooses)")
    p.add_argument("--ignore-config", action="store_true",
                   help="ignore the plant configuration in HELLO and use the flags below (as a real bench must)")
    g = p.add_argument_group("plant (defaults: core defaults, Table I)")
    for name, (unit, desc) in PARAM_INFO.items():
        g.add_argument(f"--{name}", dest=f"p_{name}", type=float, default=None, help=f"{desc} [{unit}]")
    for name in X0_NAMES:
        g.add_argument(f"--{name.replace('_', '-')}", dest=name, type=float, default=0.0, help="initial state")
    for name, t in PLANT_OPTIONS.items():
        g.add_argument(f"--{name.replace('_', '-')}", dest=name, type=t, default=getattr(PlantConfig(), name))
    g = p.add_argument_group("safety and timing")
    g.add_argument("--tau-limit", type=float, default=5.0, help="bench torque clamp [N.m], 0 = none (default 5)")
    g.add_argument("--watchdog", type=float, default=20.0, help="real time: no command for this long → torque 0 [ms]")
    g.add_argument("--period", type=float, default=1.0, help="real-time clock period [ms] (default 1 = 1 kHz)")
    g.add_argument("--session-timeout", type=float, default=60.0, help="idle session expiry [s]")
    g = p.add_argument_group("fault injection")
    g.add_argument("--drop", type=float, default=0.0, help="probability of dropping each datagram, both ways")
    g.add_argument("--latency", type=float, default=0.0, help="added reply latency [ms]")
    g.add_argument("--jitter", type=float, default=0.0, help="uniform reply jitter +- [ms]")
    g.add_argument("--fault-seed", type=int, default=0, help="seed of drops and jitter")
    g.add_argument("--stop-after", type=float, default=math.inf, help="stop answering at this bench time [s]")
    g.add_argument("--crash-after", type=float, default=math.inf,
                   help="exit at once, without answering or logging counts, at this bench time [s] (a dying bench)")
    g.add_argument("--exit-after", type=float, default=math.inf, help="exit after this wall time [s]")
    p.add_argument("--rt-priority", type=int, default=0,
                   help="run the bench under SCHED_FIFO at this priority (Linux, best effort; 0 = off)")
    p.add_argument("--stats", default=None, help="also write the exit counts as JSON to this file")


def bench_config_from_args(args: argparse.Namespace) -> BenchConfig:
    """Translate parsed arguments into a :class:`BenchConfig` (reads the key file)."""
    if args.gen_key:
        P.write_key(args.key_file)
    key = P.load_key(args.key_file)
    own = {k: getattr(args, f"p_{k}") for k in PARAM_INFO if getattr(args, f"p_{k}") is not None}
    own.update({k: getattr(args, k) for k in PLANT_OPTIONS})
    own.update({k: getattr(args, k) for k in X0_NAMES})
    pc, x0 = plant_from_config(own)
    if not 0.0 <= args.drop < 1.0:
        raise ParameterError(f"--drop must be in [0, 1), got {args.drop!r}")
    for name in ("latency", "jitter", "tau_limit"):
        if not (getattr(args, name) >= 0.0):
            raise ParameterError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)!r}")
    for name in ("watchdog", "period"):
        if not (getattr(args, name) > 0.0):
            raise ParameterError(f"--{name} must be > 0, got {getattr(args, name)!r}")
    modes = {"any": (P.Mode.LOCKSTEP, P.Mode.REALTIME), "lockstep": (P.Mode.LOCKSTEP,),
             "realtime": (P.Mode.REALTIME,)}[args.mode]
    return BenchConfig(key=key, host=args.host, port=args.port, modes=modes, plant=pc, x0=x0,
                       accept_config=not args.ignore_config, tau_limit=args.tau_limit,
                       watchdog=args.watchdog / 1000.0, period=args.period / 1000.0,
                       session_timeout=args.session_timeout, drop=args.drop, latency=args.latency,
                       jitter=args.jitter, fault_seed=args.fault_seed, stop_after=args.stop_after, crash_after=args.crash_after,
                       exit_after=args.exit_after)


def run_bench(args: argparse.Namespace) -> int:
    """Run the bench until SIGTERM/SIGINT; log the counts; exit code 0."""
    cfg = bench_config_from_args(args)
    bench = Bench(cfg)
    if args.rt_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
            bench.log(f"SCHED_FIFO priority {args.rt_priority}")
        except (OSError, AttributeError, ValueError) as e:
            bench.log(f"--rt-priority {args.rt_priority} not applied: {e}")
    gc.collect()
    gc.freeze()  # keep the long-lived objects out of the collector's way (shorter GC pauses)
    old = {sig: signal.signal(sig, bench.stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    host, port = bench.address[:2]
    modes = ",".join(P.Mode(m).name.lower() for m in cfg.modes)
    print(f"bench: ready host={host} port={port} protocol=IWGP/{P.VERSION} modes={modes} "
          f"key-id={P.key_id(cfg.key)}", flush=True)
    try:
        counts = bench.serve()
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        bench.close()
    summary = dict(sorted(counts.items()), accepted=counts.accepted, rejected=counts.rejected)
    bench.log("counts " + json.dumps(summary, sort_keys=True))
    if args.stats:
        with open(args.stats, "w") as fh:
            json.dump(summary, fh, indent=1, sort_keys=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m iwip_fmu.gateway.bench``: same as ``iwip-fmu bench``."""
    p = argparse.ArgumentParser(prog="iwip-fmu bench", description=__doc__.splitlines()[0])
    add_bench_arguments(p)
    args = p.parse_args(argv)
    try:
        return run_bench(args)
    except (IwipError, OSError) as e:
        print(f"iwip-fmu bench: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
