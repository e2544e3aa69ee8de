"""The cases of the comparison: constants, :class:`~iwip_fmu.orchestration.studies.compare.cases.Case`, the claims' definitions.

``iwip-fmu compare [--out DIR] [--quick]``: STW vs DO-STW through the master, Sec. V of the paper.

Runs the STW controller alone and the disturbance-observer-based STW (DO-STW) on the same
push scenario through the fmpy master, for each gain preset that stabilises
(``paper-torque``, ``levant-acceleration``), with the paper's timing (pushes at 10 s /
20.5 s for STW, 10.5 s / 21 s for DO-STW) and with equal timing (both at 10 s / 20.5 s).
It writes:

* ``<out>/figures/fig{3,4,5}_<preset>_<timing>.png``: the paper's Figs. 3-5 with both
  variants overlaid;
* ``<out>/paper-reproduction.md``: the metrics tables, the figures, a verdict with numbers
  for each claim of Sec. V, the paper's ambiguities with the readings chosen and how the
  verdicts move when each reading is changed (sensitivity), robustness rows (model
  mismatch, encoder quantisation and noise, measurement delay) and the largest recoverable
  push per variant and preset (bisection);
* ``<out>/paper-reproduction.json``: every number of the report.

Every run is deterministic (the velocity noise is seeded), so re-running gives identical
numbers; ``--quick`` keeps the main comparison (hence the claim lines) and the figures and
trims the sensitivity, robustness and bisection parts (for tests).

Claims and their metrics (defined once here, evaluated per preset and timing):

C1 faster convergence
    settling time after each push: the time from the push start after which ``|theta1|`` stays
    below 1e-3 rad up to the end of the push window (``WINDOW`` = 9 s; "not settled" if it
    is above at the window's end). DO-STW better iff strictly shorter.
C2 fewer oscillations
    per push window, the pair (number of zero crossings of theta1 counted with a
    hysteresis of +-1e-4 rad, swing ratio = largest excursion against the push direction /
    largest excursion along it, both measured from theta1 at the push start), compared
    lexicographically; DO-STW better iff smaller.
C3 better rejection
    peak ``|theta1|`` in each push window; DO-STW better iff strictly smaller.
C4 smoother control input
    standard deviation of the per-step torque change (std of diff(tau), the smoothness
    criterion of the DFKI double-pendulum leaderboard) in each push window; DO-STW better
    iff strictly smaller.
C5 d_hat peaks at the pushes (d1_hat and d2_hat separately, DO-STW run)
    the peak of ``|d_hat|`` in [t_push, t_push + 1 s) occurs no later than 0.1 s after the
    push ends and is at least 10 times the largest ``|d_hat|`` over the quiet part of the run
    (t >= 5 s outside [t_push, t_push + 2 s)) and at least 1e-6 N.m.

A claim HOLDS when DO-STW is better at every push, DOES NOT HOLD when it is better at
none, and is MIXED otherwise (C5: holds at every push / at none / mixed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from iwip_fmu.model.controller import PRESETS, desired_trajectory_printed, sliding_variable_printed
from iwip_fmu.model.params import DEFAULT

#: The presets that stabilise the loop (README, "Gain presets").
PRESETS_COMPARED = ("paper-torque", "levant-acceleration")
#: The two controller variants compared: the STW alone and the disturbance-observer-based STW.
VARIANTS = ("STW", "DO-STW")
#: Push start times per timing and variant [s].
TIMINGS: dict[str, dict[str, tuple[float, ...]]] = {
    "paper": {"STW": (10.0, 20.5), "DO-STW": (10.5, 21.0)},
    "equal": {"STW": (10.0, 20.5), "DO-STW": (10.0, 20.5)},
}
TIMING_LABEL = {"paper": "paper timing", "equal": "equal timing"}
#: The default push (our reading: the paper gives neither magnitude nor duration).
PUSH_MAGNITUDE = 0.5  # [N.m] on plant.d1 (the pendulum body)
PUSH_DURATION = 0.05  # [s]
THETA1_0 = 0.05  # initial tilt [rad]
STOP_TIME = 30.0
STEP = 1e-3
#: Length of the per-push analysis window [s]: 9 s fits after every push of both timings.
WINDOW = 9.0
#: d_hat peak window after a push start [s], quiet-level exclusion after a push [s],
#: start of the quiet part [s], required peak/quiet ratio, allowed peak lag after the push end [s].
DHAT_PEAK_WINDOW, DHAT_EXCLUDE, DHAT_QUIET_FROM, DHAT_RATIO, DHAT_LAG = 1.0, 2.0, 5.0, 10.0, 0.1
#: Smallest d_hat peak that counts [N.m] (far above rounding, far below any push).
DHAT_FLOOR = 1e-6
#: Upright tolerance for settling [rad]; hysteresis for zero crossings [rad], [rad/s].
SETTLE_TOL, HYST_THETA1, HYST_DTHETA1 = 1e-3, 1e-4, 1e-3
#: Other settling tolerances reported for C1 (same runs) [rad].
SETTLE_TOLS_EXTRA = (5e-4, 2e-3, 5e-3)
#: Fallen: ``|theta1|`` >= pi/2 (the body horizontal).
FALL_ANGLE = math.pi / 2
#: Largest-push bisection: single push at 10 s, run to 20 s; recovered iff never fallen and
#: ``|theta1|`` < RECOVER_TOL over the last RECOVER_LAST seconds.
BISECT_PUSH_AT, BISECT_STOP, RECOVER_TOL, RECOVER_LAST = 10.0, 20.0, 0.02, 1.0
BISECT_START, BISECT_MAX = 0.5, 64.0

COLUMNS = (
    "time",
    "plant.theta1",
    "plant.dtheta1",
    "plant.dtheta2",
    "controller.tau",
    "observer.d1_hat",
    "observer.d2_hat",
    "plant.d1",
)

CLAIMS = (
    ("C1", "faster convergence"),
    ("C2", "fewer oscillations"),
    ("C3", "better rejection"),
    ("C4", "smoother control input"),
    ("C5a", "d1_hat peaks at the pushes"),
    ("C5b", "d2_hat peaks at the pushes"),
)
CLAIM_TEXT = {
    "C1": '"we can observe a faster convergence"',
    "C2": '"more oscillations are shown in case of the STW controller"',
    "C3": '"better external disturbance rejection of the proposed approach"',
    "C4": '"the control input signal of the proposed approach is more smoother"',
    "C5a": '"the effect of the punctual disturbances ... by the two peaks in the evolution of the estimated disturbances" (d1_hat)',
    "C5b": "the same, for d2_hat",
}
HOLDS, FAILS, MIXED, NA = "HOLDS", "DOES NOT HOLD", "MIXED", "NOT ASSESSABLE"

#: The paper's printed readings that the FMUs do not implement: the keyword arguments of
#: :func:`iwip_fmu.model.controller.controller_update` that inject them.
PRINTED_READINGS: dict[str, dict[str, Any]] = {
    "eq22-printed": {"desired_rate": desired_trajectory_printed},
    "eq28-printed": {"sliding": sliding_variable_printed},
}


@dataclass(frozen=True)
class Case:
    """One closed-loop run: a preset, a variant (``observer``) and everything the sensitivity varies.

    ``printed`` other than ``""`` (a key of :data:`PRINTED_READINGS`) runs the monolithic
    reference loop with a controller using the paper's printed (22) (``"eq22-printed"``)
    or (28) (``"eq28-printed"``), which the FMUs do not implement; everything else runs
    through the master.
    """

    preset: str
    observer: bool
    times: tuple[float, ...] = (10.0, 20.5)
    magnitude: float = PUSH_MAGNITUDE
    duration: float = PUSH_DURATION
    step: float = STEP
    stop_time: float = STOP_TIME
    theta1_0: float = THETA1_0
    alpha1: float | None = None
    reading: str | None = None
    model_scale: float = 1.0
    encoder_cpr: int = 0
    noise_std: float = 0.0
    seed: int = 0
    delay_steps: int = 0
    phi: float = 5.0
    printed: str = ""

    @property
    def variant(self) -> str:
        """``"DO-STW"`` with the observer's estimates used, else ``"STW"``."""
        return "DO-STW" if self.observer else "STW"

    def label(self) -> str:
        """A one-line description (the scenario's ``description``)."""
        parts = [
            self.preset,
            self.variant,
            "pushes " + "/".join(f"{t:g}" for t in self.times) + " s",
            f"{self.magnitude:g} N.m x {1e3 * self.duration:g} ms",
            f"h = {1e3 * self.step:g} ms",
        ]
        for name, default in (
            ("alpha1", None),
            ("reading", None),
            ("model_scale", 1.0),
            ("encoder_cpr", 0),
            ("noise_std", 0.0),
            ("delay_steps", 0),
            ("phi", 5.0),
            ("printed", ""),
        ):
            v = getattr(self, name)
            if v != default:
                parts.append(f"{name} = {v}")
        return ", ".join(parts)

    def scenario_dict(self) -> dict:
        """The scenario as the dict of a TOML file (``iwip_fmu.orchestration.Scenario.from_dict``)."""
        plant: dict[str, Any] = {"theta1_0": self.theta1_0}
        if self.encoder_cpr:
            plant["encoder_cpr"] = int(self.encoder_cpr)
        if self.noise_std:
            plant.update(noise_std=float(self.noise_std), seed=int(self.seed))
        if self.delay_steps:
            plant["delay_steps"] = int(self.delay_steps)
        ctrl: dict[str, Any] = {"preset": self.preset, "use_observer": bool(self.observer)}
        if self.alpha1 is not None:
            ctrl["alpha1"] = float(self.alpha1)
        if self.reading is not None:
            ctrl["reading"] = self.reading
        obs: dict[str, Any] = {"phi": float(self.phi)}
        if self.model_scale != 1.0:
            model = {
                k: v for k, v in DEFAULT.scaled(self.model_scale).as_dict().items() if k != "g"
            }
            ctrl.update(model)
            obs.update(model)
        return {
            "description": self.label(),
            "simulation": {
                "stop_time": self.stop_time,
                "step": self.step,
                "scheme": "gauss-seidel",
            },
            "plant": plant,
            "controller": ctrl,
            "observer": obs,
            "pulse": [
                {
                    "target": "plant.d1",
                    "start": t,
                    "duration": self.duration,
                    "magnitude": self.magnitude,
                }
                for t in self.times
            ],
        }


def main_case(preset: str, variant: str, timing: str, **changes) -> Case:
    """The default scenario of ``preset``/``variant`` with ``timing``'s push times."""
    obs = variant == "DO-STW"
    return replace(Case(preset, obs, TIMINGS[timing][variant]), **changes)


#: A row of the sensitivity or robustness section: (key, description, :class:`Case` changes).
Perturbation = tuple[str, str, dict]


def sensitivity_rows(quick: bool) -> list[Perturbation]:
    """The sensitivity rows; alpha1 changes are factors of the preset's alpha1."""
    v = [
        ("mag-x0.5", "push magnitude × 0.5 (0.25 N·m)", {"magnitude": 0.5 * PUSH_MAGNITUDE}),
        ("mag-x2", "push magnitude × 2 (1 N·m)", {"magnitude": 2.0 * PUSH_MAGNITUDE}),
        ("dur-20ms", "push duration 20 ms", {"duration": 0.02}),
        ("dur-100ms", "push duration 100 ms", {"duration": 0.1}),
        ("h-0.5ms", "sample time 0.5 ms", {"step": 0.5e-3}),
        ("h-2ms", "sample time 2 ms", {"step": 2e-3}),
        ("alpha1-x0.5", "α1 × 0.5 (0.05 / 0.5 s⁻¹)", {"alpha1": 0.5}),
        ("alpha1-x2", "α1 × 2 (0.2 / 2 s⁻¹)", {"alpha1": 2.0}),
        (
            "phi-x4",
            "observer gain φ × 4 (L1 = diag(20, 20); not ambiguous, probes the mechanism)",
            {"phi": 20.0},
        ),
    ]
    if quick:
        v = [x for x in v if x[0] in ("mag-x2",)]
    return v


def robustness_rows(quick: bool) -> list[Perturbation]:
    """The robustness rows (non-ideal conditions)."""
    v = [
        (
            "model+20",
            "controller and observer model +20 % (every Table I parameter but g)",
            {"model_scale": 1.2},
        ),
        ("model-20", "controller and observer model −20 %", {"model_scale": 0.8}),
        (
            "encoder-noise",
            "encoder 4096 counts/rev on both angles + velocity noise 0.002 rad/s (seed 1)",
            {"encoder_cpr": 4096, "noise_std": 0.002, "seed": 1},
        ),
        (
            "delay-1",
            "one extra step of measurement delay (plant delay_steps = 1)",
            {"delay_steps": 1},
        ),
    ]
    if quick:
        v = [x for x in v if x[0] in ("encoder-noise",)]
    return v


def perturbed_cases(preset: str, changes: dict) -> tuple[Case, ...]:
    """The equal-timing STW and DO-STW cases of one sensitivity/robustness row for ``preset``
    (an ``alpha1`` change is a factor of the preset's alpha1)."""
    ch = dict(changes)
    if "alpha1" in ch:
        ch["alpha1"] = ch["alpha1"] * PRESETS[preset].alpha1
    return tuple(main_case(preset, v, "equal", **ch) for v in VARIANTS)


def changes_of(case: Case) -> dict:
    """The fields of ``case`` that differ from the default case of its preset (times excepted)."""
    base = Case(case.preset, False)
    return {
        k: getattr(case, k)
        for k in case.__dataclass_fields__
        if k not in ("preset", "observer", "times") and getattr(case, k) != getattr(base, k)
    }
