"""``iwip-fmu crosscheck``: the paper scenario in the fmpy master, ecos, libcosim and fmucontainer.

Exit code = the number of (tool, signal) pairs over the tolerance; ``--fmi-files DIR`` writes
the FMI Cross-Check files instead (exit code 0).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from iwip_fmu.errors import IwipError

from ..studies.interop.crosscheck import (
    DEFAULT_SCENARIO,
    TOL,
    TOOLS,
    TOOLS_BY_VERSION,
    crosscheck,
    format_report,
)
from ..studies.interop.fmi_xc import write_cross_check_files


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``iwip-fmu crosscheck``."""
    p.add_argument(
        "--out",
        type=Path,
        default=Path("out/crosscheck"),
        help="output folder (default out/crosscheck/)",
    )
    p.add_argument(
        "--fmu-dir",
        type=Path,
        default=None,
        help="built FMUs (default fmus/build/, built if missing)",
    )
    p.add_argument(
        "--scenario", default=None, help=f"scenario (default {DEFAULT_SCENARIO}); run with Jacobi"
    )
    p.add_argument(
        "--step",
        type=float,
        default=None,
        metavar="SECONDS",
        help="communication step of every run (default: the scenario's, 1 ms for the paper scenario)",
    )
    p.add_argument(
        "--tools", default=",".join(TOOLS), help=f"comma-separated subset of {','.join(TOOLS)}"
    )
    p.add_argument(
        "--tol",
        type=float,
        default=TOL,
        help=f"tolerance on the max abs difference (default {TOL:g})",
    )
    p.add_argument("--no-parallel", action="store_true", help="run ecos with --noParallel")
    p.add_argument(
        "--fmi-version",
        choices=("2", "3"),
        default="2",
        help="FMI version of the FMUs (default 2); 3: the FMI 3.0 variants (built if --fmu-dir is not "
        f"given) in the master, ecos and ecospy, libcosim reported unsupported (tools {','.join(TOOLS_BY_VERSION[3])})",
    )
    p.add_argument(
        "--fmi-files",
        type=Path,
        default=None,
        metavar="DIR",
        help="only write the FMI Cross-Check files (<Model>_ref.csv/_ref.opt/_in.csv) into DIR; "
        "they are at every FMU's defaults, so --scenario and --step do not apply",
    )


def run(args: argparse.Namespace) -> int:
    """Run the cross-check (or write the FMI Cross-Check files); returns the signals over tolerance."""
    if args.fmi_files is not None:
        given = [
            o for o, v in (("--scenario", args.scenario), ("--step", args.step)) if v is not None
        ]
        if given:
            raise IwipError(
                f"--fmi-files cannot take {' or '.join(given)}: the FMI Cross-Check files are the FMUs "
                "alone at their default start values (a _ref.opt carries no start values)"
            )

        for p in write_cross_check_files(args.fmi_files, fmu_dir=args.fmu_dir):
            print(p)
        return 0
    tools = tuple(t.strip() for t in args.tools.split(",") if t.strip())
    version = int(getattr(args, "fmi_version", "2"))
    if version == 3 and args.tools == ",".join(TOOLS):
        tools = TOOLS_BY_VERSION[3]
    unknown = [t for t in tools if t not in TOOLS]
    if version == 2 and (unknown or not tools):
        raise IwipError(
            f"--tools: unknown tool(s) {', '.join(unknown) or '(none given)'}; known: {', '.join(TOOLS)}"
        )
    rep = crosscheck(
        args.scenario or DEFAULT_SCENARIO,
        args.out,
        args.fmu_dir,
        tools,
        args.tol,
        parallel=not args.no_parallel,
        step=args.step,
        fmi_version=version,
    )
    print(format_report(rep))
    return min(rep.failures, 100)
