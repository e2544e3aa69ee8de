"""A third controller in the comparison (issue 27): any controller FMU next to STW and DO-STW.

``iwip-fmu compare`` runs a third column with the LQR baseline (``LQRController.fmu``, plain C,
built from :mod:`iwip_fmu.export.lqr` into a temporary folder) or, with ``--controller
PATH.fmu [--label NAME]``, with that FMU. The FMU takes the controller's place in a copy of the
shipped SSD (:func:`foreign_ssd`: the component's ``source`` points at the file, its connectors
are those the SSD connects: inputs ``theta1``, ``dtheta1``, ``dtheta2``, ``d1_hat``,
``d2_hat`` [rad, rad/s, rad/s, N.m, N.m], output ``tau`` [N.m]); the master checks names,
causality, type and unit before any run (:func:`check_controller`, one line naming what
differs). The FMU runs at its own parameter defaults.

Runs, all through the master with the same plant, pushes and metrics as STW and DO-STW:

* the paper's scenario at equal timing (pushes at 10 s and 20.5 s): the per-push metrics of
  C1-C4 and whether DO-STW beats the third controller on each (:func:`~iwip_fmu.orchestration.studies.compare.claims.claim_verdicts`
  with the third controller in the STW's place; C5 is about DO-STW's own estimates);
* the sensitivity and robustness rows that change the plant, the pushes or the step
  (:data:`APPLIES`); rows that change the STW's gains or the observer's inside are not applicable;
* the largest recoverable push (:func:`~iwip_fmu.orchestration.studies.compare.runner.bisect_push`, single push at 10 s);
* the motor presets of the actuator section (``SystemStructure_motor.ssd`` with the controller
  swapped, the observer fed the delivered torque): the two-push run and the largest push.
"""

from __future__ import annotations

import re
import tempfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from iwip_fmu.errors import IwipError
from iwip_fmu.export.lqr import MODEL_NAME as LQR_NAME
from iwip_fmu.export.lqr import build_lqr
from iwip_fmu.model.actuator import MOTOR_PRESETS

from ...master import FmuLoadError, Master
from ...ssp import SSD_PATH, SspError, read_ssd
from .actuator import MOTOR_SSD, MOTORS_COMPARED, ActuatorRunner, motor_summary
from .cases import BISECT_PUSH_AT, BISECT_STOP, TIMINGS, Case, robustness_rows, sensitivity_rows
from .claims import claim_verdicts
from .runner import Runner, bisect_push

#: the sensitivity/robustness rows a foreign controller is run on (the others change the STW's
#: alpha1/reading, the observer's phi or the controller/observer model, which it does not have)
APPLIES = ("mag-x0.5", "mag-x2", "dur-20ms", "dur-100ms", "h-0.5ms", "h-2ms")
APPLIES_ROBUST = ("encoder-noise", "delay-1")
#: the claims DO-STW is judged on against the third controller
CLAIMS_VS = ("C1", "C2", "C3", "C4")


class ControllerError(IwipError):
    """A controller FMU that cannot take the controller's place (one line naming what differs)."""


@dataclass(frozen=True)
class ForeignCase(Case):
    """A :class:`~iwip_fmu.orchestration.studies.compare.cases.Case` with the foreign controller (at its defaults) and a motor preset."""

    label_: str = "LQR"
    motor: str = "ideal"

    def label(self) -> str:
        return re.sub(r"^[^,]*, (STW|DO-STW)", self.label_, super().label()) + (
            f", motor {self.motor}" if self.motor != "ideal" else ""
        )

    def scenario_dict(self) -> dict:
        d = super().scenario_dict()
        d["controller"] = {}
        if self.motor != "ideal":
            d["plant"].update(MOTOR_PRESETS[self.motor].plant_options())
        return d


def foreign_ssd(fmu: Path, out_dir: Path, base: Path = SSD_PATH) -> Path:
    """``base`` with the controller's source set to ``fmu`` and, as its connectors, the ones the
    SSD connects (written as ``out_dir/<base name>``); the other components resolve as before."""
    s = read_ssd(base)
    used = {c.end_connector for c in s.connections if c.end_element == "controller"}
    used |= {c.start_connector for c in s.connections if c.start_element == "controller"}
    text = base.read_text()
    comp = re.search(r'<ssd:Component name="controller".*?</ssd:Component>', text, re.S)
    if comp is None:
        raise ControllerError(f"{base}: no component 'controller'")
    block = re.sub(
        r'source="[^"]*"', f'source="{Path(fmu).resolve().as_uri()}"', comp.group(0), count=1
    )
    for m in re.finditer(r'\s*<ssd:Connector name="([^"]+)".*?</ssd:Connector>', block, re.S):
        if m.group(1) not in used:
            block = block.replace(m.group(0), "")
    out = Path(out_dir) / base.name
    out.write_text(text.replace(comp.group(0), block))
    return out


def check_controller(fmu: Path, fmu_dir: Path | None, ssd: Path) -> Master:
    """A master on ``ssd`` (from :func:`foreign_ssd`); :class:`ControllerError` in one line
    naming what differs (a missing name, a causality, a type or a unit) or why it cannot load."""
    if not Path(fmu).is_file():
        raise ControllerError(f"--controller {fmu}: no such file")
    try:
        return Master(ssd, fmu_dir)
    except (SspError, FmuLoadError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ControllerError(f"--controller {fmu}: {msg.replace(str(ssd) + ': ', '')}") from None


@dataclass
class Foreign:
    """The third controller: its FMU and label (None: the LQR baseline, built here)."""

    fmu: Path | None = None
    label: str = "LQR"


def precheck(foreign: Foreign, fmu_dir: Path | None) -> None:
    """Refuse a controller FMU with the wrong interface (:class:`ControllerError`, one line)."""
    if foreign.fmu is None:
        return
    with tempfile.TemporaryDirectory(prefix="iwip_foreign_") as tmp:
        for base in (SSD_PATH, MOTOR_SSD):
            (Path(tmp) / base.stem).mkdir()
            check_controller(
                foreign.fmu, fmu_dir, foreign_ssd(foreign.fmu, Path(tmp) / base.stem, base)
            ).close()


def run_foreign_study(
    foreign: Foreign,
    fmu_dir: Path | None,
    quick: bool,
    main_metrics: dict[str, dict],
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run the third controller everywhere it applies; the ``data["foreign"]`` of the report.

    ``main_metrics``: ``{"preset|variant": metrics}`` of the equal-timing main runs, against
    which DO-STW's verdicts are taken.
    """
    say = log or (lambda s: None)
    with tempfile.TemporaryDirectory(prefix="iwip_foreign_") as tmp:
        fmu = Path(foreign.fmu) if foreign.fmu else build_lqr(Path(tmp), "2")
        ssd = foreign_ssd(fmu, Path(tmp))
        runner = Runner(master=check_controller(fmu, fmu_dir, ssd))
        (Path(tmp) / "motor").mkdir()
        motor_ssd = foreign_ssd(fmu, Path(tmp) / "motor", MOTOR_SSD)
        motor = ActuatorRunner(master=check_controller(fmu, fmu_dir, motor_ssd))
        out = _study(foreign, fmu, runner, motor, quick, main_metrics, say)
        for r in (runner, motor):
            r.master.close()
    return out


def _study(foreign, fmu, runner, motor, quick, main_metrics, say) -> dict[str, Any]:
    label = foreign.label
    base = ForeignCase("paper-torque", False, TIMINGS["equal"]["STW"], label_=label)
    out: dict[str, Any] = {
        "label": label,
        "fmu": LQR_NAME + ".fmu (built from iwip_fmu/native/lqr)"
        if foreign.fmu is None
        else str(fmu),
        "main": {},
        "vs": {},
        "sensitivity": {},
        "robustness": {},
        "not_applicable": [],
        "motors": {},
    }
    m = runner.run(base).metrics
    out["main"] = {"case": asdict(base), "metrics": m}
    for key, dm in main_metrics.items():
        if key.endswith("|DO-STW"):
            out["vs"][key.split("|")[0]] = _vs(m, dm)
    say(f"{label}: paper scenario done")
    for section, rows, applies in (
        ("sensitivity", sensitivity_rows(quick), APPLIES),
        ("robustness", robustness_rows(quick), APPLIES_ROBUST),
    ):
        for key, desc, changes in rows:
            if key not in applies:
                out["not_applicable"].append(key)
                continue
            out[section][key] = {
                "description": desc,
                "metrics": runner.run(replace(base, **changes)).metrics,
            }
    say(f"{label}: sensitivity and robustness done")
    iters = 2 if quick else 7
    single = replace(base, times=(BISECT_PUSH_AT,), stop_time=BISECT_STOP)
    out["bisection"] = bisect_push(runner, "", label, iters, base=single)
    for mo in MOTORS_COMPARED:
        mc = replace(base, motor=mo)
        row = motor_summary(motor.run(mc).metrics)
        if not quick:
            b = bisect_push(motor, "", label, 6, base=replace(single, motor=mo))
            row["bisection"] = {k: b.get(k) for k in ("largest_recovered", "smallest_failed")}
        out["motors"][mo] = row
    say(f"{label}: motors done")
    out["n_runs"] = runner.n_runs + motor.n_runs
    out["simulated_seconds"] = runner.sim_seconds + motor.sim_seconds
    return out


def _vs(third: dict, dostw: dict) -> dict[str, Any]:
    """Whether DO-STW beats the third controller on C1-C4 (its metrics in the STW's place)."""
    v = claim_verdicts(third, dostw)
    return {
        cid: {"verdict": v[cid]["verdict"], "per_push": v[cid]["per_push"]} for cid in CLAIMS_VS
    }
