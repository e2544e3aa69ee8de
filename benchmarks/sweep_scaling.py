"""Throughput of ``iwip-fmu sweep`` on a local Dask cluster with 1 and 2 worker processes.

    python benchmarks/sweep_scaling.py [--cases 48] [--stop-time 8] [--workers 1 2] [--repeat 2]

One run measures every worker count on the same campaign, a Monte Carlo of random pushes,
noise and delays over the variants STW and DO-STW (``--cases`` cases of ``--stop-time`` s each),
``--repeat`` times interleaved, keeping each count's best (damps transient load from other
processes). Per measurement: a fresh ``LocalCluster`` as ``iwip-fmu sweep`` makes it
(worker processes, one thread each); the FMUs written and
loaded on every worker (``Client.run``; cluster start and FMU loading are not timed); then
the campaign through :func:`iwip_fmu.orchestration.studies.sweep.run_campaign` into a fresh folder (case
expansion, FMU bundle, Dask scheduling, journal writes), timed to the last journaled case.

Prints cases/s, the speed-up and the parallel efficiency ``rate(N) / (N * rate(1))``
(target >= 85 % for 2 workers on a machine with 2 idle cores), with diagnostics: CPU time
per case (the case's thread CPU time on its worker), the workers' busy fraction (sum of case
wall times / (N x elapsed); the rest is Dask and journal overhead), the coordinator's CPU
share (scheduler, client and journal run in this process) and the load average (other
processes sharing the cores lower the efficiency without any overhead of the sweep).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from iwip_fmu.orchestration.ensure import ensure_fmus  # noqa: E402
from iwip_fmu.orchestration.studies.sweep import (
    bundle_master,
    campaign_from_dict,
    fmu_bundle,
    make_client,
    run_campaign,
)  # noqa: E402


def campaign(n_cases: int, stop_time: float):
    samples = max(1, n_cases // 2)
    d = {
        "description": "sweep scaling benchmark",
        "base": "paper_dostw",
        "seed": 99,
        "samples": samples,
        "success_hold": 0.5,
        "scenario": {
            "simulation": {"stop_time": stop_time},
            "pulse": [{"target": "plant.d1", "start": 1.0, "duration": 0.05, "magnitude": 2.0}],
        },
        "variant": [
            {"name": "STW", "overrides": {"controller.use_observer": False}},
            {"name": "DO-STW", "overrides": {"controller.use_observer": True}},
        ],
        "axis": [
            {"name": "push.magnitude", "dist": "uniform", "low": 0.5, "high": 8.0},
            {"name": "plant.noise_std", "dist": "uniform", "low": 0.0, "high": 0.1},
            {"name": "plant.delay_steps", "dist": "choice", "values": [0, 10, 20, 40]},
        ],
    }
    return campaign_from_dict(d, source="sweep_scaling.toml", base_dir=Path.cwd())


def _warm(bundle):
    bundle_master(bundle)
    return os.getpid()


def measure(camp, n_workers: int, root: Path) -> dict:
    """cases/s, seconds, CPU s per case and worker utilisation on a fresh LocalCluster of ``n_workers``."""
    client, cluster = make_client(n_workers)  # the cluster `iwip-fmu sweep --workers N` makes
    try:
        client.run(_warm, fmu_bundle())  # FMUs written and loaded on every worker: not timed
        last = [0.0]
        t0, c0 = time.perf_counter(), time.process_time()
        res = run_campaign(
            camp,
            root / f"w{n_workers}",
            client=client,
            figures=False,
            progress=False,
            on_result=lambda row: last.__setitem__(0, time.perf_counter()),
        )
        dt = last[0] - t0
        coord = (
            time.process_time() - c0
        )  # scheduler + client + journal (+ table, small), this process
        assert res.complete and len(res.ran) == camp.n_cases, (len(res.ran), res.missing)
        failed = int((res.table["status"] != "ok").sum())
        if failed:
            print(f"  warning: {failed} failed cases", file=sys.stderr)
        t = res.table
        return {
            "rate": camp.n_cases / dt,
            "time": dt,
            "cpu": float(t["cpu_time"].mean()),
            "wall": float(t["wall_time"].mean()),
            "util": float(t["wall_time"].sum()) / (n_workers * dt),
            "coord": coord / dt,
        }
    finally:
        client.close()
        cluster.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=48)
    ap.add_argument(
        "--stop-time",
        type=float,
        default=8.0,
        help="simulated seconds per case (the shipped campaigns use 6-8 s)",
    )
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument(
        "--repeat",
        type=int,
        default=2,
        help="measure every worker count this many times (interleaved); keep the best",
    )
    args = ap.parse_args(argv)
    ensure_fmus()
    camp = campaign(args.cases, args.stop_time)
    print(
        f"campaign: {camp.n_cases} cases x {args.stop_time:g} s simulated ({round(args.stop_time / 1e-3)} steps); "
        f"{os.cpu_count()} CPUs, load average before {os.getloadavg()[0]:.2f}"
    )
    rates = {}
    with tempfile.TemporaryDirectory(prefix="iwip-sweep-bench-") as tmp:
        for r in range(max(1, args.repeat)):
            for n in args.workers:
                m = measure(camp, n, Path(tmp) / f"r{r}")
                if n not in rates or m["rate"] > rates[n]["rate"]:
                    rates[n] = m
                print(
                    f"  {n} worker(s): {camp.n_cases} cases in {m['time']:.2f} s = {m['rate']:.2f} cases/s; per case "
                    f"{m['wall']:.3f} s wall, {m['cpu']:.3f} s CPU; workers busy {m['util']:.1%} of the time; "
                    f"coordinator {m['coord']:.1%} of a core "
                    f"(load average {os.getloadavg()[0]:.2f})",
                    flush=True,
                )
    print(
        "best of "
        + str(max(1, args.repeat))
        + ": "
        + ", ".join(f"{n} worker(s) {m['rate']:.2f} cases/s" for n, m in rates.items())
    )
    base = rates.get(1)
    if base:
        for n, m in rates.items():
            if n > 1:
                print(
                    f"speed-up {n} workers: {m['rate'] / base['rate']:.2f}x, parallel efficiency "
                    f"{m['rate'] / (n * base['rate']):.1%} (target >= 85 %); "
                    f"CPU per case {m['cpu'] / base['cpu']:.2f}x the 1-worker value"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
