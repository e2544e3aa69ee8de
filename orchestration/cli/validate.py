"""``iwip-fmu validate [DIR]``: the problems of every FMU in a folder; exit code = their number (capped at 100)."""
from __future__ import annotations

import argparse
from pathlib import Path

from iwip_fmu.build.fmus import DEFAULT_OUT, validate_fmus


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``iwip-fmu validate``."""
    p.add_argument("dir", nargs="?", type=Path, default=DEFAULT_OUT, help="folder of .fmu files (default: fmus/build/ in the current folder)")


def run(args: argparse.Namespace) -> int:
    """Print the problems per FMU; returns their total number (at most 100, so it never wraps)."""
    results = validate_fmus(args.dir)
    if not results:
        print(f"no .fmu files in {args.dir}")
        return 1
    total = 0
    for name, problems in results.items():
        total += len(problems)
        print(f"{name}: {len(problems)} problem(s)")
        for pr in problems:
            print(f"  - {pr}")
    return min(total, 100)
