"""Monolithic reference simulation: plant, observer and controller in one Python loop.

Same sampling semantics as the co-simulation master, so the two agree to rounding:

* initialisation: the plant's measurement ``y0``; the observer starts at ``d_hat = 0``
  with ``y0`` as its previous sample; the controller processes ``y0`` once to give
  ``tau0`` (inputs consistent before the first step);
* ``gauss-seidel``: per step ``k`` the plant advances with ``tau_k``, then the observer
  takes ``y_k+1`` and ``tau_k``, then the controller ``y_k+1`` and ``d_hat_k+1``;
* ``jacobi``: all three step on the values at ``t_k`` (``y_k``, ``tau_k``, ``d_hat_k``).

Time is ``k * h`` from an integer step counter.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .model.controller import ControllerConfig, STWController, STWGains
from .model.events import Pulse, pulse_table, pulse_value
from .model.observer import DisturbanceObserver, ObserverConfig
from .model.params import DEFAULT, IWIPParams
from .model.plant import Plant, PlantConfig, State

SCHEMES = ("gauss-seidel", "jacobi")
#: Columns of :func:`simulate`'s result, in order.
COLUMNS = ("time", "theta1", "dtheta1", "theta2", "dtheta2", "tau", "d1_hat", "d2_hat", "d1", "d2")


@dataclass(frozen=True)
class LoopConfig:
    """Everything a closed-loop run needs.

    Attributes
    ----------
    plant, controller, observer : PlantConfig, ControllerConfig, ObserverConfig
        Component configurations.
    x0 : tuple of float
        Initial plant state ``(theta1, dtheta1, theta2, dtheta2)``.
    stop_time : float
        [s].
    step : float
        Communication step ``h`` [s].
    scheme : str
        ``"gauss-seidel"`` or ``"jacobi"``.
    pulses : list of Pulse
        Disturbance pulses on ``plant.d1`` / ``plant.d2``.
    """

    plant: PlantConfig = field(default_factory=PlantConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    x0: State = (0.0, 0.0, 0.0, 0.0)
    stop_time: float = 30.0
    step: float = 1e-3
    scheme: str = "gauss-seidel"
    pulses: tuple[Pulse, ...] = ()

    @property
    def n_steps(self) -> int:
        """Number of communication steps, ``round(stop_time / step)``."""
        return round(self.stop_time / self.step)


def simulate(
    cfg: LoopConfig,
    controller_cls: type[STWController] = STWController,
    fall_angle: float | None = None,
) -> dict[str, np.ndarray]:
    """Run the closed loop and return one array per column of :data:`COLUMNS`.

    Row ``k`` holds the outputs of all components at ``t_k = k h`` and the disturbance
    inputs applied over ``[t_k, t_k+1)``.

    Parameters
    ----------
    cfg : LoopConfig
        The run.
    controller_cls : type, optional
        A :class:`~iwip_fmu.model.controller.STWController` (sub)class, e.g. one with the paper's
        printed equations for a sensitivity study.
    fall_angle : float, optional
        Stop after the first sample with ``|theta1| >= fall_angle`` [rad] (the arrays end there).
    """
    if cfg.scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, got {cfg.scheme!r}")
    h, n = cfg.step, cfg.n_steps
    plant = Plant(cfg.plant, cfg.x0)
    obs = DisturbanceObserver(cfg.observer)
    ctrl = controller_cls(cfg.controller)
    table = pulse_table(list(cfg.pulses), h)
    out = np.empty((n + 1, len(COLUMNS)))

    y = plant.measurement()
    obs.reset(y[1], y[3])
    dh = (0.0, 0.0)
    tau = ctrl.step(y[0], y[1], y[3], dh[0], dh[1], h)
    gs = cfg.scheme == "gauss-seidel"
    k = 0
    for k in range(n + 1):
        d1 = pulse_value(table, "plant.d1", k)
        d2 = pulse_value(table, "plant.d2", k)
        out[k] = (k * h, *y, tau, *dh, d1, d2)
        if k == n or (fall_angle is not None and abs(y[0]) >= fall_angle):
            break
        y_new = plant.step(tau, d1, d2, h)
        if gs:
            dh = obs.step(y_new[0], y_new[1], y_new[3], tau, h)
            tau = ctrl.step(y_new[0], y_new[1], y_new[3], dh[0], dh[1], h)
        else:
            dh_new = obs.step(y[0], y[1], y[3], tau, h)
            tau = ctrl.step(y[0], y[1], y[3], dh[0], dh[1], h)
            dh = dh_new
        y = y_new
    return {c: out[: k + 1, i].copy() for i, c in enumerate(COLUMNS)}


def drift_rate_bound(
    theta1, dtheta1, dtheta2, tau, gains: STWGains, p: IWIPParams = DEFAULT, h: float = 1e-3
) -> float:
    """Largest ``|da/dt|`` of the sliding dynamics ``dsigma/dt = a + b u`` along a sampled run.

    ``sigma_k`` is recomputed from the samples, ``u_k = (tau_k - beta_k) / alpha``
    (``tau_k`` acts over ``[t_k, t_k+1)``), ``a_k = (sigma_k+1 - sigma_k)/h - b u_k``;
    the first five samples (start-up transient of the differences) are skipped.
    Arrays of equal length; no disturbance estimates.
    """
    th1, w1, w2, tau = (np.asarray(v, dtype=float) for v in (theta1, dtheta1, dtheta2, tau))
    m11 = p.I + p.i2
    z1 = m11 * w1 + p.i2 * w2
    dz1 = p.m0 * p.g * np.sin(th1)
    th1d, dth1d = -np.arctan(z1), -dz1 / (1.0 + z1 * z1)
    sigma = (dth1d - w1) + gains.alpha1 * (th1d - th1)
    alpha = p.i2 * p.I / m11
    u = (tau - p.i2 * dz1 / m11) / alpha
    a = np.diff(sigma) / h - (p.i2 / m11) * u[:-1]
    return float(np.abs(np.diff(a) / h)[5:].max())
