"""Named motor presets of the plant's current-controlled DC motor (docs/actuator.md).

Each preset gives the four plant parameters ``motor_kt`` [N.m/A], ``motor_R`` [Ohm],
``motor_V_max`` [V] and ``motor_I_max`` [A] of :class:`iwip_fmu.model.plant.PlantConfig`
(the model: :func:`iwip_fmu.model.plant.motor_current`). The numbers come from published
data; how each one was derived, and what was assumed, is in docs/actuator.md. The paper
gives no data of its bench motor, so ``"ideal"`` (``motor_kt = 0``: the command is delivered
at any wheel speed) stays the default of every paper run. Pure and stdlib only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class MotorPreset:
    """One motor + drive: the plant parameters and where they come from.

    Attributes
    ----------
    kt : float
        Torque constant = back-EMF constant [N.m/A = V.s/rad]; 0 = ideal actuator.
    R : float
        Winding resistance [Ohm].
    V_max : float
        Supply voltage [V]; 0 = no voltage limit.
    I_max : float
        Drive current limit [A]; 0 = none.
    label : str
        One line for tables.
    """

    kt: float
    R: float
    V_max: float
    I_max: float
    label: str

    def plant_options(self) -> dict[str, float]:
        """The plant parameters ``{motor_kt, motor_R, motor_V_max, motor_I_max}``."""
        return {
            "motor_kt": self.kt,
            "motor_R": self.R,
            "motor_V_max": self.V_max,
            "motor_I_max": self.I_max,
        }

    @property
    def torque_limit(self) -> float:
        """Largest torque at rest [N.m]: ``kt min(I_max, V_max / R)`` (inf for the ideal actuator)."""
        if self.kt <= 0.0:
            return math.inf
        i = min(
            self.I_max if self.I_max > 0.0 else math.inf,
            self.V_max / self.R if self.V_max > 0.0 else math.inf,
        )
        return self.kt * i

    @property
    def free_speed(self) -> float:
        """No-load wheel rate ``V_max / kt`` [rad/s] (inf without a voltage limit)."""
        return self.V_max / self.kt if self.kt > 0.0 and self.V_max > 0.0 else math.inf


def kt_from_kv(kv_rpm_per_volt: float) -> float:
    """Torque constant of a DC-equivalent motor from its speed constant: ``kt = 60 / (2 pi Kv)`` [N.m/A]."""
    return 60.0 / (2.0 * math.pi * kv_rpm_per_volt)


#: GM4108H-120T: no-load 513-567 rpm at 20 V (midpoint 540 rpm: kt = 20 V / 56.5 rad/s),
#: 11.1 Ohm, rated load torque 1200-1800 g.cm (midpoint 0.147 N.m) taken as the drive's
#: current limit; 12 V supply as in the SimpleFOC reaction-wheel pendulum.
GIMBAL_KT = 20.0 / (540.0 * 2.0 * math.pi / 60.0)
GIMBAL_TORQUE = 0.1500 * 9.80665 / 10.0  # 1500 g.cm [N.m]
#: NEO 550: Kv 917 rpm/V, stall 100 A at 12 V (R = 12 V / 100 A), VESC firmware cap 20 A.
NEO550_KT = kt_from_kv(917.0)

MOTOR_PRESETS: dict[str, MotorPreset] = {
    "ideal": MotorPreset(
        0.0, 0.0, 0.0, 0.0, "ideal actuator (any torque at any wheel speed; the paper runs)"
    ),
    "gimbal-gm4108": MotorPreset(
        GIMBAL_KT,
        11.1,
        12.0,
        GIMBAL_TORQUE / GIMBAL_KT,
        "GM4108H-120T-class gimbal motor, 12 V, current limit at the rated 0.147 N.m",
    ),
    "neo550-vesc": MotorPreset(
        NEO550_KT, 12.0 / 100.0, 12.0, 20.0, "NEO 550 + VESC, 12 V, 20 A firmware cap"
    ),
}
