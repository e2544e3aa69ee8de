"""``iwip-fmu build [--out DIR] [--only NAME...] [--fmi-version 2|3|both] [--closed-loop [SCENARIO]]
[--lqr]``."""

from __future__ import annotations

import argparse
from pathlib import Path

from iwip_fmu.errors import IwipError
from iwip_fmu.export.builder import DEFAULT_OUT, FMUS, build_fmus
from iwip_fmu.export.lqr import MODEL_NAME as LQR_NAME
from iwip_fmu.export.lqr import build_lqr

from ..studies.interop.container import (
    CLOSED_LOOP_NAME,
    build_closed_loop,
    closed_loop_start_values,
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``iwip-fmu build``."""
    p.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help="output folder (default: fmus/build/ in the current folder)",
    )
    p.add_argument(
        "--only", nargs="+", metavar="NAME", choices=sorted(FMUS), help="build only these FMUs"
    )
    p.add_argument(
        "--fmi-version",
        choices=("2", "3", "both"),
        default="2",
        help="FMI 2.0 (default), FMI 3.0 (pythonfmu3, docs/fmi3.md) or both, into the sub-folders "
        "fmi2/ and fmi3/ of --out (same file names)",
    )
    p.add_argument(
        "--closed-loop",
        nargs="?",
        const="",
        default=None,
        metavar="SCENARIO",
        help="also write IWIPClosedLoop.fmu: plant, controller and observer in one container FMU "
        "(fmpy's container_fmu, wired as the SSD; FMI 2.0 or 3.0 as --fmi-version, into each folder); "
        "with SCENARIO (name or .toml) the start values "
        "of its Jacobi run are baked in, else only the observer's tau_lag = 1",
    )

    p.add_argument(
        "--lqr",
        action="store_true",
        help="also build LQRController.fmu, the linear state-feedback baseline in plain C "
        "(iwip_fmu/native/lqr; needs a C compiler; docs/lqr.md), FMI 2.0 or 3.0 as --fmi-version",
    )


def run(args: argparse.Namespace) -> int:
    """Build the FMUs (and the closed loop) and print one line per file written."""
    version = getattr(args, "fmi_version", "2")
    if version == "both":
        targets = [("2", Path(args.out) / "fmi2"), ("3", Path(args.out) / "fmi3")]
    else:
        targets = [(version, Path(args.out))]
    for v, out in targets:
        built = build_fmus(out, args.only, fmi_version=int(v))
        for name, path in built.items():
            print(f"{name}: {path}")
        if getattr(args, "lqr", False):
            print(f"{LQR_NAME}: {build_lqr(out, v)}")
    for v, out in (
        targets if args.closed_loop is not None else ()
    ):  # one container per version folder
        try:
            values, step = closed_loop_start_values(args.closed_loop or None, out)
            path = build_closed_loop(out, out / CLOSED_LOOP_NAME, step, values, fmi_version=v)
        except IwipError:
            raise
        except Exception as e:  # a missing component FMU (--only), fmpy's container builder
            raise IwipError(f"--closed-loop: {type(e).__name__}: {e}") from None
        print(f"IWIPClosedLoop: {path}")
    return 0
