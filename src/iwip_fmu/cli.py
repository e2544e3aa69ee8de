"""The ``iwip-fmu`` command line: one entry point, one subcommand per library function.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``; the exit code is the number of problems where that fits.
Errors derived from :class:`iwip_fmu.params.IwipError` (and ``OSError``) print one line,
never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__
from .params import IwipError

#: subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "build": ("iwip_fmu.build", "build the FMUs into a folder (default fmus/build/)"),
    "validate": ("iwip_fmu.build", "validate built FMUs; exit code = number of problems"),
    "run": ("orchestration.cli", "run a co-simulation scenario through the fmpy master"),
    "sweep": ("orchestration.sweep", "run a robustness campaign (sweep / Monte Carlo of scenarios) on Dask"),
    "crosscheck": ("iwip_fmu.interop.crosscheck", "paper scenario in the fmpy master, ecos and libcosim; exit code = signals over tolerance"),
    "bench": ("iwip_fmu.gateway.bench", "serve the plant over the IWGP/1 gateway protocol (virtual test bench)"),
    "compare": ("orchestration.compare", "STW vs DO-STW through the master: paper Figs. 3-5, claim verdicts, report (docs/paper-reproduction.md)"),
}


def create_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every registered subcommand."""
    parser = argparse.ArgumentParser(prog="iwip-fmu", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module, help_) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        mod = importlib.import_module(module)
        getattr(mod, f"add_{name}_arguments")(p)
        p.set_defaults(_run=getattr(mod, f"run_{name}"))
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``iwip-fmu``; returns the process exit code."""
    args = create_parser().parse_args(argv)
    try:
        return int(args._run(args))
    except (IwipError, OSError) as e:
        print(f"iwip-fmu {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"iwip-fmu {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
