"""``iwip-fmu compare``: STW vs DO-STW, the paper's figures and claim verdicts."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ..ensure import ensure_fmus
from ..studies.compare import CompareConfig, run_compare_study, verdict_lines, write_report
from ..studies.compare.foreign import Foreign


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``iwip-fmu compare``."""
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder for paper-reproduction.md/.json and figures/ (default: out/compare/)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="main comparison and figures in full, reduced sensitivity/robustness/bisection (for tests)",
    )
    p.add_argument(
        "--fmu-dir",
        type=Path,
        default=None,
        help="folder holding the FMUs (default: fmus/build/, built if missing)",
    )
    p.add_argument(
        "--jobs",
        "-j",
        type=int,
        default=None,
        help="worker processes for the sensitivity/robustness/bisection runs (default: min(2, CPUs)); "
        "the numbers do not depend on it",
    )
    p.add_argument(
        "--controller",
        type=Path,
        default=None,
        metavar="PATH.fmu",
        help="the third column: this controller FMU in the controller's place (inputs theta1, "
        "dtheta1, dtheta2, d1_hat, d2_hat, output tau; checked before any run) instead of the "
        "LQR baseline built from iwip_fmu/native/lqr",
    )
    p.add_argument(
        "--label", default=None, help="name of the third column (default: LQR, or the FMU's stem)"
    )
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing but errors")


def run(args: argparse.Namespace) -> int:
    """Run the comparison and write the report; return 0."""
    ensure_fmus(None, args.fmu_dir, command="compare")
    out = args.out if args.out is not None else Path("out") / "compare"
    log = None if args.quiet else (lambda s: print(f"iwip-fmu compare: {s}", file=sys.stderr))
    jobs = args.jobs if args.jobs is not None else min(2, os.cpu_count() or 1)
    ctrl = getattr(args, "controller", None)
    label = getattr(args, "label", None) or (ctrl.stem if ctrl is not None else "LQR")
    cfg = CompareConfig(
        quick=args.quick, fmu_dir=args.fmu_dir, jobs=max(1, jobs), foreign=Foreign(ctrl, label)
    )
    data = run_compare_study(cfg, log=log)
    report, figs = write_report(data, out)
    if not args.quiet:
        for ln in verdict_lines(report.read_text()):
            print(ln.split(" — ")[0].replace("**", ""))
        print(
            f"report: {report} ({len(figs)} figures in {out / 'figures'}); {data['n_runs']} runs in {data['run_time']:.1f} s"
        )
    return 0
