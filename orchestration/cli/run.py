"""``iwip-fmu run SCENARIO [--out DIR] [--fmu-dir DIR]``: run a scenario through the fmpy master.

SCENARIO is a path to a TOML file or the name of a shipped scenario
(``orchestration/scenarios/``). Set-up runs one way: the SSD is read once, the scenario is
checked against its FMUs' declaration tables, missing FMUs are built
(``iwip_fmu.export.builder``), then the master loads the FMUs, checks them and runs.
Writes ``results.csv``, ``metrics.json`` and ``figure.png`` into ``--out``
(default ``out/<scenario name>/`` in the current folder). Errors are :class:`iwip_fmu.errors.IwipError`
subclasses, printed as one line by ``iwip_fmu.orchestration.cli``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from iwip_fmu.errors import IwipError

from ..ensure import ensure_fmus
from ..master import RECORDERS, STEPPERS, get_master, make_pacer
from ..scenario import (
    list_scenarios,
    load_scenario,
    scenario_path,
    scenario_system,
    static_interface,
)
from ..ssp import SSD_PATH, read_ssd


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``iwip-fmu run``."""
    p.add_argument(
        "scenario",
        help=f"scenario TOML file or shipped scenario name ({', '.join(list_scenarios())})",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default: out/<scenario name>/)"
    )
    p.add_argument(
        "--fmu-dir",
        type=Path,
        default=None,
        help="folder holding the FMUs named in the SSD's resources/ (default: fmus/build/; built if missing)",
    )
    p.add_argument(
        "--ssd",
        type=Path,
        default=None,
        help="system structure (.ssd, folder or .ssp; default: the scenario's or orchestration/SystemStructure.ssd)",
    )
    p.add_argument(
        "--scheme",
        choices=("gauss-seidel", "jacobi"),
        default=None,
        help="override the scenario's coupling scheme",
    )
    p.add_argument("--no-figure", action="store_true", help="do not write figure.png")
    p.add_argument(
        "--realtime",
        nargs="?",
        type=float,
        const=1.0,
        default=None,
        metavar="RTF",
        help="pace the loop to wall time at real-time factor RTF (default 1.0; absolute deadlines, "
        "lateness statistics in metrics.json)",
    )
    p.add_argument(
        "--stepper",
        choices=STEPPERS,
        default="auto",
        help="step loop: native (compiled at install), python (generated step; same results) or auto "
        "(native if built, else python with a warning); recorded in metrics.json",
    )
    p.add_argument(
        "--recorder",
        choices=RECORDERS,
        default="auto",
        help="who formats results.csv: inline (this process), process (a child process on another core), "
        "auto (the child when a core is idle) or none (no results.csv); recorded in metrics.json",
    )
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")


def run(args: argparse.Namespace) -> int:
    """Run the scenario; return 0 (errors raise IwipError)."""
    path = scenario_path(args.scenario)
    system = read_ssd(args.ssd or scenario_system(path) or SSD_PATH)  # parse -> system: once
    sc = load_scenario(path, interface=static_interface(system))
    if args.scheme:
        sc = replace(sc, scheme=args.scheme)
    ensure_fmus(system, args.fmu_dir, command="run")  # build, before anything loads an FMU
    out = args.out if args.out is not None else Path("out") / sc.name
    progress = sys.stderr.isatty() and sc.n_steps >= 5000
    rt = getattr(args, "realtime", None)
    if rt is not None and not rt > 0.0:
        raise IwipError(f"--realtime: the real-time factor must be > 0, got {rt!r}")
    res = get_master(system, args.fmu_dir).run(  # the master loads and checks the FMUs
        sc,
        out_dir=out,
        progress=progress,
        figure=not args.no_figure,
        pacer=make_pacer(rt, sc.step),
        stepper=args.stepper,
        recorder=args.recorder,
        keep_results=False,  # rows stream to results.csv: memory independent of the run length
    )
    if not args.quiet:
        m = res.metrics
        st = m.get("settling_time")
        print(
            f"{sc.name}: {sc.n_steps} steps ({sc.scheme}) in {res.wall_time:.2f} s "
            f"({res.us_per_step:.1f} us/step, real-time factor {sc.stop_time / max(res.wall_time, 1e-12):.1f}); "
            f"final |theta1| = {m['final_abs_theta1']:.3g} rad ({'upright' if m['upright'] else 'NOT upright'}), "
            f"settling time {'-' if st is None else f'{st:.3f} s'}, peak |tau| = {m.get('tau_peak_abs', float('nan')):.3g} N.m"
        )
        if res.pacing is not None:
            pc = res.pacing
            print(
                f"pacing at RTF {pc['rtf']:g}: lateness mean {pc['mean_s'] * 1e6:.1f} us, p99 {pc['p99_s'] * 1e6:.1f} us, "
                f"max {pc['max_s'] * 1e6:.1f} us; missed {pc['missed']} of {pc['steps']} deadlines "
                f"({100.0 * pc['met_fraction']:.2f} % met)"
            )
        files = (
            ("results.csv, " if res.recorder != "none" else "")
            + "metrics.json"
            + ("" if args.no_figure else ", figure.png")
        )
        print(f"results: {res.out_dir}/{files} (stepper {res.stepper}, recorder {res.recorder})")
    return 0
