"""Max RSS of one run against its length: streamed results (constant memory) vs in-memory.

    python benchmarks/master_rss.py [--stops 30,300] [--fmu-dir fmus/build] [--modes stream,keep,cli]

Each run is a fresh child process (paper_dostw at 1 ms, its stop time replaced) whose peak
resident set size is read with ``os.wait4``. Modes: ``stream`` (``keep_results=False``: the
rows go to results.csv through a window of ``chunk + 1`` rows), ``keep`` (every row in
memory for ``RunResult.results``) and ``cli``: ``iwip-fmu run`` itself (it streams). Prints MB
per mode and stop time and the growth per simulated second.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

CHILD = r"""
import sys
from dataclasses import replace
from pathlib import Path
from iwip_fmu.orchestration.master import Master
from iwip_fmu.orchestration.master.run import Run
from iwip_fmu.orchestration.scenario import load_scenario
stop, keep, out, fmu_dir = float(sys.argv[1]), sys.argv[2] == "keep", Path(sys.argv[3]), sys.argv[4]
m = Master(fmu_dir=fmu_dir or None)
sc = replace(load_scenario("paper_dostw"), stop_time=stop)
r = Run(m, sc, out, False, 1000, False, None, "auto", "auto", keep).execute()
print(r.metrics["n_samples"], r.stepper, r.recorder)
"""


def _max_rss_mb(cmd: list[str]) -> tuple[float, str]:
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, status, ru = os.wait4(p.pid, 0)
    out, err = p.stdout.read(), p.stderr.read()
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[:3])}...: exit {p.returncode}: {err.strip()[-400:]}")
    return ru.ru_maxrss / 1024, out.strip()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stops", default="30,300", help="stop times [s], comma-separated")
    ap.add_argument("--fmu-dir", default="", help="built FMUs (default fmus/build)")
    ap.add_argument(
        "--modes", default="stream,keep,cli", help="comma-separated subset of stream,keep,cli"
    )
    a = ap.parse_args(argv)
    stops = [float(s) for s in a.stops.split(",")]
    modes = [m for m in a.modes.split(",") if m]
    table: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory(prefix="iwip_rss_") as tmp:
        for mode in modes:
            for stop in stops:
                out = Path(tmp, f"{mode}_{stop:g}")
                if mode == "cli":
                    from iwip_fmu.orchestration.scenario import SCENARIO_DIR

                    with open(SCENARIO_DIR / "paper_dostw.toml", "rb") as f:
                        text = (SCENARIO_DIR / "paper_dostw.toml").read_text()
                        old = tomllib.load(f)["simulation"]["stop_time"]
                    toml = Path(tmp, f"paper_dostw_{stop:g}.toml")
                    toml.write_text(
                        text.replace(f"stop_time = {old!r}", f"stop_time = {stop!r}", 1)
                    )
                    cmd = ["iwip-fmu", "run", str(toml), "--out", str(out), "--no-figure", "-q"]
                    if a.fmu_dir:
                        cmd += ["--fmu-dir", a.fmu_dir]
                else:
                    cmd = [sys.executable, "-c", CHILD, str(stop), mode, str(out), a.fmu_dir]
                mb, said = _max_rss_mb(cmd)
                table.setdefault(mode, []).append(mb)
                print(f"{mode:>6} stop {stop:7g} s: max RSS {mb:7.1f} MB  {said}", flush=True)
    print()
    for mode, v in table.items():
        slope = (v[-1] - v[0]) / (stops[-1] - stops[0]) if len(v) > 1 else float("nan")
        print(
            f"{mode:>6}: "
            + ", ".join(f"{s:g} s {x:.1f} MB" for s, x in zip(stops, v))
            + f"; {slope * 1000:.1f} kB per simulated second"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
