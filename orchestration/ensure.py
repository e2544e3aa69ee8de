"""The FMUs a system structure needs: build them into the default folder when missing, and
say so when the ones found were built from other sources than this installation's.

The build step of a command (parse -> system -> build -> master): it runs after the
scenario or campaign is checked against the declaration tables and before anything loads
an FMU; it reads the FMU files (zip members), never loads them.
"""

from __future__ import annotations

import sys
import zipfile
from pathlib import Path

from iwip_fmu.export.builder import FMUS, build_fmus, built_from_current_sources
from iwip_fmu.export.lqr import MODEL_NAME as LQR_NAME
from iwip_fmu.export.lqr import build_lqr

from .ssp import DEFAULT_FMU_DIR, SystemStructure, as_system


def ensure_fmus(
    ssd: SystemStructure | str | Path | None = None,
    fmu_dir: str | Path | None = None,
    *,
    command: str | None = None,
) -> None:
    """Build the FMUs into ``fmu_dir`` (default ``fmus/build``) if any the SSD needs is missing.

    ``ssd``: the command's :class:`~iwip_fmu.orchestration.ssp.SystemStructure` (or a path
    read here; None: the shipped SSD). Only the default build folder or an explicit
    ``fmu_dir`` is built; FMUs resolved next to an SSD (``resources/``) are never built.
    ``command`` (``"run"``, ``"sweep"``, ``"compare"``) names the command in the messages
    (``iwip-fmu run: building the FMUs ...``).
    """
    s = as_system(ssd)
    prefix = f"iwip-fmu {command}" if command else "iwip-fmu"
    paths = s.fmu_paths(fmu_dir)
    missing = [c for c, p in paths.items() if not p.is_file()]
    if not missing:
        stale = [
            p
            for p in paths.values()
            if p.stem in FMUS and _fmi2(p) and not built_from_current_sources(p, p.stem)
        ]
        if stale:
            print(
                f"iwip-fmu: warning: {', '.join(str(p) for p in stale)} built from other sources than this "
                f"installation's; rebuild with `iwip-fmu build` to run the current code",
                file=sys.stderr,
            )
        return
    target = Path(fmu_dir) if fmu_dir is not None else DEFAULT_FMU_DIR
    if any(paths[c].parent.resolve() != target.resolve() for c in missing):
        return  # not ours to build: the master reports the missing file
    print(f"{prefix}: building the FMUs into {target} ...", file=sys.stderr)
    if any(paths[c].stem != LQR_NAME for c in missing):
        build_fmus(target)
    if any(paths[c].stem == LQR_NAME for c in missing):
        build_lqr(target)  # the plain-C baseline (issue 27)


def _fmi2(path: Path) -> bool:
    try:
        with zipfile.ZipFile(path) as z:
            return b'fmiVersion="2.0"' in z.read("modelDescription.xml")[:400]
    except (OSError, KeyError, zipfile.BadZipFile):
        return False
