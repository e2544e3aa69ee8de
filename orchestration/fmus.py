"""The FMUs a system structure needs: build them into the default folder when missing."""
from __future__ import annotations

import sys
from pathlib import Path

from iwip_fmu.build.fmus import build_fmus

from .ssp import DEFAULT_FMU_DIR, SSD_PATH, read_ssd


def ensure_fmus(ssd: str | Path | None = None, fmu_dir: str | Path | None = None) -> None:
    """Build the FMUs into ``fmu_dir`` (default ``fmus/build``) if any the SSD needs is missing.

    Only the default build folder or an explicit ``fmu_dir`` is built; FMUs resolved next
    to an SSD (``resources/``) are never built.
    """
    s = read_ssd(ssd or SSD_PATH)
    missing = [c for c in s.components if not s.resolve_source(c, fmu_dir).is_file()]
    if not missing:
        return
    target = Path(fmu_dir) if fmu_dir is not None else DEFAULT_FMU_DIR
    if any(s.resolve_source(c, fmu_dir).parent.resolve() != target.resolve() for c in missing):
        return  # not ours to build: the master reports the missing file
    print(f"iwip-fmu run: building the FMUs into {target} ...", file=sys.stderr)
    build_fmus(target)
