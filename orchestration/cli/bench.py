"""``iwip-fmu bench``: the virtual test bench, the plant served over the gateway protocol on UDP."""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

from iwip_fmu.errors import ParameterError
from iwip_fmu.gateway import protocol as P
from iwip_fmu.gateway.bench import BenchConfig, serve_bench
from iwip_fmu.gateway.plantcfg import PLANT_OPTIONS, X0_NAMES, plant_from_config
from iwip_fmu.model.params import PARAM_INFO
from iwip_fmu.model.plant import PlantConfig


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``iwip-fmu bench``."""
    p.add_argument(
        "--key-file", required=True, help="shared key file (64 hex digits, mode 0600); never logged"
    )
    p.add_argument(
        "--gen-key",
        action="store_true",
        help="first write a new random key to --key-file (mode 0600; refuses an existing file)",
    )
    p.add_argument(
        "--force", action="store_true", help="with --gen-key: replace an existing key file"
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument(
        "--port", type=int, default=47800, help="UDP port (0 = any free one; see the 'ready' line)"
    )
    p.add_argument(
        "--mode",
        choices=("any", "lockstep", "realtime"),
        default="any",
        help="modes the bench offers (the client's HELLO chooses)",
    )
    p.add_argument(
        "--ignore-config",
        action="store_true",
        help="ignore the plant configuration in HELLO and use the flags below (as a real bench must)",
    )
    g = p.add_argument_group("plant (defaults: core defaults, Table I)")
    for name, (unit, desc) in PARAM_INFO.items():
        g.add_argument(
            f"--{name}", dest=f"p_{name}", type=float, default=None, help=f"{desc} [{unit}]"
        )
    for name in X0_NAMES:
        g.add_argument(
            f"--{name.replace('_', '-')}", dest=name, type=float, default=0.0, help="initial state"
        )
    for name, t in PLANT_OPTIONS.items():
        g.add_argument(
            f"--{name.replace('_', '-')}", dest=name, type=t, default=getattr(PlantConfig(), name)
        )
    g = p.add_argument_group("safety and timing")
    g.add_argument(
        "--tau-limit",
        type=float,
        default=5.0,
        help="torque clamp [N.m], 0 = none, at most 1000 (default 5)",
    )
    g.add_argument(
        "--max-step",
        type=float,
        default=1.0,
        help="largest COMMAND step h [s], at most 1 (default 1)",
    )
    g.add_argument(
        "--watchdog",
        type=float,
        default=20.0,
        help="real time: no command for this long → torque 0 [ms]",
    )
    g.add_argument(
        "--period",
        type=float,
        default=1.0,
        help="real-time clock period [ms], 0.1 .. 1000 (default 1)",
    )
    g.add_argument(
        "--session-timeout", type=float, default=60.0, help="idle session expiry [s] (default 60)"
    )
    g = p.add_argument_group("fault injection")
    g.add_argument(
        "--drop", type=float, default=0.0, help="probability of dropping each datagram, both ways"
    )
    g.add_argument("--latency", type=float, default=0.0, help="added reply latency [ms]")
    g.add_argument("--jitter", type=float, default=0.0, help="uniform reply jitter +- [ms]")
    g.add_argument("--fault-seed", type=int, default=0, help="seed of drops and jitter")
    g.add_argument(
        "--stop-after", type=float, default=math.inf, help="stop answering at this bench time [s]"
    )
    g.add_argument(
        "--crash-after",
        type=float,
        default=math.inf,
        help="exit at once, without answering or logging counts, at this bench time [s] (a dying bench)",
    )
    g.add_argument(
        "--exit-after", type=float, default=math.inf, help="exit after this wall time [s]"
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        help="run the bench under SCHED_FIFO at this priority (Linux, best effort; 0 = off)",
    )
    p.add_argument("--stats", default=None, help="also write the exit counts as JSON to this file")


def bench_config_from_args(args: argparse.Namespace) -> BenchConfig:
    """Translate parsed arguments into a validated :class:`~iwip_fmu.gateway.bench.BenchConfig` (writes/reads the key file).

    Every option is checked before the key file is touched: a refused ``--host`` or ``--port``
    with ``--gen-key`` writes no key.
    """
    if args.force and not args.gen_key:
        raise ParameterError("--force only goes with --gen-key")
    checked = _config(args, key=bytes(32))  # raises on a bad option, before any file is written
    if args.gen_key:
        P.write_key(args.key_file, force=args.force)
    return replace(checked, key=P.load_key(args.key_file))


def _config(args: argparse.Namespace, key: bytes) -> BenchConfig:
    own = {k: getattr(args, f"p_{k}") for k in PARAM_INFO if getattr(args, f"p_{k}") is not None}
    own.update({k: getattr(args, k) for k in PLANT_OPTIONS})
    own.update({k: getattr(args, k) for k in X0_NAMES})
    pc, x0 = plant_from_config(own)
    modes = {
        "any": (P.Mode.LOCKSTEP, P.Mode.REALTIME),
        "lockstep": (P.Mode.LOCKSTEP,),
        "realtime": (P.Mode.REALTIME,),
    }[args.mode]
    return BenchConfig(
        key=key,
        host=args.host,
        port=args.port,
        modes=modes,
        plant=pc,
        x0=x0,
        accept_config=not args.ignore_config,
        tau_limit=args.tau_limit,
        max_step=args.max_step,
        watchdog=args.watchdog / 1000.0,
        period=args.period / 1000.0,
        session_timeout=args.session_timeout,
        drop=args.drop,
        latency=args.latency,
        jitter=args.jitter,
        fault_seed=args.fault_seed,
        stop_after=args.stop_after,
        crash_after=args.crash_after,
        exit_after=args.exit_after,
    ).validated()


def run(args: argparse.Namespace) -> int:
    """Run the bench until SIGTERM/SIGINT; log the counts; exit code 0."""
    serve_bench(bench_config_from_args(args), rt_priority=args.rt_priority, stats=args.stats)
    return 0
