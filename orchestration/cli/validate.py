"""``iwip-fmu validate [DIR]``: fmpy's validation, ``fmutool -check`` and the FMI state-machine probes of every FMU.

Exit code = the number of problems of the FMUs, capped at :data:`MAX_EXIT` so that it never wraps
modulo 256. A checker that is not installed is one ``skipped: ...`` line, not a problem of the FMUs;
with ``--strict`` each missing checker counts as one error (for CI).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from iwip_fmu.errors import IwipError
from iwip_fmu.export.builder import DEFAULT_OUT
from iwip_fmu.export.validate import CHECKS, missing_checkers, skipped_checks, validate_fmus

_PREFIX = {"fmpy": "fmpy:", "fmutool": "fmutool:", "probes": "probe ", "shaping": "shaping:"}
#: the largest exit code (an exit status is taken modulo 256)
MAX_EXIT = 100


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``iwip-fmu validate``."""
    p.add_argument(
        "dir",
        nargs="?",
        type=Path,
        default=DEFAULT_OUT,
        help="folder of .fmu files (default: fmus/build/ in the current folder)",
    )
    p.add_argument(
        "--checks",
        default=",".join(CHECKS),
        help=f"comma-separated subset of {','.join(CHECKS)} (default: all)",
    )
    p.add_argument(
        "--strict",
        action="store_true",
        help="a checker that is not installed is an error (default: reported as skipped)",
    )


def run(args: argparse.Namespace) -> int:
    """Print per FMU the problems of each judge; returns their total number (at most :data:`MAX_EXIT`)."""
    checks = tuple(c.strip() for c in args.checks.split(",") if c.strip())
    bad = [c for c in checks if c not in CHECKS]
    if bad or not checks:
        raise IwipError(
            f"--checks: unknown check(s) {', '.join(bad) or '(none given)'}; known: {', '.join(CHECKS)}"
        )
    missing = missing_checkers(checks)
    results = validate_fmus(args.dir, checks)
    if not results:
        print(f"no .fmu files in {args.dir}")
        return 1
    total = 0
    for name, why in missing.items():
        if getattr(args, "strict", False):
            print(f"error: checker {name} could not run (--strict): {why}")
            total += 1
        else:
            print(f"skipped: {name} ({why}); the FMUs were judged without it")
    for name, why in skipped_checks(args.dir, checks).items():
        print(f"skipped: {name} ({why})")
    for name, problems in results.items():
        total += len(problems)
        counts = ", ".join(
            f"{c} {sum(1 for p in problems if p.startswith(_PREFIX[c]))}" for c in checks
        )
        print(f"{name}: {len(problems)} problem(s) ({counts})")
        for pr in problems:
            print(f"  - {pr}")
    return min(total, MAX_EXIT)
