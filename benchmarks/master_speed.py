"""Microseconds per macro step of the fmpy master (3 FMUs), both coupling schemes.

    python benchmarks/master_speed.py [--scenario paper_dostw] [--repeat 5] [--fmu-dir DIR] [--csv]
                                      [--stepper native|python] [--recorder inline|process|auto]

Best of ``--repeat`` runs of the full scenario; the wall time is the step loop's (no
instantiation or initialisation), the CPU time the loop's too (``RunResult.cpu_time``; less
sensitive to other load on the machine) and, in brackets, the whole run's. ``--csv`` also
writes results.csv (into a temporary folder) as a normal run does; without it nothing is
written, with ``--recorder`` formatting it (default inline). ``--stepper python``: the generated
Python step instead of the native loop (``Master(stepper=...)``). For the comparison with ecos and libcosim see
``benchmarks/cosim_throughput.py``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper_dostw")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--fmu-dir", type=Path, default=None)
    ap.add_argument("--csv", action="store_true")
    ap.add_argument(
        "--stepper",
        choices=("native", "python", "auto"),
        default="native",
        help="the master's step loop",
    )
    ap.add_argument(
        "--recorder",
        choices=("inline", "process", "auto"),
        default="inline",
        help="who formats results.csv (with --csv)",
    )
    a = ap.parse_args(argv)

    from iwip_fmu.orchestration import Master, load_scenario
    from iwip_fmu.orchestration.ensure import ensure_fmus

    ensure_fmus(None, a.fmu_dir)
    sc = load_scenario(a.scenario, fmu_dir=a.fmu_dir)
    m = Master(fmu_dir=a.fmu_dir, stepper=a.stepper, recorder=a.recorder)
    with tempfile.TemporaryDirectory() as tmp:
        for scheme in ("gauss-seidel", "jacobi"):
            s = replace(sc, scheme=scheme)
            times, cpu, cpu_all = [], [], []
            for _ in range(a.repeat):
                c0 = time.process_time()
                r = m.run(s, out_dir=Path(tmp) if a.csv else None, figure=False)
                cpu_all.append(1e6 * (time.process_time() - c0) / r.n_steps)
                cpu.append(1e6 * r.cpu_time / r.n_steps)
                times.append(r.us_per_step)
                ran = f"{r.stepper} step" + (f", {r.recorder} recorder" if a.csv else "")
            best = min(times)
            print(
                f"{sc.name} {scheme:12s}: {best:6.1f} us/macro step wall (best of {a.repeat}; "
                f"median {sorted(times)[len(times) // 2]:.1f}), {min(cpu):.1f} us CPU ({min(cpu_all):.1f} whole run), "
                f"real-time factor {1e6 * s.step / best:.1f}{' with results.csv' if a.csv else ''} ({ran})"
            )
    m.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
