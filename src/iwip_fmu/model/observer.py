"""Disturbance observer, eqs. (29)-(33) of the paper.

``d_hat' = -L1 d_hat + L1 (M qdd + H - tau)`` with ``L1 = diag(phi, phi)`` (31); the
accelerations come from differencing the measured velocities over one sample, as in the
paper, and the first-order filter is discretised exactly (zero-order hold), so for a
constant disturbance the estimation error decays as ``exp(-phi t)`` (33) at the samples.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .params import DEFAULT, IWIPParams, ParameterError, check_positive


def disturbance_measurement(theta1: float, ddtheta1: float, ddtheta2: float, tau: float, p: IWIPParams) -> tuple[float, float]:
    """Right-hand side of (30): ``d = M(q) qdd + H(q, qd) - [0, tau]`` for the IWIP.

    ``M = [[I + i2, i2], [i2, i2]]`` and ``H = [-m0 g sin(theta1), 0]`` from (12).
    """
    d1 = (p.I + p.i2) * ddtheta1 + p.i2 * ddtheta2 - p.m0 * p.g * math.sin(theta1)
    d2 = p.i2 * (ddtheta1 + ddtheta2) - tau
    return d1, d2


@dataclass(frozen=True)
class ObserverConfig:
    """Observer configuration.

    Attributes
    ----------
    phi : float
        Observer gain, ``L1 = diag(phi, phi)`` [1/s].
    params : IWIPParams
        The observer's own copy of the model.
    tau_lag : int
        0: the ``tau`` input is the torque that acted over the last measurement interval
        (Gauss-Seidel order plant -> observer -> controller); 1: it is one sample newer
        (Jacobi coupling), so the previous sample's input is used.
    """

    phi: float = 5.0
    params: IWIPParams = field(default_factory=lambda: DEFAULT)
    tau_lag: int = 0

    def validated(self) -> "ObserverConfig":
        """Return ``self`` after checking; raises :class:`ParameterError` naming the parameter."""
        self.params.validated()
        check_positive("phi", self.phi)
        if self.tau_lag not in (0, 1):
            raise ParameterError(f"parameter 'tau_lag' must be 0 or 1, got {self.tau_lag!r}")
        return self


class DisturbanceObserver:
    """Sampled disturbance observer (31).

    Parameters
    ----------
    cfg : ObserverConfig
        Configuration (validated here).
    """

    def __init__(self, cfg: ObserverConfig = ObserverConfig()):
        self.cfg = cfg.validated()
        self.d1_hat = self.d2_hat = 0.0
        self._prev: tuple[float, float] | None = None
        self._tau_prev = 0.0

    def reset(self, dtheta1: float, dtheta2: float, tau: float = 0.0) -> None:
        """Start from ``d_hat = 0`` with the given velocities as the previous sample."""
        self.d1_hat = self.d2_hat = 0.0
        self._prev = (dtheta1, dtheta2)
        self._tau_prev = tau

    def step(self, theta1: float, dtheta1: float, dtheta2: float, tau: float, h: float) -> tuple[float, float]:
        """Take one sample and return ``(d1_hat, d2_hat)`` [N.m].

        ``a = (dtheta - dtheta_prev) / h``; ``d_meas`` from (30);
        ``d_hat += (1 - exp(-phi h)) (d_meas - d_hat)``.
        """
        c = self.cfg
        if self._prev is None:
            self._prev = (dtheta1, dtheta2)
        a1 = (dtheta1 - self._prev[0]) / h
        a2 = (dtheta2 - self._prev[1]) / h
        self._prev = (dtheta1, dtheta2)
        tau_used = tau if c.tau_lag == 0 else self._tau_prev
        self._tau_prev = tau
        m1, m2 = disturbance_measurement(theta1, a1, a2, tau_used, c.params)
        gain = -math.expm1(-c.phi * h)
        self.d1_hat += gain * (m1 - self.d1_hat)
        self.d2_hat += gain * (m2 - self.d2_hat)
        return self.d1_hat, self.d2_hat
