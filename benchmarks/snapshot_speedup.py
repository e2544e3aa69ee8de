"""Wall time of the studies with and without branching from saved snapshots (issue 23 item 4).

Runs, interleaved in one invocation (off, on, off, on, ...), each in a fresh process:

* ``compare``: ``iwip-fmu compare --quick`` (``--full``: without ``--quick``), ``--jobs`` as given;
* ``campaign``: ``iwip-fmu sweep --workers 0`` of a push campaign (default: a fixed-seed push
  grid written by this script, ``--campaign NAME`` for a shipped one).

Branching is switched by :func:`iwip_fmu.orchestration.master.snapshot.set_branching` in the
child before the command runs (spawned compare workers branch by default: use ``--jobs 1``
for a clean "off"). Prints the wall times, the speed-up (median off / median on) and whether
the outputs agree (compare: the report JSON without its timing keys; campaign: the results
table without its timing columns).

Usage: ``python benchmarks/snapshot_speedup.py [--rounds 2] [--what compare,campaign] [--full]``
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

CHILD = """
import sys
from iwip_fmu.orchestration.master.snapshot import set_branching
from iwip_fmu.orchestration.cli import main
set_branching(sys.argv[1] == "on")
sys.exit(main(sys.argv[2:]))
"""

#: one push at 3 s of an 8 s run, 8 magnitudes x 2 delays x 2 schemes, the base's noise seed
#: for every case (seed_target = ""): cases of equal delay and scheme share the first 3 s
PUSH_GRID = """description = "push grid with a fixed noise seed (benchmarks/snapshot_speedup.py)"
base = "paper_dostw"
seed = 1
seed_target = ""
success_tol = 0.1
success_hold = 2.0

[scenario]
simulation = { stop_time = 8.0 }
plant = { noise_std = 0.002, seed = 7 }
[[scenario.pulse]]
target = "plant.d1"
start = 3.0
duration = 0.05
magnitude = 1.0

[[scheme]]
name = "STW"
overrides = { "controller.use_observer" = false }

[[scheme]]
name = "DO-STW"
overrides = { "controller.use_observer" = true }

[[axis]]
name = "push.magnitude"
values = [0.5, 1.0, 2.0, 4.0, 6.0, 8.0, 12.0, 16.0]

[[axis]]
name = "plant.delay_steps"
values = [0, 10]

[summary]
push = "push_magnitude"
"""

TIMING_KEYS = {"run_time", "figure_time", "jobs", "wall_time", "cpu_time", "_worker"}


def _strip(x):
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items() if k not in TIMING_KEYS}
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _run(mode: str, args: list[str]) -> tuple[float, float]:
    """(wall, CPU) seconds of the command in a child (CPU: user + system of the waited-for
    children, less sensitive to other load on a shared machine)."""
    t, c = time.perf_counter(), _cpu()
    subprocess.run([sys.executable, "-c", CHILD, mode, *args], check=True)
    return time.perf_counter() - t, _cpu() - c


def _compare(mode: str, out: Path, full: bool, jobs: int) -> tuple[tuple, object]:
    args = ["compare", "--out", str(out), "--jobs", str(jobs), "--quiet"]
    dt = _run(mode, args if full else args + ["--quick"])
    return dt, _strip(json.loads((out / "paper-reproduction.json").read_text()))


def _campaign(mode: str, out: Path, campaign: str) -> tuple[tuple, object]:
    dt = _run(mode, ["sweep", campaign, "--out", str(out), "--workers", "0", "--no-figures", "-q"])
    df = pd.read_csv(out / "results.csv")
    df = df[[c for c in df.columns if c not in TIMING_KEYS]]
    return dt, df.to_csv(index=False)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--what", default="compare,campaign")
    ap.add_argument("--full", action="store_true", help="iwip-fmu compare without --quick")
    ap.add_argument("--jobs", type=int, default=1, help="compare --jobs (default 1)")
    ap.add_argument("--campaign", default=None, help="a shipped campaign instead of the grid")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="iwip-snapbench-") as tmp:
        root = Path(tmp)
        grid = root / "push_grid.toml"
        grid.write_text(PUSH_GRID)
        campaign = a.campaign or str(grid)
        for what in a.what.split(","):
            times: dict[str, list[tuple]] = {"off": [], "on": []}
            outs: dict[str, object] = {}
            for r in range(a.rounds):
                for mode in ("off", "on"):
                    out = root / f"{what}-{mode}-{r}"
                    if what == "compare":
                        dt, res = _compare(mode, out, a.full, a.jobs)
                    else:
                        dt, res = _campaign(mode, out, campaign)
                    times[mode].append(dt)
                    outs.setdefault(mode, res)
                    same = res == outs["off"] if "off" in outs else None
                    print(
                        f"{what} round {r} branching {mode}: wall {dt[0]:.1f} s, CPU {dt[1]:.1f} s "
                        f"(same as off: {same})",
                        flush=True,
                    )
            label = what if what != "campaign" else f"campaign {Path(campaign).stem}"
            for i, kind in enumerate(("wall", "CPU")):
                off = statistics.median(x[i] for x in times["off"])
                on = statistics.median(x[i] for x in times["on"])
                print(
                    f"{label} {kind}: off {off:.1f} s, on {on:.1f} s (medians of {a.rounds}); "
                    f"speed-up {off / on:.2f}x; outputs equal: {outs['on'] == outs['off']}"
                )


if __name__ == "__main__":
    main()
