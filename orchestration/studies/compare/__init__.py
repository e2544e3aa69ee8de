"""STW vs DO-STW through the master, Sec. V of the paper (``iwip-fmu compare``).

The claims, their metrics and the verdict rule are defined in :mod:`.cases`. Modules:
:mod:`.cases` (constants, :class:`cases.Case`), :mod:`.runner` (one case through the master or
the reference loop; the bisection), :mod:`.metrics` (per-push metrics), :mod:`.claims`
(verdicts), :mod:`.study` (the whole comparison), :mod:`.pool` (worker processes),
:mod:`.report` (Markdown and JSON), :mod:`.figures` (Figs. 3-5), :mod:`.fmt` (formatting).

Quick use::

    from iwip_fmu.orchestration.studies.compare import CompareConfig, run_compare_study, write_report
    data = run_compare_study(CompareConfig(quick=True))
    report, figures = write_report(data, "out/compare")
"""

from .cases import (
    CLAIM_TEXT,
    CLAIMS,
    FAILS,
    HOLDS,
    MIXED,
    NA,
    PRESETS_COMPARED,
    PRINTED_READINGS,
    TIMING_LABEL,
    TIMINGS,
    VARIANTS,
    Case,
    main_case,
    perturbed_cases,
    robustness_rows,
    sensitivity_rows,
)
from .claims import better, c1_tolerance_rows, claim_verdicts, verdict_of
from .figures import plot_figures
from .metrics import hysteresis_crossings, in_window, run_metrics
from .pool import WorkerPool, run_task
from .report import claim_line, render_report, verdict_lines, write_report
from .runner import Runner, RunOutcome, bisect_push, error_time, printed_results
from .study import CompareConfig, run_compare_study, study_plan

__all__ = [
    "CLAIM_TEXT",
    "CLAIMS",
    "FAILS",
    "HOLDS",
    "MIXED",
    "NA",
    "PRESETS_COMPARED",
    "PRINTED_READINGS",
    "TIMING_LABEL",
    "TIMINGS",
    "VARIANTS",
    "Case",
    "main_case",
    "perturbed_cases",
    "robustness_rows",
    "sensitivity_rows",
    "better",
    "c1_tolerance_rows",
    "claim_verdicts",
    "verdict_of",
    "plot_figures",
    "hysteresis_crossings",
    "in_window",
    "run_metrics",
    "WorkerPool",
    "run_task",
    "claim_line",
    "render_report",
    "verdict_lines",
    "write_report",
    "RunOutcome",
    "Runner",
    "bisect_push",
    "error_time",
    "printed_results",
    "CompareConfig",
    "run_compare_study",
    "study_plan",
]
