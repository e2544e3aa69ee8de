"""The events of a run on the step grid: pulses and changes (FMPy's ``Input``).

Every pulse edge and change is mapped to a step once (``round(t / h)``, see
:func:`iwip_fmu.model.events.pulse_table`); :meth:`iwip_fmu.orchestration.master.events.EventSchedule.apply` is called at such a
breakpoint ``k`` before step ``k``'s inputs are set. An unconnected input is held in the
signal vector (its value = its base, set by changes, plus the active pulses); a tunable
parameter is set on the FMU and takes effect for step ``k``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from iwip_fmu.model.events import pulse_table, pulse_value

from ..scenario import Scenario

__all__ = ["EventSchedule"]


class EventSchedule:
    """Breakpoints of ``sc`` over ``n`` steps of ``h`` and what happens at each.

    Parameters
    ----------
    sig : ctypes array
        The signal vector; ``col`` maps a qualified name to its index. The bases of the
        event-driven inputs are read from it now (their start values).
    set_parameter : callable
        ``set_parameter(target, value, t)`` for a change of a target not in ``col``.
    """

    def __init__(
        self,
        sc: Scenario,
        h: float,
        n: int,
        sig,
        col: dict[str, int],
        set_parameter: Callable[[str, Any, float], None],
    ):
        self.h, self.sig, self.col, self.set_parameter = h, sig, col, set_parameter
        self.table = pulse_table(list(sc.pulses), h)
        targets = {p.target for p in sc.pulses} | {c.target for c in sc.changes}
        self.base = {name: sig[col[name]] for name in targets if name in col}
        self.actions: dict[int, list] = {}
        for p in self.table:
            self.actions.setdefault(p[1], [])
            self.actions.setdefault(p[2], [])
        for ch in sc.changes:
            self.actions.setdefault(round(ch.time / h), []).append(ch)
        #: Steps (<= n) at which something happens, ascending.
        self.breakpoints = sorted(k for k in self.actions if k <= n)
        self.pulsed = sorted({p.target for p in sc.pulses})
        self.n = n

    def iter(self) -> Iterator[int]:
        """The breakpoints, then ``n + 1`` (never reached)."""
        return iter(self.breakpoints + [self.n + 1])

    def apply(self, k: int) -> None:
        """Apply the changes at step ``k``, then set every pulsed input to base + pulses at ``k``."""
        sig, col, base = self.sig, self.col, self.base
        for ch in self.actions.get(k, ()):
            if ch.target in col:  # unconnected input: value held in the signal vector
                base[ch.target] = float(ch.value)
                sig[col[ch.target]] = float(ch.value)
            else:  # tunable parameter: set now, takes effect for step k
                self.set_parameter(ch.target, ch.value, k * self.h)
        for tgt in self.pulsed:
            sig[col[tgt]] = base[tgt] + pulse_value(self.table, tgt, k)
