"""The FMUs and system structure as bytes, for worker processes (sweep cases, compare runs).

A bundle is read once by the coordinator and sent to the workers (with Dask:
``Client.scatter``); each worker writes it once under its temp folder and loads it once
(:func:`bundle_master`), so no ctypes object crosses a process boundary (fmpy #26).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import zipfile
from pathlib import Path

from ..ssp import SystemStructure, as_system
from . import FmuLoadError, Master, get_master


def fmu_bundle(
    ssd: SystemStructure | str | Path | None = None, fmu_dir: str | Path | None = None
) -> dict:
    """The system structure and the FMUs it names, as bytes: what the workers receive.

    ``ssd``: the command's structure (or a path read here; None: the shipped SSD).

    ``{"id": content hash, "ssd": (file name, bytes), "fmus": {file name: bytes}}``. The id
    hashes the SSD and the zip entries' CRCs except modelDescription.xml (whose guid and
    date change with every build of identical sources). Raises ``iwip_fmu.orchestration.master.FmuLoadError`` naming
    the component and file of a missing or unreadable FMU, before any case runs.
    """
    s = as_system(ssd)
    fmus: dict[str, bytes] = {}
    h = hashlib.sha256(s.path.read_bytes())
    for c, p in s.fmu_paths(fmu_dir).items():
        if not p.is_file():
            raise FmuLoadError(
                f"{c}: {p}: FMU not found (build the FMUs with `iwip-fmu build` or pass --fmu-dir)"
            )
        data = p.read_bytes()
        fmus[p.name] = data
        h.update(p.name.encode())
        try:
            with zipfile.ZipFile(p) as z:
                names = z.namelist()
                for info in sorted(z.infolist(), key=lambda i: i.filename):
                    if info.filename != "modelDescription.xml":
                        h.update(f"{info.filename}:{info.CRC}:{info.file_size};".encode())
        except zipfile.BadZipFile as e:
            raise FmuLoadError(f"{c}: {p}: not a readable FMU ({e})") from None
        if "modelDescription.xml" not in names:
            raise FmuLoadError(f"{c}: {p}: not a readable FMU (no modelDescription.xml)")
    # the SSD refers to resources/X.fmu; in the worker's folder they resolve with fmu_dir
    return {"id": h.hexdigest()[:16], "ssd": (s.path.name, s.path.read_bytes()), "fmus": fmus}


def materialize_bundle(bundle: dict, root: str | Path | None = None) -> tuple[Path, Path]:
    """Write a bundle's files once under ``root`` (default: the temp folder); return (ssd, fmu_dir).

    One folder per bundle id; each file is written to a temporary name and hard-linked into
    place, so concurrent worker processes on one host never see a partial file and never
    replace a file another process has already loaded.
    """
    base = (
        Path(root)
        if root is not None
        else Path(tempfile.gettempdir()) / f"iwip-sweep-{os.getuid()}"
    )
    d = base / bundle["id"]
    d.mkdir(parents=True, exist_ok=True)
    files = dict(bundle["fmus"])
    ssd_name, ssd_bytes = bundle["ssd"]
    files[ssd_name] = ssd_bytes
    for name, data in files.items():
        p = d / name
        if p.is_file() and p.stat().st_size == len(data):
            continue
        fd, tmp = tempfile.mkstemp(dir=d, prefix=f".{name}.")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            try:
                os.link(tmp, p)  # never replaces a file another process may have loaded
            except FileExistsError:
                pass
            except OSError:  # no hard links on this file system
                if not p.exists():
                    os.replace(tmp, p)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return d / ssd_name, d


def bundle_master(bundle: dict, root: str | Path | None = None) -> Master:
    """The process's :class:`~iwip_fmu.orchestration.master.Master` for a bundle (written by :func:`materialize_bundle`,
    loaded once per process through :func:`~iwip_fmu.orchestration.master.get_master`)."""
    ssd, fmu_dir = materialize_bundle(bundle, root)
    return get_master(ssd, fmu_dir)
