"""Orchestration of the IWIP FMUs: SSP wiring, the fmpy master, scenarios, results.

Public API::

    from iwip_fmu.orchestration import load_scenario, Scenario, run_scenario, Master
    sc = load_scenario("paper_dostw")                 # a path or a shipped scenario name
    res = run_scenario(sc, out_dir="out/x")            # -> RunResult(.results, .metrics, .out_dir)
    sc2 = Scenario.from_dict({...}, source="sweep #3")  # scenarios built in code (sweeps)
    m = Master()                                       # load/check the FMUs once ...
    for s in many: m.run(s)                            # ... and run many times (fresh instances)

``run_scenario`` caches one :class:`master.Master` per (SSD, FMU folder) per process.
"""

if (
    __name__ != "iwip_fmu.orchestration"
):  # the folder imported as a top-level package (cwd = repo root)
    raise ImportError(
        f"this is the package iwip_fmu.orchestration, imported here as {__name__!r}: "
        "import iwip_fmu.orchestration (pip install -e . puts it on the path)"
    )

from .master import CosimError, FmuLoadError, Master, RunResult, get_master, run_scenario
from .metrics import compute_metrics
from .scenario import SCENARIO_DIR, Change, Scenario, ScenarioError, list_scenarios, load_scenario
from .ssp import SSD_PATH, SspError, pack_ssp, read_ssd, write_ssp_folder

__all__ = [
    "Change",
    "CosimError",
    "FmuLoadError",
    "Master",
    "RunResult",
    "SCENARIO_DIR",
    "SSD_PATH",
    "Scenario",
    "ScenarioError",
    "SspError",
    "compute_metrics",
    "get_master",
    "list_scenarios",
    "load_scenario",
    "pack_ssp",
    "read_ssd",
    "run_scenario",
    "write_ssp_folder",
]
