"""The whole comparison: the main runs and claim verdicts, the printed readings, then the
sensitivity, robustness and bisection runs (in worker processes with ``jobs > 1``).

:func:`run_compare_study` returns the report data that :func:`~iwip_fmu.orchestration.studies.compare.report.write_report` writes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .actuator import run_actuator_study
from .cases import (
    PRESETS_COMPARED,
    PRINTED_READINGS,
    TIMINGS,
    VARIANTS,
    changes_of,
    main_case,
    perturbed_cases,
    robustness_rows,
    sensitivity_rows,
)
from .claims import claim_verdicts
from .foreign import Foreign, precheck, run_foreign_study
from .foreign_report import foreign_verdicts
from .pool import Task, WorkerPool, run_task
from .runner import Runner, RunOutcome


@dataclass
class CompareConfig:
    """What :func:`run_compare_study` runs; ``quick`` trims everything but the main comparison."""

    quick: bool = False
    fmu_dir: Path | None = None
    figures: bool = True
    jobs: int = 1
    #: the actuator section (:mod:`~iwip_fmu.orchestration.studies.compare.actuator`; its runs are not counted in ``n_runs``)
    actuator: bool = True
    #: the third controller (:mod:`~iwip_fmu.orchestration.studies.compare.foreign`; default the LQR baseline; None: no third column;
    #: its runs are not counted in ``n_runs``)
    foreign: Foreign | None = field(default_factory=Foreign)


def study_plan(quick: bool) -> list[tuple[str, str, str, Task]]:
    """(section, row key, preset (or ""), task) for everything after the main comparison."""
    plan: list[tuple[str, str, str, Task]] = []
    for section, rows in (
        ("sensitivity", sensitivity_rows(quick)),
        ("robustness", robustness_rows(quick)),
    ):
        for key, _desc, changes in rows:
            for preset in PRESETS_COMPARED:
                plan.append((section, key, preset, ("cases", perturbed_cases(preset, changes))))
    iters = 2 if quick else 7
    for preset in PRESETS_COMPARED:
        for variant in VARIANTS:
            plan.append(
                ("bisection", f"{preset}|{variant}", "", ("bisect", preset, variant, iters))
            )
    return plan


def _main_comparison(runner: Runner, data: dict, say) -> dict[tuple[str, str, str], RunOutcome]:
    outcomes: dict[tuple[str, str, str], RunOutcome] = {}
    for preset in PRESETS_COMPARED:
        for timing in TIMINGS:
            for variant in VARIANTS:
                o = runner.run(main_case(preset, variant, timing), keep=True)
                outcomes[(preset, timing, variant)] = o
                data["main"][f"{preset}|{timing}|{variant}"] = {
                    "case": asdict(o.case),
                    "metrics": o.metrics,
                }
            v = claim_verdicts(
                outcomes[(preset, timing, "STW")].metrics,
                outcomes[(preset, timing, "DO-STW")].metrics,
            )
            data["claims"][f"{preset}|{timing}"] = v
        say(f"main comparison: {preset} done")
    return outcomes


def _ambiguities(runner: Runner) -> dict[str, Any]:
    """The readings that cannot be run as a comparison because the loop falls with them."""
    amb: dict[str, Any] = {}
    for preset in PRESETS_COMPARED:
        for variant in VARIANTS:
            for printed in PRINTED_READINGS:
                o = runner.run(main_case(preset, variant, "equal", printed=printed))
                amb[f"{printed}|{preset}|{variant}"] = {"fell_at": o.metrics.get("fell_at")}
    for variant in VARIANTS:
        o = runner.run(
            main_case(
                "paper-torque", variant, "equal", reading="acceleration", stop_time=5.0, times=()
            )
        )
        amb[f"printed-gains-acceleration|{variant}"] = {
            "fell_at": o.metrics.get("fell_at"),
            "error": o.error,
            "peak_abs_theta1": o.metrics.get("peak_abs_theta1"),
        }
    return amb


def run_compare_study(cfg: CompareConfig, log: Callable[[str], None] | None = None) -> dict:
    """Run everything and return the report data (:func:`~iwip_fmu.orchestration.studies.compare.report.write_report` writes it).

    With ``cfg.jobs > 1`` the sensitivity, robustness and bisection runs go to that many
    worker processes (:class:`~iwip_fmu.orchestration.studies.compare.pool.WorkerPool`) while this process runs the main
    comparison; every run is independent and deterministic, so the numbers do not depend
    on ``jobs``. ``data["_outcomes"]`` holds the main runs' arrays (for the figures).
    """
    t_start = time.perf_counter()
    say = log or (lambda s: None)
    if cfg.foreign is not None:
        precheck(cfg.foreign, cfg.fmu_dir)  # a wrong interface stops here, before any run
    runner = Runner(cfg.fmu_dir)
    plan = study_plan(cfg.quick)
    data: dict[str, Any] = {
        "quick": cfg.quick,
        "main": {},
        "claims": {},
        "sensitivity": {},
        "robustness": {},
        "bisection": {},
        "ambiguities": {},
    }
    with WorkerPool(cfg.jobs, cfg.fmu_dir) if cfg.jobs > 1 else nullcontext() as pool:
        futures = [pool.submit(item[3]) for item in plan] if pool is not None else None
        data["_outcomes"] = _main_comparison(runner, data, say)
        data["ambiguities"] = _ambiguities(runner)
        say("printed-equation variants done")
        if cfg.foreign is not None:  # in this process, while the workers run the plan
            mm = {
                f"{p}|{v}": data["main"][f"{p}|equal|{v}"]["metrics"]
                for p in PRESETS_COMPARED
                for v in VARIANTS
            }
            data["foreign"] = run_foreign_study(cfg.foreign, cfg.fmu_dir, cfg.quick, mm, say)
        n_runs, sim_s = runner.n_runs, runner.sim_seconds
        results = []
        for i, item in enumerate(plan):
            # serially, the tasks share the main runner (and its cache) as they always have
            results.append(
                futures[i].result() if futures is not None else run_task(runner, item[3])
            )
            say(f"{item[0]} {item[1]} {item[2]} done")
        if futures is None:
            n_runs, sim_s = runner.n_runs, runner.sim_seconds
        else:
            n_runs += sum(r[1] for r in results)
            sim_s += sum(r[2] for r in results)
    descs = {k: d for k, d, _ in sensitivity_rows(cfg.quick) + robustness_rows(cfg.quick)}
    for (section, key, preset, task), (res, _, _) in zip(plan, results):
        if section == "bisection":
            data["bisection"][key] = res
            continue
        ms = dict(zip(VARIANTS, res))
        entry = data[section].setdefault(key, {"description": descs[key]})
        c0 = task[1][0]
        entry[preset] = {
            "changes": changes_of(c0),
            "metrics": ms,
            "claims": claim_verdicts(ms["STW"], ms["DO-STW"], c0.duration),
        }
    data["n_runs"] = n_runs
    data["simulated_seconds"] = sim_s
    data["jobs"] = cfg.jobs
    if cfg.actuator:
        data["actuator"] = run_actuator_study(cfg.fmu_dir, cfg.quick, say)
    if "foreign" in data:
        foreign_verdicts(data)
    data["run_time"] = time.perf_counter() - t_start
    return data
