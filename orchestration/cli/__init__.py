"""The ``iwip-fmu`` command line: one entry point, one thin module per subcommand.

Each subcommand is the module ``iwip_fmu.orchestration.cli.<name>`` with
``add_arguments(parser)`` and ``run(args) -> int``, calling one library function; only the
module of the command given is imported. The exit code is the number of problems where that
fits. Every :class:`iwip_fmu.errors.IwipError` (and ``OSError``) prints one line, never a
traceback; so does any other exception, as an internal error.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from iwip_fmu import __version__
from iwip_fmu.errors import IwipError

#: subcommand -> one-line help
SUBCOMMANDS: dict[str, str] = {
    "build": "build the FMUs into a folder (default fmus/build/)",
    "validate": "validate built FMUs; exit code = number of problems",
    "run": "run a co-simulation scenario through the fmpy master",
    "sweep": "run a robustness campaign (sweep / Monte Carlo of scenarios) on Dask",
    "crosscheck": "paper scenario in the fmpy master, ecos and libcosim; exit code = signals over tolerance",
    "bench": "serve the plant over the gateway protocol (virtual test bench)",
    "compare": "STW vs DO-STW through the master: paper Figs. 3-5, claim verdicts, report",
    "doctor": "can this machine run the FMUs (platforms, Python, glibc); exit code = number of problems",
    "serial-bridge": "relay the gateway's UDP datagrams to a bench on a serial link (a board) and back",
}


def _command_of(argv: list[str]) -> str | None:
    for a in argv:
        if a in SUBCOMMANDS:
            return a
        if not a.startswith("-"):
            return None
    return None


def create_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser; the arguments of ``command`` only (of every subcommand if None)."""
    parser = argparse.ArgumentParser(prog="iwip-fmu", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, help_ in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if command is None or name == command:
            mod = importlib.import_module(f"{__name__}.{name.replace('-', '_')}")
            mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``iwip-fmu``; returns the process exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _command_of(argv)
    try:
        parser = create_parser(command or "")
    except Exception as e:  # a broken or missing optional dependency of that command
        print(
            f"iwip-fmu {command}: error: cannot load the command: {type(e).__name__}: {e}",
            file=sys.stderr,
        )
        return 1
    args = parser.parse_args(argv)
    try:
        return int(args._run(args))
    except (IwipError, OSError) as e:
        print(f"iwip-fmu {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"iwip-fmu {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # never a traceback: one line naming the internal error
        print(f"iwip-fmu {args.command}: internal error: {type(e).__name__}: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
