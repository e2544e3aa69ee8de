"""Throughput of ``iwip-fmu sweep`` on a local Dask cluster with 1 and 2 worker processes.

    python benchmarks/sweep_scaling.py [--cases 48] [--stop-time 4] [--workers 1 2]

One run measures every worker count on the same campaign: a Monte Carlo of random pushes,
noise and delays over STW and DO-STW (``--cases`` cases of ``--stop-time`` s each). Per
worker count: a fresh ``LocalCluster`` (processes, one thread each), the FMUs loaded on
every worker first (``Client.run``: cluster start and FMU loading are not timed), then the
whole campaign through :func:`orchestration.sweep.run_campaign` into a fresh folder (case
expansion, FMU bundle, Dask scheduling, journal writes; the table and figures are built
after the last case and not timed). Prints cases/s, the speed-up and the parallel efficiency
``rate(N) / (N * rate(1))`` (target >= 85 % for 2 workers on a machine with >= 2 idle cores),
and two diagnostics: the CPU time per case (thread CPU time of the case on its worker;
growing with N means the cores are shared, by the coordinator or other processes) and the
workers' busy fraction (sum of case wall times / (N x elapsed); below 100 % is Dask and
journal overhead). The load average is printed because other processes share the cores.
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from orchestration.cli import ensure_fmus  # noqa: E402
from orchestration.sweep import campaign_from_dict, fmu_bundle, materialize_bundle, run_campaign  # noqa: E402


def campaign(n_cases: int, stop_time: float):
    samples = max(1, n_cases // 2)
    d = {
        "description": "sweep scaling benchmark", "base": "paper_dostw", "seed": 99, "samples": samples,
        "success_hold": 0.5,
        "scenario": {"simulation": {"stop_time": stop_time},
                     "pulse": [{"target": "plant.d1", "start": 1.0, "duration": 0.05, "magnitude": 2.0}]},
        "scheme": [{"name": "STW", "overrides": {"controller.use_observer": False}},
                   {"name": "DO-STW", "overrides": {"controller.use_observer": True}}],
        "axis": [{"name": "push.magnitude", "dist": "uniform", "low": 0.5, "high": 8.0},
                 {"name": "plant.noise_std", "dist": "uniform", "low": 0.0, "high": 0.1},
                 {"name": "plant.delay_steps", "dist": "choice", "values": [0, 10, 20, 40]}],
    }
    return campaign_from_dict(d, source="sweep_scaling.toml", base_dir=Path.cwd())


def _warm(bundle):
    from orchestration.master import get_master

    ssd, fmu_dir = materialize_bundle(bundle)
    get_master(ssd, fmu_dir)
    return os.getpid()


def measure(camp, n_workers: int, root: Path) -> dict:
    """cases/s, seconds, CPU s per case and worker utilisation on a fresh LocalCluster of ``n_workers``."""
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    client = Client(cluster)
    try:
        client.run(_warm, fmu_bundle())  # FMUs written and loaded on every worker: not timed
        last = [0.0]
        t0 = time.perf_counter()
        res = run_campaign(camp, root / f"w{n_workers}", client=client, figures=False, progress=False,
                           on_result=lambda row: last.__setitem__(0, time.perf_counter()))
        dt = last[0] - t0
        assert res.complete and len(res.ran) == camp.n_cases, (len(res.ran), res.missing)
        failed = int((res.table["status"] != "ok").sum())
        if failed:
            print(f"  warning: {failed} failed cases", file=sys.stderr)
        t = res.table
        return {"rate": camp.n_cases / dt, "time": dt, "cpu": float(t["cpu_time"].mean()), "wall": float(t["wall_time"].mean()),
                "util": float(t["wall_time"].sum()) / (n_workers * dt)}
    finally:
        client.close()
        cluster.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=48)
    ap.add_argument("--stop-time", type=float, default=4.0, help="simulated seconds per case")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args(argv)
    ensure_fmus()
    camp = campaign(args.cases, args.stop_time)
    print(f"campaign: {camp.n_cases} cases x {args.stop_time:g} s simulated ({round(args.stop_time / 1e-3)} steps); "
          f"{os.cpu_count()} CPUs, load average before {os.getloadavg()[0]:.2f}")
    rates = {}
    with tempfile.TemporaryDirectory(prefix="iwip-sweep-bench-") as tmp:
        for n in args.workers:
            m = measure(camp, n, Path(tmp))
            rates[n] = m
            print(f"  {n} worker(s): {camp.n_cases} cases in {m['time']:.2f} s = {m['rate']:.2f} cases/s; per case "
                  f"{m['wall']:.3f} s wall, {m['cpu']:.3f} s CPU; workers busy {m['util']:.1%} of the time "
                  f"(load average {os.getloadavg()[0]:.2f})", flush=True)
    base = rates.get(1)
    if base:
        for n, m in rates.items():
            if n > 1:
                print(f"speed-up {n} workers: {m['rate'] / base['rate']:.2f}x, parallel efficiency "
                      f"{m['rate'] / (n * base['rate']):.1%} (target >= 85 %); "
                      f"CPU per case {m['cpu'] / base['cpu']:.2f}x the 1-worker value")
    return 0


if __name__ == "__main__":
    sys.exit(main())
