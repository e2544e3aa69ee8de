"""Combine the coverage data of a test run (main process and every Python child), print it, enforce the floors.

Used by scripts/test.sh after ``coverage run -m pytest``:

    python3 scripts/coverage_check.py [--fail-under TOTAL] [--module-floor PCT]

Prints coverage's per-module table and the total line coverage of the library: every ``.py``
under ``src/iwip_fmu/`` and ``orchestration/`` (a module no test imported counts with 0 %, since
the ``include`` patterns of [tool.coverage.run] only report what was imported), the FMU slave
scripts in ``fmus/`` excepted (they run inside the FMUs under their own names). Exits 1 when the
total is below ``--fail-under`` or a module is below ``--module-floor`` (each named), 0 otherwise.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import coverage

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = (ROOT / "src" / "iwip_fmu", ROOT / "orchestration")


def library_files() -> list[Path]:
    return sorted(p for d in LIBRARY for p in d.rglob("*.py") if "__pycache__" not in p.parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fail-under", type=float, default=None, help="least total line coverage [%%]")
    ap.add_argument(
        "--module-floor", type=float, default=None, help="least line coverage of every module [%%]"
    )
    ap.add_argument(
        "--exempt",
        action="append",
        default=[],
        metavar="PATH",
        help="a module the module floor does not apply to (still counted in the total)",
    )
    args = ap.parse_args(argv)
    cov = coverage.Coverage()
    cov.combine(keep=False)
    cov.save()
    cov.load()
    cov.report(show_missing=False, skip_empty=True, file=sys.stdout)
    n_stmt = n_run = 0
    per: list[tuple[float, str]] = []
    never = []
    measured = {str(Path(f).resolve()) for f in cov.get_data().measured_files()}
    for path in library_files():
        _f, statements, _excl, missing, _fmt = cov.analysis2(str(path))
        if not statements:
            continue
        n_stmt += len(statements)
        n_run += len(statements) - len(missing)
        rel = str(path.relative_to(ROOT))
        per.append((100.0 * (len(statements) - len(missing)) / len(statements), rel))
        if str(path.resolve()) not in measured:
            never.append(rel)
    total = 100.0 * n_run / n_stmt if n_stmt else 0.0
    for rel in never:
        print(f"coverage: {rel}: never imported by the tests (0 %)")
    print(
        f"coverage: total {total:.1f} % of {n_stmt} library lines (src/iwip_fmu, orchestration; main process, "
        f"Python subprocesses, the library inside the FMUs); lowest module {min(per)[0]:.1f} % ({min(per)[1]})"
    )
    bad = False
    if args.fail_under is not None and total < args.fail_under:
        print(f"coverage: total {total:.1f} % is below the floor {args.fail_under:g} %")
        bad = True
    if args.module_floor is not None:
        for pct, rel in sorted(per):
            if pct < args.module_floor and rel not in args.exempt:
                print(
                    f"coverage: {rel}: {pct:.1f} % is below the module floor {args.module_floor:g} %"
                )
                bad = True
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
