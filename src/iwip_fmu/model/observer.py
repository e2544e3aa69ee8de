"""Disturbance observer, eqs. (29)-(33) of the paper.

``d_hat' = -L1 d_hat + L1 (M qdd + H - tau)`` with ``L1 = diag(phi, phi)`` (31); the
accelerations come from differencing the measured velocities over one sample, as in the
paper, and the first-order filter is discretised exactly (zero-order hold), so for a
constant disturbance the estimation error decays as ``exp(-phi t)`` (33) at the samples.

The update is the pure function :func:`observer_update` (state in, state out);
:class:`DisturbanceObserver` only holds the :class:`ObserverState` between samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

from .params import DEFAULT, GAIN_MIN, IWIPParams, ParameterError, check_at_least


def disturbance_measurement(
    theta1: float, ddtheta1: float, ddtheta2: float, tau: float, p: IWIPParams
) -> tuple[float, float]:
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

    def validated(self) -> ObserverConfig:
        """Return ``self`` after checking; raises :exc:`~iwip_fmu.errors.ParameterError` naming the parameter."""
        self.params.validated()
        check_at_least("phi", self.phi, GAIN_MIN)
        if self.tau_lag not in (0, 1):
            raise ParameterError(f"parameter 'tau_lag' must be 0 or 1, got {self.tau_lag!r}")
        return self


#: The observer's state between samples, a plain tuple (cheap to make at every sample):
#: ``(d1_hat, d2_hat, prev_dtheta1, prev_dtheta2, tau_prev)`` -- the estimates [N.m], the
#: previous sample's velocities [rad/s] and ``tau`` input [N.m] (used when ``tau_lag = 1``).
#: ``None`` before the first sample: the first sample then differences to itself.
ObserverState = Optional[tuple[float, float, float, float, float]]  # noqa: UP045


def observer_update(
    state: ObserverState, y: tuple[float, float, float], tau: float, cfg: ObserverConfig, h: float
) -> tuple[tuple[float, float, float, float, float], tuple[float, float]]:
    """One sample of the observer (29)-(31) as a pure function: ``(state_next, (d1_hat, d2_hat))``.

    ``a = (dtheta - dtheta_prev) / h``; ``d_meas`` from (30) with the ``tau`` that acted
    over the interval (``cfg.tau_lag``); ``d_hat += (1 - exp(-phi h)) (d_meas - d_hat)``.

    Parameters
    ----------
    state : ObserverState
        The state before the sample (:data:`ObserverState`; None: no sample yet).
    y : (theta1, dtheta1, dtheta2)
        The measurement [rad, rad/s, rad/s].
    tau : float
        The ``tau`` input at this sample [N.m].
    cfg : ObserverConfig
        Gain, model and input lag (not validated here: see :meth:`ObserverConfig.validated`).
    h : float
        The sample time [s]: the differencing interval and the filter's step.
    """
    theta1, dtheta1, dtheta2 = y
    if state is None:
        d1_hat = d2_hat = tau_prev = 0.0
        p1, p2 = dtheta1, dtheta2
    else:
        d1_hat, d2_hat, p1, p2, tau_prev = state
    a1 = (dtheta1 - p1) / h
    a2 = (dtheta2 - p2) / h
    tau_used = tau if cfg.tau_lag == 0 else tau_prev
    m1, m2 = disturbance_measurement(theta1, a1, a2, tau_used, cfg.params)
    gain = -math.expm1(-cfg.phi * h)
    d1_hat += gain * (m1 - d1_hat)
    d2_hat += gain * (m2 - d2_hat)
    return (d1_hat, d2_hat, dtheta1, dtheta2, tau), (d1_hat, d2_hat)


class DisturbanceObserver:
    """Sampled disturbance observer (31): holds the :data:`ObserverState` of :func:`observer_update`.

    Parameters
    ----------
    cfg : ObserverConfig
        Configuration (validated here).
    """

    def __init__(self, cfg: ObserverConfig = ObserverConfig()):
        self.cfg = cfg.validated()
        self.state: ObserverState = None

    @property
    def d1_hat(self) -> float:
        """The current estimate of the disturbance on the body [N.m]."""
        return 0.0 if self.state is None else self.state[0]

    @property
    def d2_hat(self) -> float:
        """The current estimate of the disturbance on the wheel [N.m]."""
        return 0.0 if self.state is None else self.state[1]

    def reset(self, dtheta1: float, dtheta2: float, tau: float = 0.0) -> None:
        """Start from ``d_hat = 0`` with the given velocities as the previous sample."""
        self.state = (0.0, 0.0, dtheta1, dtheta2, tau)

    def step(
        self, theta1: float, dtheta1: float, dtheta2: float, tau: float, h: float
    ) -> tuple[float, float]:
        """Take one sample and return ``(d1_hat, d2_hat)`` [N.m] (:func:`observer_update`)."""
        self.state, d_hat = observer_update(
            self.state, (theta1, dtheta1, dtheta2), tau, self.cfg, h
        )
        return d_hat
