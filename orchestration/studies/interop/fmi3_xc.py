"""``iwip-fmu crosscheck --fmi-version 3``: the cross-check of :mod:`.crosscheck` on FMI 3.0 FMUs.

The same scenario, SSP 1.0 file (``ssc:Real`` connectors, one parameter set) and pushes as
the FMI 2.0 cross-check, with the FMU files replaced by their FMI 3.0 variants
(:mod:`iwip_fmu.export.fmi3`; same names): the iwip-fmu master runs them (Jacobi) and ecos
(CLI, a native process, and ecospy in-process) runs the SSP; every signal is compared with
the master within the tolerance.

libcosim (libcosimpy 0.0.6) has no FMI 3.0 importer (libcosim issue #741); libcosimpy does
not check the NULL it then gets and crashes in ``add_local_slave``. :func:`libcosim_guard`
therefore reports ``"FMI 3.0 not supported by libcosim"`` from the FMUs' modelDescriptions
before any libcosim call. fmu-manipulation-toolbox's container is not run on FMI 3.0 FMUs
here (not verified).
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

from iwip_fmu.export.fmi3 import build_fmus3, fmi_version
from iwip_fmu.errors import IwipError
from iwip_fmu.orchestration.master import run_scenario
from iwip_fmu.orchestration.scenario import load_scenario
from iwip_fmu.orchestration.ssp import SSD_PATH, read_ssd

from .crosscheck import (
    DEFAULT_SCENARIO,
    EXTRA_SIGNALS,
    SIGNALS,
    TOL,
    CrosscheckReport,
    ToolResult,
    compare,
    make_scenario_ssp,
    run_ecos_cli,
    run_ecospy,
    scenario_actions,
    scenario_start_values,
)

#: the tools of the FMI 3.0 cross-check (libcosim is reported, never called)
TOOLS3 = ("ecos", "ecospy", "libcosim")
#: what is reported for libcosim
LIBCOSIM_FMI3 = "FMI 3.0 not supported by libcosim"


def libcosim_guard(fmus: list[Path]) -> str | None:
    """:data:`LIBCOSIM_FMI3` (naming the FMUs) if any of ``fmus`` is FMI 3.0, else None.

    Reads only the modelDescriptions: libcosimpy 0.0.6 segfaults on an FMI 3.0 FMU.
    """
    three = [p.name for p in fmus if fmi_version(p).startswith("3.")]
    if three:
        return f"{LIBCOSIM_FMI3} ({', '.join(three)}: libcosim issue #741; not called)"
    return None


def stage_fmus3(fmu_dir: Path | None, dest: Path) -> list[Path]:
    """The SSD's FMUs as FMI 3.0 files in ``dest``: copied from ``fmu_dir`` or built there."""
    names = [Path(c.source).name for c in read_ssd(SSD_PATH).components.values()]
    if fmu_dir is None:
        print(f"iwip-fmu crosscheck: building the FMI 3.0 FMUs into {dest} ...", file=sys.stderr)
        build_fmus3(dest, [n[:-4] for n in names])
    else:
        src = Path(fmu_dir)
        missing = [n for n in names if not (src / n).is_file()]
        if missing:
            raise IwipError(f"{src}: missing {', '.join(missing)}")
        for n in names:
            shutil.copyfile(src / n, dest / n)
    out = [dest / n for n in names]
    wrong = [p.name for p in out if not fmi_version(p).startswith("3.")]
    if wrong:
        raise IwipError(
            f"--fmi-version 3: {', '.join(wrong)} in {fmu_dir} are not FMI 3.0 FMUs "
            "(iwip-fmu build --fmi-version 3)"
        )
    return out


def crosscheck3(
    scenario: str = DEFAULT_SCENARIO,
    out: Path | None = None,
    fmu_dir: Path | None = None,
    tools: tuple[str, ...] = TOOLS3,
    tol: float = TOL,
    parallel: bool = True,
    step: float | None = None,
) -> CrosscheckReport:
    """The scenario (Jacobi) on FMI 3.0 FMUs in the master, ecos and ecospy; libcosim reported unsupported."""
    unknown = [t for t in tools if t not in TOOLS3]
    if unknown:
        raise IwipError(
            f"--fmi-version 3: unknown tool(s) {', '.join(unknown)}; known: {', '.join(TOOLS3)}"
        )
    out = Path(out or "out/crosscheck-fmi3").resolve()
    fmus = out / "fmus"
    fmus.mkdir(parents=True, exist_ok=True)
    files = stage_fmus3(fmu_dir, fmus)
    sc = replace(load_scenario(scenario), scheme="jacobi")
    if step is not None:
        sc = replace(sc, step=step)
    t0 = time.perf_counter()
    ref = run_scenario(sc, out_dir=out / "master", fmu_dir=fmus)
    wall = time.perf_counter() - t0
    signals = [s for s in SIGNALS + EXTRA_SIGNALS if s in ref.results]
    values = scenario_start_values(sc, fmus)
    actions = scenario_actions(sc)
    _, folder, set_name = make_scenario_ssp(sc, fmus, out, values)
    results: dict[str, ToolResult] = {}
    for tool in tools:
        if tool == "ecos":
            results[tool] = run_ecos_cli(
                folder, set_name, sc, actions, out / "ecos", parallel=parallel
            )
        elif tool == "ecospy":
            results[tool] = run_ecospy(folder, set_name, sc, actions, signals)
        else:
            note = libcosim_guard(files)
            results[tool] = ToolResult("libcosim", "-", False, note=note or "not run")
    diffs = {
        t: compare(ref.results, r.data, signals, printed=(t == "ecos"))
        for t, r in results.items()
        if r.ok
    }
    failures = 0
    for t, r in results.items():
        if t == "libcosim" and not r.ok:
            continue  # reported, not counted: no FMI 3.0 in libcosim
        if not r.ok:
            failures += len(SIGNALS)
            continue
        failures += sum(1 for s in SIGNALS if s in diffs[t] and not diffs[t][s]["max_abs"] <= tol)
    rep = CrosscheckReport(
        f"{sc.name} (FMI 3.0)", sc.n_steps, sc.step, wall, results, diffs, tol, failures
    )
    (out / "crosscheck.json").write_text(json.dumps(rep.as_dict(), indent=2) + "\n")
    return rep
