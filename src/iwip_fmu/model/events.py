"""Timed events on a fixed communication grid, shared by the reference simulation and the master.

Times are mapped to step indices once (``k = round(t / h)``), so an event happens at a
step boundary exactly and the master and the reference agree on it bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Pulse:
    """A rectangular input pulse ``magnitude`` on ``target`` over ``[start, start + duration)``.

    Attributes
    ----------
    target : str
        ``"component.variable"``, e.g. ``"plant.d1"``.
    start, duration : float
        [s].
    magnitude : float
        Added to the input while active (unit of the target, N.m for ``d1``/``d2``).
    """

    target: str
    start: float
    duration: float
    magnitude: float

    def steps(self, h: float) -> tuple[int, int]:
        """First and one-past-last step index during which the pulse is active."""
        k0 = round(self.start / h)
        return k0, max(k0 + 1, round((self.start + self.duration) / h))


def pulse_table(pulses: list[Pulse], h: float) -> list[tuple[str, int, int, float]]:
    """Pulses as ``(target, k_start, k_end, magnitude)`` rows for fast per-step lookup."""
    return [(p.target, *p.steps(h), p.magnitude) for p in pulses]


def pulse_value(table: list[tuple[str, int, int, float]], target: str, k: int) -> float:
    """Sum of the pulses on ``target`` active during step ``k`` (``[t_k, t_k+1)``)."""
    return sum(m for t, k0, k1, m in table if t == target and k0 <= k < k1)
