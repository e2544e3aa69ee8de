"""``iwip-fmu doctor [FMU...]``: can this machine run the FMUs; exit code = the number of problems (capped at 100)."""

from __future__ import annotations

import argparse
from pathlib import Path

from iwip_fmu.export.builder import DEFAULT_OUT
from iwip_fmu.export.doctor import doctor


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``iwip-fmu doctor``."""
    p.add_argument(
        "fmus",
        nargs="*",
        type=Path,
        metavar="FMU",
        help="FMU files or folders of them (default: the .fmu files in fmus/build/ in the current folder)",
    )


def run(args: argparse.Namespace) -> int:
    """Print the machine's and each FMU's report (docs/portability.md); returns the number of problems."""
    paths: list[Path] = []
    for p in args.fmus or [DEFAULT_OUT]:
        paths += sorted(p.glob("*.fmu")) if p.is_dir() else [p]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"no such FMU: {', '.join(map(str, missing))}")
    lines, problems = doctor(paths)
    if not paths:
        lines.append(f"no FMUs given and none in {args.fmus[0] if args.fmus else DEFAULT_OUT}")
    print("\n".join(lines))
    return min(problems, 100)
