"""The actuator section of the comparison (issue 14): the paper's claims on a real motor.

For each motor preset of ``iwip_fmu.model.actuator.MOTOR_PRESETS`` other than ``ideal``
and each variant (STW, DO-STW), with the printed gains (``paper-torque``) and the
equal-timing pushes, on ``orchestration/SystemStructure_motor.ssd`` (the observer is fed the
delivered torque ``plant.tau_m``, the controller's anti-windup input is wired):

* the largest recoverable push (:func:`~iwip_fmu.orchestration.studies.compare.runner.bisect_push`, single push at 10 s);
* peak ``|θ̇2|``, the fraction of the steps in which the delivered torque differs from the
  command (saturated), the wheel rate at 30 s (drift) and the claim verdicts, from the
  30 s two-push run;
* the same with ``anti_windup = true``;
* DO-STW with the observer fed the commanded torque (the shipped SSD): ``d̂2`` then
  estimates the actuator's shortfall ``tau_m - tau``, and the controller adds it to the
  command (``beta`` of (10) subtracts ``d2_hat``).

The ``ideal`` rows are the main comparison's and the bisection section's numbers (the
motor SSD with the ideal actuator is the shipped loop bit for bit, ``tests/test_actuator_fmu.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from iwip_fmu.model.actuator import MOTOR_PRESETS

from ...master import CosimError, get_master
from ...master.snapshot import branches_of
from ...scenario import Scenario
from ...ssp import SSD_PATH
from .cases import (
    BISECT_PUSH_AT,
    BISECT_STOP,
    CLAIMS,
    COLUMNS,
    FAILS,
    HOLDS,
    MIXED,
    NA,
    VARIANTS,
    Case,
    main_case,
)
from .claims import claim_verdicts
from .fmt import num, table
from .metrics import run_metrics
from .runner import Runner, RunOutcome, bisect_push, error_time

#: The SSD variant with the delivered torque fed back.
MOTOR_SSD = SSD_PATH.with_name("SystemStructure_motor.ssd")
#: The motors compared with the ideal actuator, and the gain preset (the printed gains).
MOTORS_COMPARED = ("gimbal-gm4108", "neo550-vesc")
GAINS = "paper-torque"
#: A step counts as saturated when ``|tau (held) - tau_m|`` exceeds this [N.m per N.m of command, plus 1 N.m].
SAT_TOL = 1e-9
#: Row configurations: key -> (SSD "motor" or "shipped", anti_windup, label).
CONFIGS: dict[str, tuple[str, bool, str]] = {
    "delivered": ("motor", False, "observer fed τm, no anti-windup"),
    "anti-windup": ("motor", True, "observer fed τm, anti-windup on"),
    "commanded": ("shipped", False, "observer fed the command τ (shipped SSD), no anti-windup"),
}


@dataclass(frozen=True)
class MotorCase(Case):
    """A :class:`~iwip_fmu.orchestration.studies.compare.cases.Case` with a motor preset and the controller's anti-windup switch."""

    motor: str = "ideal"
    anti_windup: bool = False

    def label(self) -> str:
        return (
            super().label()
            + f", motor {self.motor}"
            + (", anti-windup" if self.anti_windup else "")
        )

    def scenario_dict(self) -> dict:
        d = super().scenario_dict()
        d["plant"].update(MOTOR_PRESETS[self.motor].plant_options())
        d["controller"]["anti_windup"] = bool(self.anti_windup)
        return d


def actuator_metrics(res: dict[str, np.ndarray]) -> dict:
    """``saturated_fraction``: share of the steps whose delivered torque (``plant.tau_m``, row k)
    differs from the command held over that step (``controller.tau``, row k - 1)."""
    tm = res.get("plant.tau_m")
    if tm is None or tm.size < 2:
        return {"saturated_fraction": None}
    tau = res["controller.tau"][:-1]
    sat = np.abs(tau - tm[1:]) > SAT_TOL * (1.0 + np.abs(tau))
    return {"saturated_fraction": float(np.mean(sat))}


class ActuatorRunner(Runner):
    """A :class:`~iwip_fmu.orchestration.studies.compare.runner.Runner` that also records ``plant.tau_m`` and adds :func:`actuator_metrics`."""

    def _run(self, case: Case, keep: bool) -> RunOutcome:
        self.n_runs += 1
        self.sim_seconds += case.stop_time
        d = case.scenario_dict()
        d["output"] = {"extra": ["plant.tau_m"]}
        sc = Scenario.from_dict(d, source=f"compare: {case.label()}", interface=self.interface)
        try:
            res = (
                branches_of(self.master).run(sc, out_dir=None, progress=False, figure=False).results
            )
        except CosimError as e:  # non-finite outputs count as a fall at the failing time
            err = str(e)
            return RunOutcome(
                case, None, {"fell_at": error_time(err), "error": err, "recovered": False}, err
            )
        res = {k: np.asarray(res[k]) for k in COLUMNS + ("plant.tau_m",) if k in res}
        m = run_metrics(res, case)
        m.update(actuator_metrics(res))
        return RunOutcome(case, res if keep else None, m)


def motor_summary(m: dict) -> dict:
    """The actuator row of one run's metrics (fall, wheel rate, saturation, peaks)."""
    keys = (
        "fell_at",
        "peak_abs_dtheta2",
        "final_dtheta2",
        "saturated_fraction",
        "tau_peak_abs",
        "error",
    )
    out = {k: m.get(k) for k in keys}
    pushes = m.get("pushes") or []
    out["peak_abs_d2_hat"] = max((p.get("peak_abs_d2_hat") or 0.0 for p in pushes), default=None)
    return out


def run_actuator_study(
    fmu_dir: Path | None, quick: bool, log: Callable[[str], None] | None = None
) -> dict:
    """Run the actuator section: ``{"rows": {motor|config|variant: {...}}, "claims": {motor|config: ...}, ...}``."""
    say = log or (lambda s: None)
    runners = {
        "motor": ActuatorRunner(master=get_master(MOTOR_SSD, fmu_dir)),
        "shipped": ActuatorRunner(master=get_master(None, fmu_dir)),
    }
    iters = 2 if quick else 6
    out: dict[str, Any] = {
        "gains": GAINS,
        "motors": {},
        "rows": {},
        "claims": {},
        "iterations": iters,
    }
    for motor in MOTORS_COMPARED:
        out["motors"][motor] = {
            **asdict(MOTOR_PRESETS[motor]),
            "torque_limit": MOTOR_PRESETS[motor].torque_limit,
            "free_speed": MOTOR_PRESETS[motor].free_speed,
        }
        for key, (ssd, aw, _label) in CONFIGS.items():
            variants = ("DO-STW",) if key == "commanded" else VARIANTS
            ms = {}
            for variant in variants:
                c = main_case(GAINS, variant, "equal")
                case = MotorCase(**{**asdict(c), "motor": motor, "anti_windup": aw})
                o = runners[ssd].run(case)
                ms[variant] = o.metrics
                row = motor_summary(o.metrics)
                if not (quick and key != "delivered"):
                    base = MotorCase(
                        GAINS,
                        variant == "DO-STW",
                        (BISECT_PUSH_AT,),
                        stop_time=BISECT_STOP,
                        motor=motor,
                        anti_windup=aw,
                    )
                    b = bisect_push(runners[ssd], GAINS, variant, iters, base=base)
                    nopush = runners[ssd].run(replace(base, times=()))
                    row["bisection"] = {
                        "largest_recovered": b["largest_recovered"],
                        "smallest_failed": b["smallest_failed"],
                        "at_largest": b.get("at_largest"),
                        "no_push_fell_at": nopush.metrics.get("fell_at"),
                        "no_push_recovered": nopush.metrics.get("recovered"),
                    }
                out["rows"][f"{motor}|{key}|{variant}"] = row
            if len(ms) == 2:
                out["claims"][f"{motor}|{key}"] = claim_verdicts(ms["STW"], ms["DO-STW"])
            say(f"actuator {motor} {key} done")
    out["n_runs"] = sum(r.n_runs for r in runners.values())
    out["simulated_seconds"] = sum(r.sim_seconds for r in runners.values())
    return out


_SHORT = {HOLDS: "holds", FAILS: "no", MIXED: "mixed", NA: "n/a"}


def actuator_verdict_rows(text: str) -> list[str]:
    """The verdict rows of the actuator section of a report (compared by the report test)."""
    lines, inside = [], False
    for ln in text.splitlines():
        if ln.startswith("## "):
            inside = ln.startswith("## Actuator")
        elif inside and ln.startswith("| verdicts ·"):
            lines.append(ln)
    return lines


def motor_verdict_rows(a: dict) -> list[str]:
    """The verdict table rows of the motors (``data["actuator"]``), as Markdown lines."""
    rows = [
        [f"verdicts · {key.split('|')[0]}", CONFIGS[key.split("|")[1]][2]]
        + [_SHORT[v[c]["verdict"]] for c, _ in CLAIMS]
        for key, v in a["claims"].items()
    ]
    return ["| " + " | ".join(r) + " |" for r in rows]


def _bis(b: dict | None) -> str:
    if not b:
        return "—"
    if b["largest_recovered"] == 0.0 and b.get("no_push_recovered") is False:
        return (
            f"0 (falls without a push at t = {num(b['no_push_fell_at'])} s)"
            if b.get("no_push_fell_at") is not None
            else "0 (does not settle without a push)"
        )
    return num(b["largest_recovered"])


def actuator_lines(data: dict) -> list[str]:
    """The report's actuator section (Markdown lines) from ``data["actuator"]`` and the ideal runs."""
    a = data["actuator"]
    L = [
        "## Actuator: the claims on a current-controlled DC motor",
        "",
        "The runs above deliver any torque at any wheel speed. Here the plant's motor model (`docs/actuator.md`: the "
        "command asks for i* = τ/kt, the drive delivers i = clamp(i*, i_lo, i_hi) with the current limit and the back-EMF "
        "voltage limit (±V_max − kt·θ̇2)/R) runs with two presets from published data; the paper's own bench motor is not "
        f"given, so **ideal** stays the default of every section above. Gains `{a['gains']}`, equal timing, "
        "`orchestration/SystemStructure_motor.ssd` (observer fed the delivered torque τm) unless the row says otherwise. "
        f"{a['n_runs']} further runs ({a['simulated_seconds']:g} simulated seconds), not counted in the header.",
        "",
    ]
    rows = []
    for motor, m in a["motors"].items():
        rows.append(
            [
                motor,
                num(m["kt"]),
                num(m["R"]),
                num(m["V_max"]),
                num(m["I_max"]),
                num(m["torque_limit"], 3),
                num(m["free_speed"]),
            ]
        )
    L += table(
        [
            "motor",
            "kt [N·m/A]",
            "R [Ω]",
            "V_max [V]",
            "I_max [A]",
            "torque at rest [N·m]",
            "free speed V/kt [rad/s]",
        ],
        rows,
    ) + [""]
    L += [
        "Largest recoverable push (single 50 ms push on the body at 10 s, run to 20 s, as in *Largest recoverable push*; "
        f"{a['iterations']} bisection steps), and from the 30 s two-push run (pushes 0.5 N·m at 10 s and 20.5 s): peak |θ̇2|, "
        "the fraction of steps with the delivered torque below the command (saturated), θ̇2 at 30 s (drift), peak |d̂2|:",
        "",
    ]
    rows = []
    for variant in VARIANTS:
        b = data["bisection"].get(f"{a['gains']}|{variant}", {})
        m = data["main"][f"{a['gains']}|equal|{variant}"]["metrics"]
        rows.append(
            [
                "ideal",
                "(main comparison)",
                variant,
                num(b.get("largest_recovered")),
                num((b.get("at_largest") or {}).get("peak_abs_dtheta2")),
                num(m["peak_abs_dtheta2"]),
                "0",
                num(m["final_dtheta2"]),
                num(max(p.get("peak_abs_d2_hat") or 0.0 for p in m["pushes"])),
                "—",
            ]
        )
    for key, r in a["rows"].items():
        motor, cfg, variant = key.split("|")
        b = r.get("bisection")
        at = (b or {}).get("at_largest") or {}
        rows.append(
            [
                motor,
                CONFIGS[cfg][2],
                variant,
                _bis(b),
                num(at.get("peak_abs_dtheta2")),
                num(r["peak_abs_dtheta2"]),
                num(r["saturated_fraction"], 3),
                num(r["final_dtheta2"]),
                num(r["peak_abs_d2_hat"]),
                "—" if r["fell_at"] is None else f"falls at {num(r['fell_at'])} s",
            ]
        )
    L += table(
        [
            "motor",
            "configuration",
            "scheme",
            "largest recovered push [N·m]",
            "peak \\|θ̇2\\| there [rad/s]",
            "peak \\|θ̇2\\| 30 s run [rad/s]",
            "saturated fraction",
            "θ̇2 at 30 s [rad/s]",
            "peak \\|d̂2\\| [N·m]",
            "30 s run",
        ],
        rows,
    ) + [""]
    L += ["Claim verdicts (DO-STW vs STW, equal timing; NOT ASSESSABLE when a scheme falls):", ""]
    rows = [
        ["verdicts · ideal", "(main comparison)"]
        + [_SHORT[data["claims"][f"{a['gains']}|equal"][c]["verdict"]] for c, _ in CLAIMS]
    ]
    L += table(["", "configuration"] + [c for c, _ in CLAIMS], rows) + motor_verdict_rows(a) + [""]
    L += _reading(data) + [""]
    return L


def _reading(data: dict) -> list[str]:
    """Sentences drawn from the numbers (each conditional on what they show)."""
    a = data["actuator"]
    L = []
    for motor, m in a["motors"].items():
        d = a["rows"].get(f"{motor}|delivered|DO-STW", {})
        s = a["rows"].get(f"{motor}|delivered|STW", {})
        if d.get("fell_at") is not None and s.get("fell_at") is not None:
            L.append(
                f"- **{motor}**: both schemes fall in the two-push run (STW at {num(s['fell_at'])} s, DO-STW at "
                f"{num(d['fell_at'])} s): the motor gives at most {num(m['torque_limit'], 3)} N·m and "
                f"the wheel cannot turn faster than {num(m['free_speed'])} rad/s, against a gravity torque "
                "m0·g·sin(0.05 rad) = 0.11 N·m at the initial tilt; the paper's gains need more."
            )
        else:
            L.append(
                f"- **{motor}**: the wheel's peak rate in the two-push run is {num(d.get('peak_abs_dtheta2'))} rad/s "
                f"(DO-STW; free speed {num(m['free_speed'])} rad/s), the torque is saturated in "
                f"{num(100 * (d.get('saturated_fraction') or 0.0), 3)} % of the steps, and θ̇2 at 30 s is "
                f"{num(d.get('final_dtheta2'))} rad/s."
            )
        falls = d.get("fell_at") is not None
        c = a["rows"].get(f"{motor}|commanded|DO-STW")
        if c is not None:
            L.append(
                f"  Observer fed the command instead of τm: peak |d̂2| {num(c['peak_abs_d2_hat'])} N·m (fed τm: "
                f"{num(d.get('peak_abs_d2_hat'))} N·m): d̂2 then estimates the shortfall τm − τ, which β (10) "
                "subtracts from the next command, i.e. the command grows by the torque the motor could not "
                "deliver"
                + (
                    f"; largest recovered push {_bis(c.get('bisection'))} N·m vs "
                    f"{_bis(d.get('bisection'))} N·m fed τm."
                    if c.get("bisection") and not falls
                    else "."
                )
            )
        w = a["rows"].get(f"{motor}|anti-windup|DO-STW")
        if w is not None and w.get("bisection") and d.get("bisection") and not falls:
            L.append(
                f"  Anti-windup (conditional integration): largest recovered push {_bis(w['bisection'])} N·m "
                f"(without: {_bis(d['bisection'])} N·m) for DO-STW."
            )
    return L
