"""Super-twisting (STW) controller on the strict-feedback form of the IWIP (Sec. III-A, IV-A).

Readings chosen where the paper is unclear (see README, "Paper readings"):

* (13) and (11) write ``I1`` where (12) writes ``I``; they are the same inertia.
* (22) is printed with the wrong sign: ``d/dt(-arctan z1) = -dz1/(1+z1^2)``.
* (28) is printed as ``(theta1d - theta1) + alpha1 (theta1d - theta1)``; the first term
  is the velocity error: ``sigma = (dtheta1d - dtheta1) + alpha1 (theta1d - theta1)``.
* The gains' units: with ``reading = "acceleration"`` the STW output is the new input
  ``u = ddtheta2`` of (7)/(18) [rad/s2] and ``tau = alpha u + beta`` (8); with
  ``reading = "torque"`` it is a torque [N.m] added to ``beta``: ``tau = v + beta``,
  i.e. ``u = v/alpha``. The printed gains K1 = 1.2, K2 = 0.15 stabilise only the torque
  reading (``PRESETS``).

The update is the pure function :func:`controller_update` (python-control style: state in,
state out); :class:`STWController` only holds the state between samples. The paper's
printed (22) and (28) exist as :func:`desired_trajectory_printed` and
:func:`sliding_variable_printed`, injectable into :func:`controller_update` (the FMUs use
the corrected readings).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from .params import (
    DEFAULT,
    GAIN_MIN,
    IWIPParams,
    ParameterError,
    check_at_least,
    check_nonnegative,
)

READINGS = ("torque", "acceleration")


def strict_feedback(
    theta1: float, dtheta1: float, dtheta2: float, p: IWIPParams
) -> tuple[float, float, float]:
    """Strict-feedback coordinates, eqs. (13)-(15).

    ``z1 = (I + i2) dtheta1 + i2 dtheta2`` (angular momentum) [kg.m2/s],
    ``z2 = theta1`` [rad], ``z3 = dtheta2`` [rad/s].
    """
    return (p.I + p.i2) * dtheta1 + p.i2 * dtheta2, theta1, dtheta2


def desired_trajectory(z1: float, dz1: float) -> tuple[float, float]:
    """Desired pendulum angle and rate, eqs. (21)-(22) with (22)'s sign corrected.

    ``theta1d = -arctan(z1)``, ``dtheta1d = -dz1 / (1 + z1^2)`` where
    ``dz1 = m0 g sin(theta1) (+ d1_hat)`` from eq. (16).
    """
    return -math.atan(z1), -dz1 / (1.0 + z1 * z1)


def sliding_variable(
    theta1: float, dtheta1: float, theta1d: float, dtheta1d: float, alpha1: float
) -> float:
    """Sliding variable, eq. (28) with its first term read as the rate error.

    ``sigma = (dtheta1d - dtheta1) + alpha1 (theta1d - theta1)`` [rad/s].
    """
    return (dtheta1d - dtheta1) + alpha1 * (theta1d - theta1)


def desired_trajectory_printed(z1: float, dz1: float) -> tuple[float, float]:
    """Eqs. (21)-(22) as printed: ``theta1d = -arctan(z1)``, ``dtheta1d = +dz1 / (1 + z1^2)``.

    The sign of (22) is not the derivative of (21); the loop falls with it
    (``docs/paper-reproduction.md``, "Ambiguities"). For :func:`controller_update`'s
    ``desired_rate`` only; not used by the FMUs.
    """
    return -math.atan(z1), dz1 / (1.0 + z1 * z1)


def sliding_variable_printed(
    theta1: float, dtheta1: float, theta1d: float, dtheta1d: float, alpha1: float
) -> float:
    """Eq. (28) as printed: ``sigma = (theta1d - theta1) + alpha1 (theta1d - theta1)``.

    Both terms are the angle error (``dtheta1``, ``dtheta1d`` unused), so sigma has
    relative degree 2 and the STW cannot hold it at 0. For :func:`controller_update`'s
    ``sliding`` only; not used by the FMUs.
    """
    return (theta1d - theta1) + alpha1 * (theta1d - theta1)


def sign(x: float) -> float:
    """Standard signum: -1, 0 or 1."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def super_twisting(sigma: float, w: float, k1: float, k2: float, h: float) -> tuple[float, float]:
    """Super-twisting law (26)-(27), the integral advanced by one sample ``h`` (forward Euler).

    ``v = -k1 ``|sigma|``^(1/2) sign(sigma) + w`` and ``w_next = w - h k2 sign(sigma)``.

    Returns
    -------
    (v, w_next) : tuple of float
    """
    s = sign(sigma)
    return -k1 * math.sqrt(abs(sigma)) * s + w, w - h * k2 * s


def alpha_beta(
    theta1: float, p: IWIPParams, d1_hat: float = 0.0, d2_hat: float = 0.0
) -> tuple[float, float]:
    """Collocated partial-feedback-linearisation terms (8)-(10) for the IWIP.

    With ``m11 = I + i2``, ``m12 = m21 = m22 = i2``, ``h1 = -(m0 g sin(theta1) + d1_hat)``
    and ``h2 = -d2_hat`` (disturbance estimates moved to the left of (29))::

        alpha = m22 - m21 m12 / m11 = i2 I / (I + i2)
        beta  = h2 - m21 h1 / m11  = i2 (m0 g sin(theta1) + d1_hat) / (I + i2) - d2_hat

    so that ``tau = alpha u + beta`` gives ``ddtheta2 = u`` when the estimates are exact.
    """
    m11 = p.I + p.i2
    return p.i2 * p.I / m11, p.i2 * (p.m0 * p.g * math.sin(theta1) + d1_hat) / m11 - d2_hat


@dataclass(frozen=True)
class STWGains:
    """Gains of the STW controller and how its output is read.

    Attributes
    ----------
    k1 : float
        Proportional gain of (26) [N.m/(rad/s)^0.5 in the torque reading,
        rad/s2/(rad/s)^0.5 in the acceleration reading].
    k2 : float
        Integral gain of (27) [N.m/s resp. rad/s3].
    alpha1 : float
        Weight of the angle error in the sliding variable (28) [1/s].
    reading : str
        ``"torque"`` or ``"acceleration"`` (module docstring).
    """

    k1: float = 1.2
    k2: float = 0.15
    alpha1: float = 0.1
    reading: str = "torque"


#: Named gain presets (README, "Gain presets").
#: ``paper-torque``: the printed gains, STW output read as a torque.
#: ``levant-acceleration``: the acceleration reading with gains from Levant's recipe
#: ``k1 = 1.5 sqrt(C)``, ``k2 = 1.1 C`` where ``C`` bounds ``|d/dt|`` of the sigma-dynamics
#: perturbation expressed per unit of ``u`` (see docs and ``tests/test_core.py``).
def levant_gains(C: float, alpha1: float, p: IWIPParams = DEFAULT) -> STWGains:
    """Acceleration-reading gains from Levant's recipe ``k1' = 1.5 sqrt(C)``, ``k2' = 1.1 C``.

    With ``u = ddtheta2`` the sliding dynamics are ``dsigma/dt = a(x) + b u`` with
    ``b = i2 / (I + i2)`` (from the first row of (12)); in the STW's standard form the
    gains act as ``b k1`` and ``b k2``, so ``k1 = 1.5 sqrt(C) / b`` and ``k2 = 1.1 C / b``
    where ``C`` bounds ``|da/dt|`` [rad/s3] over the operating region.
    """
    b = p.i2 / (p.I + p.i2)
    return STWGains(1.5 * math.sqrt(C) / b, 1.1 * C / b, alpha1, "acceleration")


#: Bound on ``|da/dt|`` used for the ``levant-acceleration`` preset [rad/s3]. Along recoveries
#: with alpha1 = 1 the largest value met is 12.0 from a 0.05 rad tilt, 18.4 from 0.08 rad and
#: 23.2 from 0.1 rad (``benchmarks/levant_bound.py``): 20 covers tilts up to about 0.09 rad.
LEVANT_C = 20.0

PRESETS: dict[str, STWGains] = {
    "paper-torque": STWGains(1.2, 0.15, 0.1, "torque"),
    "levant-acceleration": levant_gains(LEVANT_C, 1.0),
}


@dataclass(frozen=True)
class ControllerConfig:
    """STW controller configuration.

    Attributes
    ----------
    gains : STWGains
        Gains and reading.
    params : IWIPParams
        The controller's own copy of the model (may differ from the plant's).
    use_observer : bool
        Use the disturbance estimates ``d1_hat``, ``d2_hat``; if false they are taken as 0.
    tau_max : float
        Output torque limit [N.m]; 0 = none.
    anti_windup : bool
        Conditional integration of (27) (:func:`integral_held`): hold the integral while the
        delivered torque falls short of the command in the direction the integral moves.
    """

    gains: STWGains = field(default_factory=STWGains)
    params: IWIPParams = field(default_factory=lambda: DEFAULT)
    use_observer: bool = False
    tau_max: float = 0.0
    anti_windup: bool = False

    def validated(self) -> ControllerConfig:
        """Return ``self`` after checking; raises :exc:`~iwip_fmu.errors.ParameterError` naming the parameter."""
        self.params.validated()
        check_at_least("k1", self.gains.k1, GAIN_MIN)
        check_at_least("k2", self.gains.k2, GAIN_MIN)
        check_at_least("alpha1", self.gains.alpha1, GAIN_MIN)
        check_nonnegative("tau_max", self.tau_max)
        if self.gains.reading not in READINGS:
            raise ParameterError(
                f"parameter 'reading' must be one of {READINGS}, got {self.gains.reading!r}"
            )
        return self


#: ``desired_rate(z1, dz1) -> (theta1d, dtheta1d)``: eqs. (21)-(22).
DesiredRate = Callable[[float, float], "tuple[float, float]"]
#: ``sliding(theta1, dtheta1, theta1d, dtheta1d, alpha1) -> sigma``: eq. (28).
Sliding = Callable[[float, float, float, float, float], float]


def controller_update(
    w: float,
    y: tuple[float, float, float],
    d_hat: tuple[float, float],
    cfg: ControllerConfig,
    h: float,
    desired_rate: DesiredRate = desired_trajectory,
    sliding: Sliding = sliding_variable,
) -> tuple[float, float, float, float]:
    """One sample of the STW controller as a pure function: ``(w_next, tau, sigma, theta1d)``.

    Implements (13)-(15), (21)-(22), (28), (26)-(27) and (8)-(10).

    Parameters
    ----------
    w : float
        The super-twisting integral state of (27) before the sample.
    y : (theta1, dtheta1, dtheta2)
        The measurement [rad, rad/s, rad/s].
    d_hat : (d1_hat, d2_hat)
        Disturbance estimates [N.m]; ignored (taken as 0) unless ``cfg.use_observer``.
    cfg : ControllerConfig
        Gains, reading, model and torque limit (not validated here: see
        :meth:`ControllerConfig.validated`).
    h : float
        The sample time [s] by which the integral ``w`` advances (forward Euler).
    desired_rate, sliding : callable, optional
        The readings of (22) and (28); the defaults are the corrected ones
        (:func:`desired_trajectory`, :func:`sliding_variable`), the printed ones are
        :func:`desired_trajectory_printed` and :func:`sliding_variable_printed`.

    Returns
    -------
    (w_next, tau, sigma, theta1d) : tuple of float
        ``tau`` [N.m] is the command held until the next sample.
    """
    p, g = cfg.params, cfg.gains
    theta1, dtheta1, dtheta2 = y
    d1_hat, d2_hat = d_hat if cfg.use_observer else (0.0, 0.0)
    z1, _, _ = strict_feedback(theta1, dtheta1, dtheta2, p)
    th1d, dth1d = desired_rate(z1, p.m0 * p.g * math.sin(theta1) + d1_hat)
    sigma = sliding(theta1, dtheta1, th1d, dth1d, g.alpha1)
    v, w = super_twisting(sigma, w, g.k1, g.k2, h)
    alpha, beta = alpha_beta(theta1, p, d1_hat, d2_hat)
    tau = (alpha * v if g.reading == "acceleration" else v) + beta
    if cfg.tau_max > 0.0:
        tau = min(max(tau, -cfg.tau_max), cfg.tau_max)
    return w, tau, sigma, th1d


#: Shortfall below which the delivered torque counts as the command [N.m per N.m of command, plus 1 N.m].
WINDUP_TOL = 1e-9


def integral_held(sigma: float, shortfall: float, tau: float) -> bool:
    """Conditional integration (anti-windup of (27)): True when the integral must not advance.

    ``shortfall = tau - tau_m`` is the command held over the interval just ended minus the
    torque the actuator delivered (``plant.tau_m``). The integral step ``-dt k2 sign(sigma)``
    moves the command the same way in both readings (``alpha > 0``), so it is held when
    ``|shortfall| > WINDUP_TOL (1 + ``|tau|``)`` and the step has the sign of the shortfall (it
    would drive the command further into the limit); a step back out of the limit is taken.
    """
    return abs(shortfall) > WINDUP_TOL * (1.0 + abs(tau)) and -sign(sigma) * shortfall > 0.0


def controller_sample(
    w: float,
    sigma: float,
    dt: float | None,
    y: tuple[float, float, float],
    d_hat: tuple[float, float],
    cfg: ControllerConfig,
    tau: float = 0.0,
    tau_m: float | None = None,
) -> tuple[float, float, float, float]:
    """A sample taken ``dt`` after the previous one, for any (variable) sample interval.

    First the integral of (27) advances over the interval just ended, forward Euler with
    the previous sample's ``sigma``: ``w += -dt k2 sign(sigma)`` (skipped at the first
    sample, ``dt = None``); then :func:`controller_update` gives the new outputs. With a
    constant interval ``h`` this equals calling :func:`controller_update` with ``h`` at
    every sample, bit for bit (the same expression, evaluated one sample later).

    With ``cfg.anti_windup``, ``tau`` (the previous sample's command) and ``tau_m`` (the
    torque delivered over the interval; None = as commanded) decide whether the integral
    is held instead (:func:`integral_held`).

    Returns
    -------
    (w, tau, sigma, theta1d) : tuple of float
        ``w`` is the integral at this sample (before its own interval).
    """
    if dt is not None and not (
        cfg.anti_windup and tau_m is not None and integral_held(sigma, tau - tau_m, tau)
    ):
        w = super_twisting(sigma, w, cfg.gains.k1, cfg.gains.k2, dt)[1]
    _, tau, sigma, th1d = controller_update(w, y, d_hat, cfg, 0.0)
    return w, tau, sigma, th1d


class STWController:
    """Sampled STW controller: one call of :meth:`STWController.step` per sample.

    Holds the state of :func:`controller_update` between samples: the integral ``w`` and,
    for the outputs, the last ``sigma`` and ``theta1d``.

    Parameters
    ----------
    cfg : ControllerConfig
        Configuration (validated here).
    desired_rate, sliding : callable, optional
        Passed to :func:`controller_update` (the paper's printed readings, for studies).
    """

    def __init__(
        self,
        cfg: ControllerConfig = ControllerConfig(),
        *,
        desired_rate: DesiredRate = desired_trajectory,
        sliding: Sliding = sliding_variable,
    ):
        self.cfg = cfg.validated()
        self.desired_rate = desired_rate
        self.sliding = sliding
        self.w = 0.0
        self.sigma = 0.0
        self.theta1d = 0.0

    def step(
        self, theta1: float, dtheta1: float, dtheta2: float, d1_hat: float, d2_hat: float, h: float
    ) -> float:
        """Process one sample and return the torque command ``tau`` [N.m] held until the next.

        :func:`controller_update` with this controller's state; the integral ``w``
        advances by ``h``.
        """
        self.w, tau, self.sigma, self.theta1d = controller_update(
            self.w,
            (theta1, dtheta1, dtheta2),
            (d1_hat, d2_hat),
            self.cfg,
            h,
            self.desired_rate,
            self.sliding,
        )
        return tau
