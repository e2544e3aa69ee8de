"""1 000 consecutive scenario runs through one iwip_fmu.orchestration.Master: no crash, flat RSS.

    python benchmarks/master_memory.py [--runs 1000] [--stop 0.05] [--fmu-dir fmus/build] [--fresh]

Prints the resident set size every 100 runs. ``--fresh`` disables instance reuse
(fmi2FreeInstance + fmi2Instantiate every run) to show pythonfmu 0.7.0's per-instantiate
growth that the reuse avoids. Exit code 1 if RSS grew by more than 20 MB after warm-up.
"""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from pathlib import Path


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--stop", type=float, default=0.05, help="stop time of each run [s]")
    ap.add_argument("--fmu-dir", type=Path, default=None)
    ap.add_argument(
        "--fresh", action="store_true", help="re-instantiate every run instead of fmi2Reset"
    )
    a = ap.parse_args(argv)

    from iwip_fmu.orchestration import Master, Scenario
    from iwip_fmu.orchestration.ensure import ensure_fmus
    from iwip_fmu.orchestration.scenario import SCENARIO_DIR

    ensure_fmus(None, a.fmu_dir)
    with open(SCENARIO_DIR / "paper_dostw.toml", "rb") as f:
        d = tomllib.load(f)
    d["simulation"]["stop_time"] = a.stop
    d["pulse"] = [
        {"target": "plant.d1", "start": a.stop / 2, "duration": a.stop / 10, "magnitude": 0.5}
    ]
    sc = Scenario.from_dict(d, source="memory-benchmark")
    m = Master(fmu_dir=a.fmu_dir)
    m.reuse_instances = not a.fresh
    print(f"stepper: {m.run(sc).stepper}")
    for _ in range(20):
        m.run(sc)
    r0 = rss_mb()
    t0 = time.perf_counter()
    print(f"warm-up done: RSS {r0:.1f} MB ({'fresh instances' if a.fresh else 'instances reused'})")
    for i in range(a.runs):
        m.run(sc)
        if (i + 1) % 100 == 0:
            print(
                f"{i + 1:5d} runs: RSS {rss_mb():7.1f} MB  (+{rss_mb() - r0:5.1f})  {time.perf_counter() - t0:6.1f} s"
            )
    m.close()
    grew = rss_mb() - r0
    print(f"RSS growth over {a.runs} runs: {grew:+.1f} MB")
    return 0 if grew < 20.0 else 1


if __name__ == "__main__":
    sys.exit(main())
