"""IWIP plant: eq. (12) of the paper with the input disturbances of eq. (29).

State ``x = (theta1, dtheta1, theta2, dtheta2)`` [rad, rad/s, rad, rad/s]:
``theta1`` the pendulum angle from the upright vertical, ``theta2`` the wheel angle
relative to the body. Plain-float arithmetic throughout: NumPy on a 4-element state
costs more than it saves.
"""

from __future__ import annotations

import math
import random
from collections import deque
from dataclasses import dataclass, field

from . import state as S
from .params import DEFAULT, IWIPParams, ParameterError, check_finite, check_nonnegative

State = tuple[float, float, float, float]

#: Bounds that keep the arithmetic finite and the work per step bounded (the gateway protocol,
#: docs/gateway-protocol.md R45, uses the same): ``|tau|`` after saturation, ``|d1|``, ``|d2|`` [N.m];
#: step h [s]; RK4 sub-steps; delay [steps]; ``|initial state|`` [rad, rad/s].
TORQUE_BOUND = 1000.0
STEP_BOUND = 1.0
SUBSTEPS_MAX = 1000
#: shortest ``max_step`` [s] (bounds the sub-steps of one step to STEP_BOUND / MAX_STEP_MIN)
MAX_STEP_MIN = 1e-6
DELAY_STEPS_MAX = 10_000
STATE_BOUND = 1.0e6
#: The motor parameters of :class:`PlantConfig` (``motor_kt = 0``: ideal actuator).
MOTOR_OPTIONS = ("motor_kt", "motor_R", "motor_V_max", "motor_I_max")
#: Largest torque constant [N.m/A] and smallest resistance with a voltage limit [Ohm]: keep
#: ``kt i`` and ``V / R`` finite and far from overflow.
MOTOR_KT_MAX = 1000.0
MOTOR_R_MIN = 1e-6


def joint_torque(
    tau: float, dtheta2: float, tau_max: float, b_visc: float, tau_coulomb: float
) -> float:
    """Torque acting on the wheel joint: saturated motor torque minus friction [N.m].

    ``tau_j = sat(tau, tau_max) - b_visc*dtheta2 - tau_coulomb*sign(dtheta2)``;
    ``tau_max = 0`` means no saturation.
    """
    if tau_max > 0.0:
        tau = min(max(tau, -tau_max), tau_max)
    if b_visc:
        tau -= b_visc * dtheta2
    if tau_coulomb and dtheta2:
        tau -= math.copysign(tau_coulomb, dtheta2)
    return tau


def motor_current(
    tau: float, dtheta2: float, kt: float, R: float, V_max: float, I_max: float
) -> float:
    """Current delivered by a current-controlled DC motor drive [A] (``docs/actuator.md``).

    The command ``tau`` asks for ``i* = tau / kt``; the drive delivers
    ``i = clamp(i*, i_lo, i_hi)`` with ``i_hi = min(I_max, (V_max - kt dtheta2) / R)`` and
    ``i_lo = max(-I_max, (-V_max - kt dtheta2) / R)``, ``clamp(x, lo, hi) = min(max(x, lo), hi)``;
    ``kt`` is the torque constant [N.m/A] and the back-EMF constant [V.s/rad].
    ``V_max = 0`` means no voltage limit, ``I_max = 0`` no current limit. Needs ``kt > 0``.
    """
    i = tau / kt
    lo, hi = -math.inf, math.inf
    if I_max > 0.0:
        lo, hi = -I_max, I_max
    if V_max > 0.0:
        emf = kt * dtheta2
        hi = min(hi, (V_max - emf) / R)
        lo = max(lo, (-V_max - emf) / R)
    return min(max(i, lo), hi)


def motor_torque(
    tau: float, dtheta2: float, kt: float, R: float, V_max: float, I_max: float
) -> float:
    """Delivered motor torque ``tau_m = kt i`` [N.m], ``i`` from :func:`motor_current`."""
    return kt * motor_current(tau, dtheta2, kt, R, V_max, I_max)


def derivatives(x: State, tau_j: float, d1: float, d2: float, p: IWIPParams) -> State:
    """Right-hand side of eq. (12) with the disturbance torques of eq. (29).

    ``(I+i2) ddtheta1 + i2 ddtheta2 - m0 g sin(theta1) = d1`` and
    ``i2 ddtheta1 + i2 ddtheta2 = tau_j + d2``, solved for the accelerations::

        ddtheta1 = (m0 g sin(theta1) + d1 - tau_j - d2) / I
        ddtheta2 = (tau_j + d2) / i2 - ddtheta1

    Parameters
    ----------
    x : tuple of float
        ``(theta1, dtheta1, theta2, dtheta2)`` [rad, rad/s, rad, rad/s].
    tau_j : float
        Torque on the wheel joint [N.m] (see :func:`joint_torque`).
    d1, d2 : float
        External torques on the pendulum body and on the wheel [N.m].
    p : IWIPParams
        Physical parameters.

    Returns
    -------
    tuple of float
        ``(dtheta1, ddtheta1, dtheta2, ddtheta2)``.
    """
    dd1 = (p.m0 * p.g * math.sin(x[0]) + d1 - tau_j - d2) / p.I
    dd2 = (tau_j + d2) / p.i2 - dd1
    return (x[1], dd1, x[3], dd2)


def energy(x: State, p: IWIPParams) -> float:
    """Total mechanical energy from the Lagrangian (11): ``T + m0 g cos(theta1)`` [J]."""
    return 0.5 * (p.I * x[1] ** 2 + p.i2 * (x[1] + x[3]) ** 2) + p.m0 * p.g * math.cos(x[0])


@dataclass(frozen=True)
class PlantConfig:
    """Plant options; every non-ideal effect is off by default.

    Attributes
    ----------
    params : IWIPParams
        Physical parameters (Table I).
    substeps : int
        Least number of RK4 sub-steps per communication step (>= 1).
    max_step : float
        Longest RK4 sub-step [s]: a step ``h`` takes ``max(substeps, ceil(h / max_step))``
        equal sub-steps (:func:`n_substeps`), so any communication step is integrated to the
        same accuracy; 0 = no limit (``substeps`` sub-steps, what the C plant of ``firmware/``
        does). The plant FMU's default is 1 ms (``iwip_fmu.model.variables.PLANT``).
    tau_max : float
        Motor torque saturation [N.m]; 0 = none.
    b_visc : float
        Wheel viscous friction [N.m.s/rad].
    tau_coulomb : float
        Wheel Coulomb friction [N.m].
    encoder_cpr : int
        Encoder counts per revolution for both angles; 0 = ideal.
    noise_std : float
        Standard deviation of the additive velocity noise [rad/s]; 0 = none.
    seed : int
        Seed of the velocity noise.
    delay_steps : int
        Measurement delay in communication steps (0 = none).
    motor_kt : float
        Motor torque (= back-EMF) constant [N.m/A]; 0 = ideal actuator (:func:`motor_current`).
    motor_R : float
        Motor winding resistance [Ohm]; > 0 when ``motor_V_max > 0``.
    motor_V_max : float
        Supply voltage limit [V]; 0 = none.
    motor_I_max : float
        Drive current limit [A]; 0 = none.
    """

    params: IWIPParams = field(default_factory=lambda: DEFAULT)
    substeps: int = 1
    max_step: float = 0.0
    tau_max: float = 0.0
    b_visc: float = 0.0
    tau_coulomb: float = 0.0
    encoder_cpr: int = 0
    noise_std: float = 0.0
    seed: int = 0
    delay_steps: int = 0
    motor_kt: float = 0.0
    motor_R: float = 0.0
    motor_V_max: float = 0.0
    motor_I_max: float = 0.0

    def validated(self) -> PlantConfig:
        """Return ``self`` after checking every option; raises :exc:`~iwip_fmu.errors.ParameterError` naming it."""
        self.params.validated()
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ParameterError(
                f"parameter 'substeps' must be an integer >= 1, got {self.substeps!r}"
            )
        if self.substeps > SUBSTEPS_MAX:
            raise ParameterError(
                f"parameter 'substeps' must be <= {SUBSTEPS_MAX}, got {self.substeps!r}"
            )
        if not (self.max_step == 0.0 or MAX_STEP_MIN <= self.max_step <= STEP_BOUND):  # NaN too
            raise ParameterError(
                f"parameter 'max_step' must be 0 (no limit) or in [{MAX_STEP_MIN:g}, {STEP_BOUND:g}] s, "
                f"got {self.max_step!r}"
            )
        for name in ("tau_max", "b_visc", "tau_coulomb", "noise_std") + MOTOR_OPTIONS:
            check_nonnegative(name, getattr(self, name))
        if self.motor_kt > MOTOR_KT_MAX:
            raise ParameterError(
                f"parameter 'motor_kt' must be <= {MOTOR_KT_MAX:g} N.m/A, got {self.motor_kt!r}"
            )
        if self.motor_kt > 0.0 and self.motor_V_max > 0.0 and not self.motor_R >= MOTOR_R_MIN:
            raise ParameterError(
                f"parameter 'motor_R' must be >= {MOTOR_R_MIN:g} Ohm when motor_V_max > 0, "
                f"got {self.motor_R!r}"
            )
        for name in ("encoder_cpr", "delay_steps"):
            v = getattr(self, name)
            if int(v) != v or v < 0:
                raise ParameterError(f"parameter '{name}' must be an integer >= 0, got {v!r}")
        if self.delay_steps > DELAY_STEPS_MAX:
            raise ParameterError(
                f"parameter 'delay_steps' must be <= {DELAY_STEPS_MAX}, got {self.delay_steps!r}"
            )
        return self


def n_substeps(h: float, cfg: PlantConfig) -> int:
    """RK4 sub-steps for a step ``h``: ``max(substeps, ceil(h / max_step))`` (``substeps`` if ``max_step = 0``).

    A quotient within 1e-9 above an integer (rounding: ``0.003 / 0.001``) counts as that integer.
    """
    if cfg.max_step <= 0.0:
        return int(cfg.substeps)
    q = h / cfg.max_step
    return max(int(cfg.substeps), math.ceil(q - 1e-9 * q))


def rk4_step(x: State, tau: float, d1: float, d2: float, h: float, cfg: PlantConfig) -> State:
    """Advance the state over one communication step ``h`` with inputs held (zero-order hold).

    Classical fourth-order Runge-Kutta on :func:`derivatives` with :func:`n_substeps` equal
    sub-steps; the motor limits (:func:`motor_current`, state-dependent through the back-EMF)
    and friction are re-evaluated in every stage, the ``tau_max`` saturation applies to the
    commanded torque. Written out in scalars: this is the co-simulation's hot path.
    """
    p = cfg.params
    n = n_substeps(h, cfg)
    dt = h / n
    half, sixth = 0.5 * dt, dt / 6.0
    inv_I, inv_i2 = 1.0 / p.I, 1.0 / p.i2
    mg = p.m0 * p.g
    tm, bv, tc = cfg.tau_max, cfg.b_visc, cfg.tau_coulomb
    if tm > 0.0:
        tau = min(max(tau, -tm), tm)
    friction = bool(bv or tc)
    nonideal = friction or cfg.motor_kt > 0.0
    if cfg.motor_kt > 0.0:
        km, rm, vm, im = cfg.motor_kt, cfg.motor_R, cfg.motor_V_max, cfg.motor_I_max

        def joint(w: float) -> float:
            return joint_torque(motor_torque(tau, w, km, rm, vm, im), w, 0.0, bv, tc)
    else:

        def joint(w: float) -> float:
            return joint_torque(tau, w, 0.0, bv, tc)

    sin = math.sin
    th1, w1, th2, w2 = x
    for _ in range(n):
        # stage 1
        tj = joint(w2) if nonideal else tau
        a1 = (mg * sin(th1) + d1 - tj - d2) * inv_I
        b1 = (tj + d2) * inv_i2 - a1
        # stage 2
        t_, u_, v_ = th1 + half * w1, w1 + half * a1, w2 + half * b1
        tj = joint(v_) if nonideal else tau
        a2 = (mg * sin(t_) + d1 - tj - d2) * inv_I
        b2 = (tj + d2) * inv_i2 - a2
        # stage 3
        t3, u3, v3 = th1 + half * u_, w1 + half * a2, w2 + half * b2
        tj = joint(v3) if nonideal else tau
        a3 = (mg * sin(t3) + d1 - tj - d2) * inv_I
        b3 = (tj + d2) * inv_i2 - a3
        # stage 4
        t4, u4, v4 = th1 + dt * u3, w1 + dt * a3, w2 + dt * b3
        tj = joint(v4) if nonideal else tau
        a4 = (mg * sin(t4) + d1 - tj - d2) * inv_I
        b4 = (tj + d2) * inv_i2 - a4
        th1 += sixth * (w1 + 2.0 * u_ + 2.0 * u3 + u4)
        th2 += sixth * (w2 + 2.0 * v_ + 2.0 * v3 + v4)
        w1 += sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        w2 += sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
    return (th1, w1, th2, w2)


def quantise(angle: float, cpr: int) -> float:
    """Angle as read by an encoder of ``cpr`` counts per revolution (0 = ideal) [rad]."""
    if cpr <= 0:
        return angle
    q = 2.0 * math.pi / cpr
    return round(angle / q) * q


def _bad_step(tau: float, ta: float, d1: float, d2: float, h: float) -> ParameterError:
    for name, v, shown in (("tau", ta, tau), ("d1", d1, d1), ("d2", d2, d2)):
        if not -TORQUE_BOUND <= v <= TORQUE_BOUND:
            return ParameterError(
                f"input '{name}' must be finite and within +-{TORQUE_BOUND:g} N.m, got {shown!r}"
            )
    return ParameterError(f"step size h must be in (0, {STEP_BOUND:g}] s, got {h!r}")


class Plant:
    """Stateful IWIP plant: integrates eq. (12) and produces measurements.

    Parameters
    ----------
    cfg : PlantConfig
        Options (validated here).
    x0 : tuple of float
        Initial state ``(theta1, dtheta1, theta2, dtheta2)``.
    """

    def __init__(self, cfg: PlantConfig = PlantConfig(), x0: State = (0.0, 0.0, 0.0, 0.0)):
        self.cfg = cfg.validated()
        for name, v in zip(("theta1_0", "dtheta1_0", "theta2_0", "dtheta2_0"), x0):
            if abs(check_finite(name, v)) > STATE_BOUND:
                raise ParameterError(
                    f"parameter '{name}' must be within +-{STATE_BOUND:g}, got {v!r}"
                )
        self.x: State = tuple(float(v) for v in x0)  # type: ignore[assignment]
        self._rng = random.Random(int(cfg.seed))
        self._delay: deque[State] = deque(maxlen=int(cfg.delay_steps) + 1)
        self._delay.append(self._sense(self.x))
        self._tau = 0.0  # the held command after tau_max (for motor_output)

    def _sense(self, x: State) -> State:
        c = self.cfg
        th1, th2 = quantise(x[0], c.encoder_cpr), quantise(x[2], c.encoder_cpr)
        w1, w2 = x[1], x[3]
        if c.noise_std > 0.0:
            w1 += self._rng.gauss(0.0, c.noise_std)
            w2 += self._rng.gauss(0.0, c.noise_std)
        return (th1, w1, th2, w2)

    def step(self, tau: float, d1: float, d2: float, h: float) -> State:
        """Advance one communication step of length ``h`` and return the new measurement.

        Raises :exc:`~iwip_fmu.errors.ParameterError` naming the input unless ``0 < h <= STEP_BOUND`` and
        ``|tau|`` (after the ``tau_max`` saturation), ``|d1|``, ``|d2|`` are at most ``TORQUE_BOUND``
        (NaN fails every comparison, so it is refused too).
        """
        tm = self.cfg.tau_max
        ta = min(max(tau, -tm), tm) if tm > 0.0 else tau
        if not (
            -TORQUE_BOUND <= ta <= TORQUE_BOUND
            and -TORQUE_BOUND <= d1 <= TORQUE_BOUND
            and -TORQUE_BOUND <= d2 <= TORQUE_BOUND
            and 0.0 < h <= STEP_BOUND
        ):
            raise _bad_step(tau, ta, d1, d2, h)
        self.x = rk4_step(self.x, tau, d1, d2, h, self.cfg)
        self._tau = ta
        self._delay.append(self._sense(self.x))
        return self._delay[0]

    def motor_output(self) -> tuple[float, float]:
        """``(tau_m, i_m)``: delivered motor torque [N.m] and motor current [A] at the end of the last step.

        From the true final state (not the measurement) and the command held over the step
        (after ``tau_max``; 0 before the first step). Ideal actuator (``motor_kt = 0``):
        ``tau_m`` is that command and ``i_m = 0``; else ``tau_m = motor_kt * i_m``
        (:func:`motor_current`).
        """
        c = self.cfg
        if c.motor_kt <= 0.0:
            return self._tau, 0.0
        i = motor_current(self._tau, self.x[3], c.motor_kt, c.motor_R, c.motor_V_max, c.motor_I_max)
        return c.motor_kt * i, i

    def measurement(self) -> State:
        """Current (possibly quantised, noisy, delayed) ``(theta1, dtheta1, theta2, dtheta2)``."""
        return self._delay[0]

    # --- the saved state (FMU state, issue 23) ----------------------------------------------

    def get_state(self) -> dict:
        """Everything besides ``cfg`` that decides the future measurements, as plain values.

        ``{"x": the true state (4 floats), "rng": the noise generator's state
        (``random.Random.getstate()``: version, 625 words, the cached second Gaussian or None),
        "delay": the delay line, oldest first (1 to ``delay_steps + 1`` measurements of 4 floats),
        "tau": the held command after ``tau_max``}``. :meth:`Plant.set_state` of a plant with the same
        ``cfg`` continues bit for bit as this one.
        """
        version, words, gauss = self._rng.getstate()
        return {
            "x": list(self.x),
            "rng": [version, list(words), gauss],
            "delay": [list(m) for m in self._delay],
            "tau": self._tau,
        }

    def set_state(self, state: dict) -> None:
        """Continue from ``state`` (:meth:`Plant.get_state`); checks every field first.

        Raises :class:`~iwip_fmu.errors.StateError` naming the field (the plant is then unchanged).
        """
        if not isinstance(state, dict) or set(state) != {"x", "rng", "delay", "tau"}:
            raise S.StateError("plant state must have the fields x, rng, delay, tau")
        x: State = S.floats(state["x"], "x", 4)  # type: ignore[assignment]  # 4 floats: checked
        version, words, gauss = S.array(state["rng"], "rng", 3)
        S.integer(version, "rng[0]", 3, 3)
        words = tuple(
            S.integer(w, f"rng[1][{i}]", 0, 2**32 - 1)
            for i, w in enumerate(S.array(words, "rng[1]", 625))
        )
        if not 0 <= words[-1] <= 624:  # the position in the Mersenne Twister's words
            raise S.StateError(f"state field rng[1][624] must be in [0, 624], got {words[-1]}")
        gauss = None if gauss is None else S.number(gauss, "rng[2]")
        lines = S.array(state["delay"], "delay", most=self._delay.maxlen)
        if not lines:
            raise S.StateError("state field delay must hold at least one measurement")
        delay: list[State] = [S.floats(m, f"delay[{i}]", 4) for i, m in enumerate(lines)]  # type: ignore[misc]
        tau = S.number(state["tau"], "tau")
        rng = random.Random()
        rng.setstate((3, words, gauss))
        self.x, self._rng, self._tau = x, rng, tau
        self._delay.clear()
        self._delay.extend(delay)
