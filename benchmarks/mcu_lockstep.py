"""The shipped HIL scenario through the emulated Cortex-M board: difference and time (issue 26).

Runs ``paper_dostw`` in the plant FMU and ``paper_dostw_gateway`` (lockstep) with the plant swapped
for the HardwareGateway FMU -> ``iwip-fmu serial-bridge`` -> qemu-system-arm (mps2-an500) running
firmware/build/mps2/iwip-bench.elf, and prints the largest difference between the two results.csv
(every column), whether they are byte-identical, the wall time and time per step, the board's counts.

    python benchmarks/mcu_lockstep.py [--duration 30]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "firmware" / "tests"))
import mcubench  # noqa: E402

from iwip_fmu.export.builder import build_fmu, build_fmus  # noqa: E402
from iwip_fmu.gateway import protocol as P  # noqa: E402
from iwip_fmu.orchestration.master import Master  # noqa: E402
from iwip_fmu.orchestration.scenario import load_scenario  # noqa: E402


def max_diff(a: Path, b: Path) -> tuple[float, str, int]:
    """Largest |difference| over the numeric cells of two results.csv, its column, and the rows."""
    with a.open() as fa, b.open() as fb:
        ra, rb = list(csv.reader(fa)), list(csv.reader(fb))
    worst, col = 0.0, ""
    for x, y in zip(ra[1:], rb[1:], strict=True):
        for name, u, v in zip(ra[0], x, y, strict=True):
            if u != v and abs(float(u) - float(v)) > worst:
                worst, col = abs(float(u) - float(v)), name
    return worst, col, len(ra) - 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--duration", type=float, default=30.0, help="simulated seconds (default: 30, as shipped)"
    )
    args = ap.parse_args()
    r = subprocess.run(
        ["make", "-C", str(ROOT / "firmware"), "mps2"], capture_output=True, text=True
    )
    if r.returncode:
        raise SystemExit(f"make -C firmware mps2 failed:\n{r.stderr[-2000:]}")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp) / "fmus"
        if "HardwareGateway" not in build_fmus(d):
            build_fmu("HardwareGateway", ROOT / "fmus" / "hardware_gateway.py", d)
        ssd = ROOT / "orchestration" / "SystemStructure.ssd"
        old = 'name="plant" type="application/x-fmu-sharedlibrary" source="resources/IWIPPlant.fmu"'
        (d / "gateway.ssd").write_text(
            ssd.read_text().replace(old, old.replace("IWIPPlant.fmu", "HardwareGateway.fmu"))
        )
        key = P.write_key(Path(tmp) / "bench.key")
        sc = load_scenario("paper_dostw_gateway", fmu_dir=d)
        plant_sc = load_scenario("paper_dostw", fmu_dir=d)
        sc = dataclasses.replace(sc, stop_time=args.duration)
        plant_sc = dataclasses.replace(plant_sc, stop_time=args.duration)
        Master(ssd, d).run(plant_sc, out_dir=Path(tmp) / "plant", figure=False)
        t0 = time.monotonic()
        with mcubench.mcu_bench_class()(key) as bench:
            sv = {c: dict(v) for c, v in sc.start_values.items()}
            sv.setdefault("plant", {}).update(key_file=str(key), port=bench.port, step_timeout=10.0)
            Master(d / "gateway.ssd", d).run(
                dataclasses.replace(sc, start_values=sv),
                out_dir=Path(tmp) / "gateway",
                figure=False,
            )
            counts = bench.stop()
        wall = time.monotonic() - t0
        a, b = Path(tmp) / "plant" / "results.csv", Path(tmp) / "gateway" / "results.csv"
        diff, col, rows = max_diff(a, b)
        same = a.read_bytes() == b.read_bytes()
    steps = round(args.duration / sc.step)
    print(
        f"mcu lockstep {args.duration:g} s ({steps} steps): byte-identical={same}, "
        f"max |difference| {diff:.3e}{' in ' + col if col else ''}, {rows} rows; "
        f"{wall:.1f} s wall, {wall / steps * 1e3:.2f} ms per step"
    )
    print("board counts:", counts)
    return 0


if __name__ == "__main__":
    sys.exit(main())
