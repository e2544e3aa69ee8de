"""Robustness campaigns on Dask: grid sweeps and Monte Carlo over scenarios (``iwip-fmu sweep``).

A campaign (TOML, ``orchestration/campaigns/``; format and semantics in docs/campaigns.md)
expands a base scenario into cases, run once per controller variant (STW, DO-STW, ...) by
the fmpy master on a Dask cluster or serially in-process; results are one table (Parquet +
CSV), one row per case, a summary and figures. Modules: :mod:`~iwip_fmu.orchestration.studies.sweep.campaign` (model, parsing),
:mod:`~iwip_fmu.orchestration.studies.sweep.targets`, :mod:`~iwip_fmu.orchestration.studies.sweep.journal`, :mod:`~iwip_fmu.orchestration.studies.sweep.runner`, :mod:`~iwip_fmu.orchestration.studies.sweep.summary`, :mod:`~iwip_fmu.orchestration.studies.sweep.figures`; the FMUs
for the workers come from :mod:`iwip_fmu.orchestration.master.bundle` (shared with compare).

    camp = load_campaign("smoke")
    res = run_campaign(camp, "out/sweeps/smoke", workers=2)   # -> SweepResult(.table, ...)
"""

from ...master.bundle import bundle_master, fmu_bundle, materialize_bundle
from .campaign import (
    CAMPAIGN_DIR,
    DERIVED_COLUMNS,
    DISTRIBUTIONS,
    ID_COLUMNS,
    RESULT_COLUMNS,
    Axis,
    Campaign,
    Case,
    Variant,
    campaign_from_dict,
    campaign_path,
    list_campaigns,
    load_campaign,
)
from .figures import write_figures
from .journal import journal_path, out_lock, read_journal, write_entry
from .runner import SweepResult, last_event_time, make_client, run_campaign, run_case, success_of
from .summary import (
    bin_column,
    build_table,
    largest_recoverable,
    pav_nonincreasing,
    recoverable_push,
    summarize,
    write_summary,
)
from .targets import CampaignError, apply_target, base_value, default_start, target_kind

__all__ = [
    "Axis",
    "CAMPAIGN_DIR",
    "Campaign",
    "CampaignError",
    "Case",
    "DERIVED_COLUMNS",
    "DISTRIBUTIONS",
    "ID_COLUMNS",
    "RESULT_COLUMNS",
    "SweepResult",
    "Variant",
    "apply_target",
    "base_value",
    "bin_column",
    "build_table",
    "bundle_master",
    "campaign_from_dict",
    "campaign_path",
    "default_start",
    "fmu_bundle",
    "journal_path",
    "largest_recoverable",
    "last_event_time",
    "list_campaigns",
    "load_campaign",
    "make_client",
    "materialize_bundle",
    "out_lock",
    "pav_nonincreasing",
    "read_journal",
    "recoverable_push",
    "run_campaign",
    "run_case",
    "success_of",
    "summarize",
    "target_kind",
    "write_entry",
    "write_figures",
    "write_summary",
]
