"""Write the shipped FMI Cross-Check references ``tests/data/xc/<Model>/<Model>_{in,ref}.csv, _ref.opt``.

Computed by the reference core (``iwip_fmu.orchestration.studies.interop.fmi_xc.core_references``:
``iwip_fmu.reference`` drives the loop, the ``iwip_fmu.model`` components alone give the
references), never by the FMUs. ``tests/test_xc_reference.py`` runs every FMU with fmpy from
these files and checks that this script still writes them byte for byte.

Usage: ``python3 scripts/make_xc_reference.py [DEST]`` (default ``tests/data/xc``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from iwip_fmu.orchestration.studies.interop.fmi_xc import write_reference_files

DEFAULT_DEST = Path(__file__).resolve().parents[1] / "tests" / "data" / "xc"


def main(argv: list[str]) -> int:
    dest = Path(argv[0]) if argv else DEFAULT_DEST
    for p in write_reference_files(dest):
        print(f"{p} ({p.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
