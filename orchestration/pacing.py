"""Real-time pacing for the master: absolute deadlines from a step counter, lateness statistics.

``Pacer(step, rtf)`` maps communication step ``k`` to the wall-clock deadline
``t0 + k * step / rtf`` (``t0`` taken at :meth:`iwip_fmu.orchestration.pacing.Pacer.start` or at the first :meth:`iwip_fmu.orchestration.pacing.Pacer.wait`).
Deadlines come from the counter, never from "now + step", so sleep overshoot does not
accumulate (as libcosim's real-time timer with a target real-time factor). :meth:`iwip_fmu.orchestration.pacing.Pacer.wait`
sleeps coarsely until ~``spin`` before the deadline and then spins on
``time.perf_counter``; it records the lateness ``now - deadline`` of every step (>= 0 when
the deadline had already passed). A step that starts more than ``tolerance`` after its
deadline is a missed deadline; the pacer never tries to "catch up" faster than real time
beyond running late steps back to back.

Typical use in a master loop::

    pacer = Pacer(h, rtf=1.0)
    for k in range(n):
        pacer.wait(k)          # t_k = k*h reached in wall time
        ... step all FMUs from t_k to t_k+1 ...
    print(pacer.stats())
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass


@dataclass(frozen=True)
class PacingStats:
    """Lateness statistics over the waited steps [s]."""

    steps: int
    mean: float
    p99: float
    max: float
    missed: int
    tolerance: float
    rtf: float

    @property
    def met_fraction(self) -> float:
        """Share of deadlines met (lateness <= tolerance)."""
        return 1.0 - self.missed / self.steps if self.steps else 1.0

    def as_dict(self) -> dict:
        return {
            "steps": self.steps,
            "mean_s": self.mean,
            "p99_s": self.p99,
            "max_s": self.max,
            "missed": self.missed,
            "met_fraction": self.met_fraction,
            "tolerance_s": self.tolerance,
            "rtf": self.rtf,
        }

    def __str__(self) -> str:
        return (
            f"{self.steps} steps at RTF {self.rtf:g}: lateness mean {self.mean * 1e6:.1f} us, "
            f"p99 {self.p99 * 1e6:.1f} us, max {self.max * 1e6:.1f} us; missed {self.missed} "
            f"(> {self.tolerance * 1e6:.0f} us late), {100.0 * self.met_fraction:.2f} % of deadlines met"
        )


class Pacer:
    """Pace a fixed-step loop to wall time.

    Parameters
    ----------
    step : float
        Communication step [s] (simulated time per step).
    rtf : float
        Target real-time factor: simulated seconds per wall-clock second (2.0 = twice as fast).
    spin : float
        Busy-wait for the last ``spin`` seconds before a deadline (default 200 us).
    tolerance : float
        Lateness above which a deadline counts as missed (default: 10 % of the wall step).
    clock, sleep : callables
        ``time.perf_counter`` and ``time.sleep`` by default (injectable for tests).
    """

    def __init__(
        self,
        step: float,
        rtf: float = 1.0,
        spin: float = 200e-6,
        tolerance: float | None = None,
        clock=time.perf_counter,
        sleep=time.sleep,
    ):
        if not (step > 0.0 and math.isfinite(step)):
            raise ValueError(f"step must be finite and > 0, got {step!r}")
        if not (rtf > 0.0 and math.isfinite(rtf)):
            raise ValueError(f"rtf must be finite and > 0, got {rtf!r}")
        self.step, self.rtf, self.spin = float(step), float(rtf), float(spin)
        self.wall_step = self.step / self.rtf
        self.tolerance = 0.1 * self.wall_step if tolerance is None else float(tolerance)
        self._clock, self._sleep = clock, sleep
        self.t0: float | None = None
        self.k0 = 0
        self.lateness: list[float] = []

    def start(self, k0: int = 0) -> None:
        """Anchor step ``k0`` at the current wall time (called implicitly by the first :meth:`Pacer.wait`)."""
        self.t0, self.k0 = self._clock(), k0

    def deadline(self, k: int) -> float:
        """Wall-clock deadline of step ``k``: ``t0 + (k - k0) * step / rtf``."""
        if self.t0 is None:
            self.start(k)
        return self.t0 + (k - self.k0) * self.wall_step

    def wait(self, k: int) -> float:
        """Block until the deadline of step ``k``; returns and records its lateness [s] (>= 0)."""
        d = self.deadline(k)
        clock = self._clock
        now = clock()
        left = d - now
        if left > self.spin:
            self._sleep(left - self.spin)
        while clock() < d:
            pass
        late = max(0.0, clock() - d)
        self.lateness.append(late)
        return late

    # master hook --------------------------------------------------------------
    def __call__(self, k: int, t: float | None = None) -> float:
        """Same as :meth:`Pacer.wait` (so a master can take any ``callable(k, t)`` as its pacing hook)."""
        return self.wait(k)

    def stats(self) -> PacingStats:
        """Mean, 99th percentile and maximum lateness and the number of missed deadlines."""
        lat = sorted(self.lateness)
        n = len(lat)
        if n == 0:
            return PacingStats(0, 0.0, 0.0, 0.0, 0, self.tolerance, self.rtf)
        p99 = lat[min(n - 1, math.ceil(0.99 * n) - 1)]
        missed = sum(1 for x in lat if x > self.tolerance)
        return PacingStats(n, math.fsum(lat) / n, p99, lat[-1], missed, self.tolerance, self.rtf)


def set_realtime_priority(priority: int) -> bool:
    """Best effort: run this process under ``SCHED_FIFO`` at ``priority`` (Linux, needs the privilege).

    Returns True on success, False where not permitted or not supported (nothing changes then).
    Spinning in :meth:`iwip_fmu.orchestration.pacing.Pacer.wait` is bounded by ``spin`` per step, so a FIFO process cannot
    monopolise a core.
    """
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return True
    except (OSError, ValueError):
        return False
