"""Combine the coverage data of a test run (main process and every Python child), print it, enforce the floors.

Used by scripts/test.sh after ``coverage run -m pytest``:

    python3 scripts/coverage_check.py [--fail-under TOTAL] [--module-floor PCT]

Prints the per-module table and the total line coverage of the library (``iwip_fmu``, with
``iwip_fmu.orchestration``); exits 1 when the total is below ``--fail-under`` or a module is
below ``--module-floor`` (each named), 0 otherwise. Without the options it only reports.
"""
from __future__ import annotations

import argparse
import sys

import coverage


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fail-under", type=float, default=None, help="least total line coverage [%%]")
    ap.add_argument("--module-floor", type=float, default=None, help="least line coverage of every module [%%]")
    args = ap.parse_args(argv)
    cov = coverage.Coverage()
    cov.combine(keep=False, quiet=True)
    cov.save()
    cov.load()
    total = cov.report(show_missing=False, skip_empty=True, file=sys.stdout)
    data = cov.get_data()
    low = []
    for path in sorted(data.measured_files()):
        if "/fmus/" in path.replace("\\", "/"):  # slave scripts: they run inside the FMUs (report omit)
            continue
        try:
            _f, statements, _excl, missing, _fmt = cov.analysis2(path)
        except coverage.exceptions.NoSource:
            continue
        if statements:
            pct = 100.0 * (len(statements) - len(missing)) / len(statements)
            if args.module_floor is not None and pct < args.module_floor:
                low.append((pct, path))
    print(f"coverage: total {total:.1f} % of library lines (main process and Python subprocesses)")
    bad = False
    if args.fail_under is not None and total < args.fail_under:
        print(f"coverage: total {total:.1f} % is below the floor {args.fail_under:g} %")
        bad = True
    for pct, path in low:
        print(f"coverage: {path}: {pct:.1f} % is below the module floor {args.module_floor:g} %")
        bad = True
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
