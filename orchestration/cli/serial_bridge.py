"""``iwip-fmu serial-bridge``: relay the gateway's UDP datagrams to a bench on a serial link and back."""

from __future__ import annotations

import argparse

from iwip_fmu.gateway.serial_bridge import serve_serial_bridge


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``iwip-fmu serial-bridge``."""
    p.add_argument(
        "--serial",
        required=True,
        help="the board: a serial device (e.g. /dev/ttyACM0, raw mode), tcp:HOST:PORT or unix:PATH",
    )
    p.add_argument(
        "--udp-port",
        type=int,
        default=47800,
        help="UDP port the gateway FMU talks to (0 = any free one; see the 'ready' line)",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--baud", type=int, default=115200, help="serial device speed (default 115200)")
    p.add_argument(
        "--ready-timeout",
        type=float,
        default=10.0,
        help="seconds to wait for the board's ready line (default 10)",
    )
    p.add_argument(
        "--stats", default=None, help="also write the bridge's counts as JSON to this file"
    )


def run(args: argparse.Namespace) -> int:
    """Run the bridge until SIGTERM/SIGINT; exit code 0."""
    return serve_serial_bridge(
        args.serial,
        udp_port=args.udp_port,
        host=args.host,
        baud=args.baud,
        ready_timeout=args.ready_timeout,
        stats=args.stats,
    )
