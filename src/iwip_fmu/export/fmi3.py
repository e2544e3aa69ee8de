"""The FMI 3.0 part of the build (pythonfmu3): its loader, platform folder and generated tables.

:func:`iwip_fmu.export.builder.build_fmus` builds both versions from one source: the same
slave scripts (``fmus/*.py``), the same declaration tables (:mod:`iwip_fmu.model.variables`),
the same vendored core; its :data:`~iwip_fmu.export.builder.FLAVORS` table names what this
module gives FMI 3.0 (:func:`compile_loader`, :func:`make_native_loadable`). Only what the
standard and pythonfmu3 name or place differently lives here.

Same file names as FMI 2.0 (``IWIPPlant.fmu``...), so one SSD serves both folders. pythonfmu3
embeds its own Python package into ``resources/pythonfmu3`` (the host needs no pythonfmu3).

The binary: pythonfmu3 0.3.4's ``libpythonfmu-export.so`` does not link libpython (checked:
no ``DT_NEEDED`` on it, undefined ``Py*`` symbols), so native hosts cannot ``dlopen`` it
alone, as with pythonfmu. :func:`make_native_loadable` (the one patch path of
:mod:`iwip_fmu.export.loader`) gives the FMU the FMI 3.0 loader (``native/pyhost_fmi3.c`` on
the loader core shared with FMI 2.0) as ``binaries/x86_64-linux/<id>.so`` and
``binaries/x86_64-windows/<id>.dll`` and keeps pythonfmu3's binaries as ``<id>_pythonfmu.so``
/ ``.dll``; the loader also turns a slave's logged error into ``fmi3Error``.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

from ..errors import BuildError
from ..fmi_names import TYPES3, fmi_version_of
from ..model.variables import SPECS
from . import loader

#: the pythonfmu3 version this build is verified with (pyproject pins it)
PYTHONFMU3_VERSION = "0.3.4"
#: FMI 3.0 platform folder of the Linux binary
PLATFORM_DIR = loader.VERSIONS[3].folders["linux64"]
#: pythonfmu3's binary once the loader takes its name
REAL_SUFFIX = loader.REAL_SUFFIX
#: a string compiled into the FMI 3.0 loader, used to recognise it
LOADER_MARKER = loader.VERSIONS[3].marker


def pythonfmu3_dir() -> Path:
    """The installed pythonfmu3 package (:exc:`~iwip_fmu.errors.BuildError` naming the fix if missing)."""
    try:
        import pythonfmu3
    except ImportError:
        raise BuildError(
            f"FMI 3.0 needs pythonfmu3 (pip install pythonfmu3=={PYTHONFMU3_VERSION})"
        ) from None
    return Path(pythonfmu3.__file__).resolve().parent


def compile_loader(out: Path, cc: str | None = None) -> Path:
    """The FMI 3.0 loaders (Linux at ``out``, win64 next to it): :func:`iwip_fmu.export.loader.compile_loader`."""
    return loader.compile_loader(out, cc=cc, fmi_version=3)


#: one patch path for both versions (the version is read from the modelDescription)
make_native_loadable = loader.make_native_loadable
is_native_loadable = loader.is_native_loadable


#: the ``fmiVersion`` of an ``.fmu`` (``"2.0"``, ``"3.0"``; ``""`` if unreadable)
fmi_version = fmi_version_of


def needs_libpython(binary: str | os.PathLike) -> bool:
    """True when the ELF ``binary`` has undefined ``Py*`` symbols and no ``DT_NEEDED`` on a libpython
    (what makes a native host's ``dlopen`` fail; ``readelf``/``nm`` from binutils)."""
    dyn = subprocess.run(["readelf", "-d", str(binary)], capture_output=True, text=True).stdout
    undefined = subprocess.run(
        ["nm", "-D", "--undefined-only", str(binary)], capture_output=True, text=True
    ).stdout
    needed = re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", dyn)
    return not any(n.startswith("libpython3") for n in needed) and bool(
        re.search(r"\bU Py\w+", undefined)
    )


#: the markers around the generated part of docs/fmi3.md
DOC_BEGIN, DOC_END = "<!-- generated: iwip_fmu.export.fmi3.io_tables -->", "<!-- end generated -->"


def io_tables() -> str:
    """The FMI 2.0 / FMI 3.0 I/O tables of every FMU (Markdown), from :data:`iwip_fmu.model.variables.SPECS`."""
    out = []
    for spec in SPECS.values():
        out += [
            f"### {spec.name}",
            "",
            "| vr | variable | causality | FMI 2.0 | FMI 3.0 | start | unit |",
            "|---|---|---|---|---|---|---|",
        ]
        for i, v in enumerate(spec.variables):
            start = "" if v.start is None else repr(v.start)
            out.append(
                f"| {i} | `{v.name}` | {v.causality} | {v.type} | {TYPES3[v.type]} | {start} | {v.unit or '-'} |"
            )
        out += [f"| {len(spec.variables)} | `time` | independent | - | Float64 | | s |", ""]
    return "\n".join(out)
