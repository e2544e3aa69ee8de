"""``iwip-fmu bench``: the virtual test bench, a UDP server of the core plant speaking IWGP/3.

It runs the same :class:`iwip_fmu.model.plant.Plant` as the ``IWIPPlant`` FMU, so a lockstep
run through the ``HardwareGateway`` FMU equals the plant-FMU run bit for bit. One active
session at a time; a new session is *pending* until its first session datagram (rule R25
of ``docs/gateway-protocol.md``), so a replayed HELLO never ends a live session; a HELLO creates
a pending session only with a fresh COOKIE of this bench (R23a, ``sessions.py``), so a replayed
HELLO creates and evicts nothing.

Modes (chosen by the client's HELLO, ``--mode`` restricts them):

* **lockstep**: one communication step per COMMAND, with the COMMAND's ``h``, ``tau``,
  ``d1``, ``d2``; a COMMAND repeating the seq of the last one answered gets the cached
  REPLY datagram again without stepping (that is what makes the client's retries exact).
* **real-time**: the bench's own clock (``--period``, default 1 ms) steps the plant, each
  tick ``t0 + k*period`` with the command in force and the watchdog as of that tick's time
  (``--watchdog`` ms without a COMMAND, or a command computed from a sample older than that →
  torque 0 and WATCHDOG, R44), even when the bench catches up after a stall; every COMMAND is
  answered at once with the latest sample.

Safety (R45, R50): ``--tau-limit`` clamps the applied torque (CLAMPED); non-finite or
out-of-bound values, a non-finite state and any failure while handling an authenticated
datagram latch FAULT for the session (torque 0, cause in status bits 8-15). The process
never dies from a datagram. Dropped datagrams are counted per reason; on exit
(SIGTERM/SIGINT, ``--exit-after``) the counts are logged as one ``bench: counts {json}``
line on stderr (and ``--stats``).

Fault injection: ``--drop P`` drops each received and each sent datagram with probability
P (seeded by ``--fault-seed``), ``--latency``/``--jitter`` [ms] delay the replies,
``--stop-after T`` stops answering once the bench time reaches T seconds,
``--crash-after T`` exits at once (code 3).

The library API is :class:`BenchConfig`, :class:`Bench` and :func:`serve_bench`; the command line
is ``orchestration/cli/bench.py``.
"""

from __future__ import annotations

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

from ..errors import ParameterError
from ..model.plant import PlantConfig
from . import protocol as P
from .plantcfg import X0_NAMES, plant_from_config
from .sessions import (  # noqa: F401  (ADVISORY_SOURCES: re-exported for tests and tools)
    ADVISORY_SOURCES,
    PENDING_TIMEOUT,
    Handshake,
    Session,
)


@dataclass
class BenchConfig:
    """Everything the bench needs; see ``iwip-fmu bench --help`` for the meaning of each field.

    Times in seconds. :meth:`BenchConfig.validated` checks the operator limits of R45.
    """

    key: bytes = field(repr=False)
    host: str = "127.0.0.1"
    port: int = 0
    modes: tuple[int, ...] = (P.Mode.LOCKSTEP, P.Mode.REALTIME)
    plant: PlantConfig = field(default_factory=PlantConfig)
    x0: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    accept_config: bool = True
    tau_limit: float = 5.0
    max_step: float = 1.0
    watchdog: float = 0.020
    period: float = 1e-3
    session_timeout: float = 60.0
    pending_timeout: float = PENDING_TIMEOUT
    drop: float = 0.0
    latency: float = 0.0
    jitter: float = 0.0
    fault_seed: int = 0
    stop_after: float = math.inf
    crash_after: float = math.inf
    exit_after: float = math.inf

    def validated(self) -> BenchConfig:
        """Return ``self`` after checking every limit; raises :exc:`~iwip_fmu.errors.ParameterError` naming the option."""

        def within(name, v, lo, hi, lo_open=False, unit=" s"):
            ok = (lo < v if lo_open else lo <= v) and v <= hi  # False for NaN
            if not ok:
                raise ParameterError(
                    f"bench option --{name.replace('_', '-')} must be in "
                    f"{'(' if lo_open else '['}{lo:g}, {hi:g}]{unit}, got {v!r}{unit}"
                )

        try:  # numeric IPv4 only, as the C bench: '' or a name never binds an unexpected address
            socket.inet_pton(socket.AF_INET, self.host)
        except (OSError, TypeError):
            raise ParameterError(
                f"bench option --host must be a numeric IPv4 address such as 127.0.0.1, "
                f"got {self.host!r}"
            ) from None
        if (
            isinstance(self.port, bool)
            or int(self.port) != self.port
            or not 0 <= self.port <= 65535
        ):
            raise ParameterError(
                f"bench option --port must be an integer in 0..65535, got {self.port!r}"
            )
        within("tau_limit", self.tau_limit, 0.0, P.TORQUE_BOUND, unit=" N.m")
        within("max_step", self.max_step, 0.0, P.STEP_BOUND, lo_open=True)
        within("watchdog", self.watchdog, 0.0, 10.0, lo_open=True)
        within("period", self.period, 1e-4, 1.0)
        within("session_timeout", self.session_timeout, 0.0, 86400.0, lo_open=True)
        within("pending_timeout", self.pending_timeout, 0.0, PENDING_TIMEOUT, lo_open=True)
        within("drop", self.drop, 0.0, 0.999, unit="")
        within("latency", self.latency, 0.0, 60e3, unit=" ms")
        within("jitter", self.jitter, 0.0, 60e3, unit=" ms")
        for name in ("stop_after", "crash_after", "exit_after"):
            v = getattr(self, name)
            if not v >= 0.0:  # inf = never
                raise ParameterError(
                    f"bench option --{name.replace('_', '-')} must be >= 0, got {v!r}"
                )
        if not self.modes or any(m not in (P.Mode.LOCKSTEP, P.Mode.REALTIME) for m in self.modes):
            raise ParameterError(
                f"bench option 'modes' must be a non-empty subset of (0, 1), got {self.modes!r}"
            )
        if len(self.key) != P.KEY_SIZE:
            raise ParameterError(f"the bench key must be {P.KEY_SIZE} bytes")
        self.plant.validated()
        plant_from_config(dict(zip(X0_NAMES, self.x0)))  # x0 bounds
        return self


class Bench(Handshake):
    """The virtual bench; :meth:`Bench.serve` runs until :meth:`Bench.stop` (or a signal, ``exit_after``).

    :meth:`Bench.handle` processes one datagram with its arrival time (public for tests).
    """

    def __init__(self, cfg: BenchConfig, log=None):
        self.cfg = cfg.validated()
        self.log = log or (lambda msg: print(f"bench: {msg}", file=sys.stderr, flush=True))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((cfg.host, cfg.port))
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self.counters = P.Counters()
        self.active: Session | None = None
        self.pending: Session | None = None
        self._rng = random.Random(cfg.fault_seed)
        self._txq: list[tuple[float, int, bytes, tuple]] = []
        self._txn = 0
        self._stop = False
        self._stopped_answering = False
        self._init_handshake()
        self._v1_logged = -math.inf
        # the physics of the bench's own configuration, used when a HELLO brings none
        self._own = (cfg.plant.validated(), cfg.x0)

    @property
    def session(self) -> Session | None:
        """The active session (None without one)."""
        return self.active

    # ------------------------------------------------------------------ plumbing
    def stop(self, *_):
        """Ask :meth:`Bench.serve` to return (signal-handler compatible)."""
        self._stop = True

    def _send(self, data: bytes, addr, delay: bool = True) -> None:
        c = self.cfg
        if c.drop > 0.0 and self._rng.random() < c.drop:
            self.counters["injected.drop_tx"] += 1
            return
        d = 0.0
        if delay and (c.latency > 0.0 or c.jitter > 0.0):
            d = (
                max(0.0, c.latency + (self._rng.uniform(-c.jitter, c.jitter) if c.jitter else 0.0))
                / 1000.0
            )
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

    def _to_session(self, s: Session, msg) -> bytes | None:
        """``msg`` tagged with ``K_b2c`` and the next tx seq; None once the seqs are used up (R36)."""
        if s.tx_seq + 1 >= P.SEQ_MAX:
            self._sendto(
                P.encode(P.Bye(P.ByeReason.SEQ_EXHAUSTED), s.k_b2c, s.id, P.SEQ_MAX), s.peer
            )
            self._end(s, "sequence numbers used up")
            return None
        s.tx_seq += 1
        return P.encode(msg, s.k_b2c, s.id, s.tx_seq)

    # ------------------------------------------------------------------ receive path
    def handle(self, data: bytes, addr, now: float) -> None:
        """Process one datagram that arrived at ``now`` (``time.perf_counter`` seconds). Never raises."""
        c = self.cfg
        if c.drop > 0.0 and self._rng.random() < c.drop:
            self.counters["injected.drop_rx"] += 1
            return
        if self._stopped_answering:
            self.counters["ignored.stopped"] += 1
            return
        try:
            a = self.active
            if a is not None and a.mode == P.Mode.REALTIME and a.started:
                self._rt_ticks(
                    a, now
                )  # every tick due before this arrival, as of its own time (R42)
            f = P.parse(data)
            if f.type not in P.BENCH_ACCEPTS:
                raise P.Rejected("unexpected", f.type.name)
            if f.type is P.MsgType.HELLO:
                self._hello(f, addr, now)
            else:
                self._in_session(f, addr, now)
        except P.Rejected as r:
            self.counters.reject(r.reason)
            old = data[4] if len(data) > 5 and data[5] == 1 and len(data) == 212 else 0
            if r.reason == "bad_version" and old in (1, 2) and now - self._v1_logged > 10.0:
                self._v1_logged = now  # R3: once per 10 s, whatever the source
                self.log(
                    f"IWGP/{old} HELLO from {addr[0]}:{addr[1]} refused: this bench speaks "
                    f"IWGP/{P.VERSION}"
                )
        except (
            Exception
        ) as e:  # pragma: no cover - last resort; the handlers latch FAULT themselves
            self.counters["safety.exception"] += 1
            self.log(
                f"internal error while handling a datagram from {addr[0]}:{addr[1]}: {type(e).__name__}: {e}"
            )

    def _in_session(self, f: P.Frame, addr, now: float) -> None:
        a, pend = self.active, self.pending
        s = (
            a
            if a is not None and f.session == a.id
            else pend
            if pend is not None and f.session == pend.id
            else None
        )
        if s is None:
            raise P.Rejected("session", f"{f.session:08x}")
        msg = f.verify(s.k_c2b)
        if f.seq == P.SEQ_MAX and f.type is not P.MsgType.BYE:  # R36b
            raise P.Rejected("replayed", f"{f.type.name} with the reserved seq 2^32-1")
        if (
            f.type is P.MsgType.COMMAND
            and s.mode == P.Mode.LOCKSTEP
            and s.cached_reply is not None
            and f.seq == s.cached_seq
            and addr == s.peer
        ):  # R38: a retry of the last COMMAND answered
            if s.retransmits >= P.RETRANSMIT_MAX:
                raise P.Rejected(
                    "duplicate", f"seq={f.seq} retried more than {P.RETRANSMIT_MAX} times"
                )
            s.retransmits += 1
            self.counters["retransmit.REPLY"] += 1
            self._send(s.cached_reply, addr)
            return
        w = s.rx.check(f.seq)
        if w in ("latest", "replayed"):
            own = addr == s.peer and s.rx.highest - f.seq < P.SeqWindow.WIDTH
            raise P.Rejected("duplicate" if own else "replayed", f"seq={f.seq}")
        if w == "out_of_order":
            raise P.Rejected("out_of_order", f"seq={f.seq} highest={s.rx.highest}")
        if addr != s.peer:
            raise P.Rejected("peer", f"{addr}")
        s.rx.accept(f.seq)
        s.last_rx = now
        self.counters.accept(f.type)
        if s is pend:
            self._promote(s)
        try:
            if f.type is P.MsgType.COMMAND:
                if s.mode == P.Mode.LOCKSTEP:
                    self._lockstep(s, f.seq, msg, addr)
                else:
                    self._rt_command(s, f.seq, msg, addr, now)
            elif f.type is P.MsgType.HEARTBEAT:
                d = self._to_session(
                    s, P.Heartbeat(s.bench_time, s.status_word(s.cmd_clamped), f.seq)
                )
                if d is not None:
                    self._send(d, addr)
            else:  # BYE
                d = self._to_session(s, P.Bye(P.ByeReason.NORMAL))
                if d is not None:
                    self._send(d, addr, delay=False)
                    self._end(s, "BYE")
        except Exception as e:  # R50: never die from a datagram; latch FAULT and say so
            self.counters["safety.exception"] += 1
            self.log(
                f"session {s.id:08x}: internal error on {f.type.name} seq={f.seq}: {type(e).__name__}: {e}"
            )
            self._fault(s, P.FaultCause.INTERNAL)
            if f.type is not P.MsgType.BYE and s is self.active:
                y = s.y
                d = self._to_session(
                    s,
                    P.Reply(f.seq, s.status_word(), s.bench_time, y[0], y[2], y[1], y[3], 0.0, 0.0),
                )
                if d is not None:
                    self._send(d, addr)

    def _fault(self, s: Session, cause: int) -> None:
        if not s.status & P.Status.FAULT:
            s.fault_cause = int(cause)
            self.log(
                f"session {s.id:08x}: FAULT ({P.describe_fault(int(cause) << P.FAULT_CAUSE_SHIFT)}); torque 0"
            )
        s.status |= P.Status.FAULT
        self.counters["safety.fault"] += 1

    def _check_command(
        self, cmd: P.Command, s: Session | None = None
    ) -> tuple[float, float, float, bool, int]:
        """R45, R45a: ``(tau, d1, d2, clamped, cause)``; ``cause`` 0 when the command is within bounds.

        ``s``: the real-time session whose samples ``basis`` must name (lockstep: None, no basis).
        """
        basis = cmd.basis if s is not None else 0.0
        if not P.finite(cmd.t, cmd.h, cmd.tau, cmd.d1, cmd.d2, basis):
            return 0.0, 0.0, 0.0, False, P.FaultCause.NONFINITE
        if not 0.0 < cmd.h <= self.cfg.max_step:
            return 0.0, 0.0, 0.0, False, P.FaultCause.STEP
        tau, clamped, lim = cmd.tau, False, self.cfg.tau_limit
        if lim > 0.0 and abs(tau) > lim:
            tau, clamped = math.copysign(lim, tau), True
            self.counters["safety.clamped"] += 1
        b = P.TORQUE_BOUND
        if abs(tau) > b or abs(cmd.d1) > b or abs(cmd.d2) > b:
            return 0.0, 0.0, 0.0, clamped, P.FaultCause.TORQUE
        if s is not None and not 0.0 <= basis <= s.bench_time + 0.5 * self.cfg.period:
            return 0.0, 0.0, 0.0, clamped, P.FaultCause.BASIS
        return tau, cmd.d1, cmd.d2, clamped, 0

    def _lockstep(self, s: Session, seq: int, cmd: P.Command, addr) -> None:
        tau, d1, d2, clamped, cause = self._check_command(cmd)
        if cause:
            self._fault(s, cause)
        if s.status & P.Status.FAULT:
            tau, clamped = 0.0, False
            if not cause:
                self.counters["safety.fault"] += 1
        else:
            y = self._plant_step(s, tau, d1, d2, cmd.h)
            if y is None:  # R50: a non-finite state; the REPLY repeats the last measurement
                tau, clamped = 0.0, False
            else:
                s.y, s.bench_time = y, cmd.t + cmd.h
        y = s.y
        rep = P.Reply(seq, s.status_word(clamped), s.bench_time, y[0], y[2], y[1], y[3], tau, 0.0)
        self._check_faults(s.bench_time)
        if self._stopped_answering:  # the step reaching --stop-after is computed but never answered
            return
        d = self._to_session(s, rep)
        if d is not None:
            s.cached_reply, s.cached_seq, s.retransmits = d, seq, 0
            self._send(d, addr)

    def _plant_step(self, s: Session, tau: float, d1: float, d2: float, h: float) -> tuple | None:
        """One plant step; None after latching FAULT STATE if the state became non-finite (R50).

        The Python core raises on an infinite state (``sin``, ``round``) where C gets NaN: both are
        cause 4 STATE, and the plant is not stepped again in the session.
        """
        try:
            y = s.plant.step(tau, d1, d2, h)
        except (ValueError, OverflowError, ArithmeticError):
            y = None
        if y is None or not P.finite(*y):
            self._fault(s, P.FaultCause.STATE)
            return None
        return tuple(y)

    def _check_faults(self, bench_time: float) -> None:
        c = self.cfg
        if not math.isfinite(bench_time):
            return
        if math.isfinite(c.crash_after) and bench_time >= c.crash_after - 1e-9:
            self.log(f"fault injection: crashing at bench time {bench_time:.6f} s (no exit log)")
            sys.stderr.flush()
            os._exit(3)
        if (
            math.isfinite(c.stop_after)
            and bench_time >= c.stop_after - 1e-9
            and not self._stopped_answering
        ):
            self._stopped_answering = True
            self.log(f"fault injection: stopped answering at bench time {bench_time:.6f} s")

    # ------------------------------------------------------------------ real time
    def _rt_command(self, s: Session, seq: int, cmd: P.Command, addr, now: float) -> None:
        if not s.started:
            s.started, s.t0, s.last_tick_time = True, now, now
        tau, d1, d2, clamped, cause = self._check_command(cmd, s)
        if cause:
            self._fault(s, cause)  # R43: this very REPLY carries FAULT
        if s.status & P.Status.FAULT:
            tau, d1, d2, clamped = 0.0, 0.0, 0.0, False
        else:  # R44: the tick time of the sample the command was computed from
            s.cmd_basis_time = s.t0 + int(cmd.basis / self.cfg.period + 0.5) * self.cfg.period
        s.cmd, s.cmd_clamped, s.cmd_arrival = (tau, d1, d2), clamped, now
        if not s.status & P.Status.FAULT and now - s.cmd_basis_time > self.cfg.watchdog:
            s.status |= P.Status.WATCHDOG  # R44: its sample is already too old: never applied
            tau = 0.0
        y = s.y
        rep = P.Reply(
            seq,
            s.status_word(clamped),
            s.bench_time,
            y[0],
            y[2],
            y[1],
            y[3],
            tau,
            max(0.0, now - s.last_tick_time),
        )
        d = self._to_session(s, rep)
        if d is None:
            return
        s.status &= ~P.Status.WATCHDOG  # latched until reported once in a REPLY (R44)
        self._send(d, addr)

    def _rt_ticks(self, s: Session, now: float) -> None:
        """Run every tick ``t_k = t0 + k*period <= now``, each with the command and watchdog as of ``t_k``."""
        c = self.cfg
        due = int((now - s.t0) / c.period)
        if due - s.ticks > 1:
            self.counters["rt.late_ticks"] += due - s.ticks - 1
        try:
            while s.ticks < due:
                k = s.ticks + 1
                t_k = s.t0 + k * c.period
                if s.status & P.Status.FAULT:
                    tau = d1 = d2 = 0.0
                elif t_k - s.cmd_arrival > c.watchdog or t_k - s.cmd_basis_time > c.watchdog:
                    if not s.in_trip:
                        s.in_trip = True
                        self.counters["safety.watchdog_trips"] += 1
                    s.status |= P.Status.WATCHDOG
                    tau = d1 = d2 = 0.0
                else:
                    s.in_trip = False
                    tau, d1, d2 = s.cmd
                if s.fault_cause != P.FaultCause.STATE:  # a non-finite plant is not stepped again
                    y = self._plant_step(s, tau, d1, d2, c.period)
                    if y is not None:
                        s.y = y
                s.ticks, s.bench_time, s.last_tick_time = k, k * c.period, t_k
                self.counters["rt.ticks"] += 1
        except Exception as e:  # R50
            self.counters["safety.exception"] += 1
            self.log(f"session {s.id:08x}: internal error in a tick: {type(e).__name__}: {e}")
            self._fault(s, P.FaultCause.INTERNAL)
            s.ticks = due
        self._check_faults(s.bench_time)

    # ------------------------------------------------------------------ main loop
    def poll(self, now: float) -> None:
        """Timers: real-time ticks, queued replies, idle and pending expiry (called by :meth:`Bench.serve`)."""
        c = self.cfg
        self._flush_tx(now)
        s = self.active
        if s is not None:
            if s.mode == P.Mode.REALTIME and s.started and not self._stopped_answering:
                self._rt_ticks(s, now)
            if now - s.last_rx > c.session_timeout:
                self._end(s, f"idle for more than {c.session_timeout:g} s", bye=P.ByeReason.IDLE)
        p = self.pending
        if p is not None and now - p.created > c.pending_timeout:
            self._end(p, "not confirmed")

    def serve(self) -> P.Counters:
        """Serve until stopped; sends BYE SHUTDOWN to the active peer and returns the counters."""
        c = self.cfg
        t_start = time.perf_counter()
        while not self._stop:
            now = time.perf_counter()
            s = self.active
            timeout = 0.05
            if (
                s is not None
                and s.mode == P.Mode.REALTIME
                and s.started
                and not self._stopped_answering
            ):
                timeout = min(timeout, max(0.0, s.t0 + (s.ticks + 1) * c.period - now))
            if self._txq:
                timeout = min(timeout, max(0.0, self._txq[0][0] - now))
            try:
                r, _, _ = select.select([self.sock], [], [], timeout)
            except InterruptedError:  # pragma: no cover - PEP 475 retries, kept for safety
                r = []
            if r:
                for _ in range(64):
                    try:
                        data, addr = self.sock.recvfrom(4096)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:  # ICMP errors surfacing on the socket
                        self.counters["recv_errors"] += 1
                        break
                    self.handle(data, addr, time.perf_counter())
            now = time.perf_counter()
            self.poll(now)
            if now - t_start > c.exit_after:
                self.log(f"exit after {c.exit_after:g} s")
                break
        self._flush_tx(math.inf)
        if self.active is not None and not self._stopped_answering:
            self._end(self.active, "bench stopping", bye=P.ByeReason.SHUTDOWN)
        return self.counters

    def close(self) -> None:
        self.sock.close()


def serve_bench(cfg: BenchConfig, *, rt_priority: int = 0, stats: str | None = None) -> dict:
    """Serve ``cfg`` until SIGTERM/SIGINT: print the ``ready`` line, log and return the exit counts.

    ``rt_priority`` > 0 asks for SCHED_FIFO at that priority (Linux, best effort); ``stats``
    also writes the counts as JSON to that file.
    """
    bench = Bench(cfg)
    if rt_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
            bench.log(f"SCHED_FIFO priority {rt_priority}")
        except (OSError, AttributeError, ValueError) as e:
            bench.log(f"--rt-priority {rt_priority} not applied: {e}")
    gc.collect()
    gc.freeze()  # keep the long-lived objects out of the collector's way (shorter GC pauses)
    old = {sig: signal.signal(sig, bench.stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    host, port = bench.address[:2]
    modes = ",".join(P.Mode(m).name.lower() for m in cfg.modes)
    print(
        f"bench: ready host={host} port={port} protocol=IWGP/{P.VERSION} modes={modes} "
        f"key-id={P.key_id(cfg.key)}",
        flush=True,
    )
    try:
        counts = bench.serve()
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        bench.close()
    summary = dict(sorted(counts.items()), accepted=counts.accepted, rejected=counts.rejected)
    bench.log("counts " + json.dumps(summary, sort_keys=True))
    if stats:
        with open(stats, "w") as fh:
            json.dump(summary, fh, indent=1, sort_keys=True)
    return summary
