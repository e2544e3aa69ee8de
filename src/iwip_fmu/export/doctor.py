"""``iwip-fmu doctor [FMU...]``: can this machine run these FMUs, and if not, why.

For the machine and each FMU it reports

* the platforms in the FMU (``binaries/<platform>``) and whether each binary is the loader
  (:mod:`iwip_fmu.export.loader`) or pythonfmu's plain binary;
* the Python a native host would load, and from where: the FMU's own Linux loader is asked
  (``iwip_loader_probe``, the loader's search run without loading anything, see
  docs/portability.md), so the answer is the loader's, not a copy of its rules;
* whether that Python can import the FMU's module (its ``resources/slavemodule.txt``, run
  in that interpreter as a child process: pythonfmu, the vendored core and what they import);
* the glibc (and libstdc++) versions each Linux binary requires, read from its ELF
  ``.gnu.version_r`` section, against the ones present;
* what to do about anything missing.

Each missing thing is one problem; the CLI's exit code is their number. A Python host
(fmpy, libcosimpy) uses its own interpreter instead of the one reported here.
"""

from __future__ import annotations

import ctypes
import os
import platform
import re
import struct
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from .loader import (
    BUILD_INFO,
    LOADER_FAMILY,
    SUPPORTED,
    VERSIONS,
    fmu_loader_version,
    model_identifier,
)

SHT_GNU_VERDEF = 0x6FFFFFFD
SHT_GNU_VERNEED = 0x6FFFFFFE
VER_FLG_WEAK = 0x2


# --------------------------------------------------------------------------- ELF symbol versions
def _sections(data: bytes):
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        raise ValueError("not a 64-bit little-endian ELF file")
    (shoff,) = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    out = []
    for i in range(shnum):
        name, typ, _flags, _addr, off, size, link, info = struct.unpack_from(
            "<IIQQQQII", data, shoff + i * shentsize
        )
        out.append((typ, off, size, link, info))
    return out


def _cstr(data: bytes, off: int) -> str:
    return data[off : data.index(b"\0", off)].decode("ascii", "replace")


def elf_version_needs(data: bytes) -> dict[str, set[str]]:
    """Symbol versions an ELF shared object requires, per library: ``{"libc.so.6": {"GLIBC_2.14", ...}}``.

    Read from ``.gnu.version_r`` (what ``objdump -T`` / ``readelf -V`` show); weak
    requirements (``VER_FLG_WEAK``) are left out, the dynamic linker does not insist on them.
    """
    secs = _sections(data)
    needs: dict[str, set[str]] = {}
    for typ, off, _size, link, count in secs:
        if typ != SHT_GNU_VERNEED:
            continue
        strtab = secs[link][1]
        pos = off
        for _ in range(count):
            _ver, cnt, file_, aux, nxt = struct.unpack_from("<HHIII", data, pos)
            lib = _cstr(data, strtab + file_)
            apos = pos + aux
            for _ in range(cnt):
                _hash, flags, _other, name, anext = struct.unpack_from("<IHHII", data, apos)
                if not flags & VER_FLG_WEAK:
                    needs.setdefault(lib, set()).add(_cstr(data, strtab + name))
                apos += anext
            pos += nxt
    return needs


def elf_version_defs(data: bytes) -> set[str]:
    """Symbol versions an ELF shared object defines (``.gnu.version_d``), e.g. ``GLIBCXX_3.4.30``."""
    secs = _sections(data)
    defs: set[str] = set()
    for typ, off, _size, link, count in secs:
        if typ != SHT_GNU_VERDEF:
            continue
        strtab = secs[link][1]
        pos = off
        for _ in range(count):
            _ver, _flags, _ndx, cnt, _hash, aux, nxt = struct.unpack_from("<HHHHIII", data, pos)
            if cnt:
                (name,) = struct.unpack_from("<I", data, pos + aux)
                defs.add(_cstr(data, strtab + name))
            pos += nxt
    return defs


def version_key(v: str) -> tuple[int, ...]:
    """A sortable key of a dotted version such as ``"2.17"`` or ``"3.4.30"``."""
    return tuple(int(x) for x in re.findall(r"\d+", v.split("_", 1)[-1]))


def newest(versions, prefix: str) -> str | None:
    """The highest ``PREFIX_x.y[.z]`` among ``versions`` (``newest(v, "GLIBC")`` -> ``"GLIBC_2.32"``)."""
    mine = [v for v in versions if re.fullmatch(rf"{prefix}_\d+(\.\d+)*", v)]
    return max(mine, key=version_key) if mine else None


def required(data: bytes, prefix: str = "GLIBC") -> str | None:
    """The newest ``GLIBC_*`` (or ``GLIBCXX_*``, ...) version an ELF binary requires, or None."""
    return newest(set().union(set(), *elf_version_needs(data).values()), prefix)


# --------------------------------------------------------------------------- this machine
def glibc_present() -> str | None:
    """``GLIBC_2.36`` for the running glibc, None on another C library."""
    try:
        v = os.confstr("CS_GNU_LIBC_VERSION") or ""
    except (ValueError, OSError, AttributeError):
        return None
    m = re.fullmatch(r"glibc (\d+\.\d+)", v.strip())
    return f"GLIBC_{m[1]}" if m else None


def libstdcxx_present() -> str | None:
    """The newest ``GLIBCXX_*`` of the ``libstdc++.so.6`` the dynamic linker finds here."""
    try:
        ctypes.CDLL("libstdc++.so.6")
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if "libstdc++.so.6" in line}
        for p in paths:
            return newest(elf_version_defs(Path(p).read_bytes()), "GLIBCXX")
    except (OSError, ValueError, IndexError):
        return None
    return None


# --------------------------------------------------------------------------- the report
@dataclass
class FmuDiagnosis:
    """What :func:`diagnose_fmu` found for one FMU; ``problems`` are (what, how to fix) pairs."""

    path: Path
    platforms: dict[str, str] = field(default_factory=dict)  # platform -> what the binary is
    python: dict[str, str] = field(
        default_factory=dict
    )  # the loader's probe (found, version, lib, via, ...)
    imports: str = ""  # "yes" or why not
    glibc: dict[str, str | None] = field(default_factory=dict)  # binary -> GLIBC_x.y required
    glibcxx: dict[str, str | None] = field(default_factory=dict)  # binary -> GLIBCXX_x required
    problems: list[tuple[str, str]] = field(default_factory=list)


def _binary_kind(name: str, data: bytes) -> str:
    for v in VERSIONS.values():
        if v.marker in data:
            return f"loader {v.marker.decode().rsplit(' ', 1)[-1]}"
    if LOADER_FAMILY in data:
        return "older loader"
    return "pythonfmu"


def probe(loader_so: Path) -> dict[str, str]:
    """Ask a Linux loader which Python it would load here (``iwip_loader_probe``), loading nothing."""
    lib = ctypes.CDLL(str(loader_so))
    fn = getattr(lib, "iwip_loader_probe", None)
    if fn is None:
        return {"found": "0", "searched": "this loader is older than version 5 and cannot be asked"}
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
    buf = ctypes.create_string_buffer(65536)
    fn(buf, len(buf))
    out = {}
    for line in buf.value.decode("utf-8", "replace").splitlines():
        k, _, v = line.partition("=")
        out[k] = v
    return out


def _interpreter(py: dict[str, str]) -> str | None:
    if py.get("program"):
        return py["program"]
    if py.get("home") and py.get("version"):
        exe = Path(py["home"]) / "bin" / f"python{py['version']}"
        return str(exe) if os.access(exe, os.X_OK) else None
    return None


def import_check(exe: str, resources: Path, module: str, timeout: float = 120.0) -> str:
    """``"yes"`` when ``exe`` imports ``module`` from ``resources`` (as pythonfmu would), else the error."""
    code = f"import sys; sys.path.insert(0, {str(resources)!r}); import {module}"
    try:
        proc = subprocess.run(
            [exe, "-c", code], capture_output=True, text=True, timeout=timeout, cwd=resources
        )
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"cannot run {exe}: {e}"
    if proc.returncode == 0:
        return "yes"
    last = (proc.stderr.strip().splitlines() or ["exit code %d" % proc.returncode])[-1]  # noqa: UP031
    return f"no: {last}"


def diagnose_fmu(
    path: str | os.PathLike, glibc: str | None = None, glibcxx: str | None = None
) -> FmuDiagnosis:
    """Check one FMU on this machine (see the module docstring)."""
    path = Path(path)
    d = FmuDiagnosis(path)
    glibc = glibc if glibc is not None else glibc_present()
    glibcxx = glibcxx if glibcxx is not None else libstdcxx_present()
    with tempfile.TemporaryDirectory(prefix="iwip_doctor_") as tmp, zipfile.ZipFile(path) as zf:
        ident = model_identifier(zf)
        version = fmu_loader_version(zf)
        folder = version.folders["linux64"]
        revision = version.marker.decode().rsplit(" ", 1)[-1]
        names = zf.namelist()
        for plat in sorted(
            {n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2}
        ):
            parts = []
            for n in sorted(
                x for x in names if x.startswith(f"binaries/{plat}/") and not x.endswith("/")
            ):
                data = zf.read(n)
                parts.append(f"{n.rsplit('/', 1)[1]} ({_binary_kind(n, data)})")
                if data[:4] == b"\x7fELF":
                    d.glibc[n] = required(data, "GLIBC")
                    d.glibcxx[n] = required(data, "GLIBCXX")
            d.platforms[plat] = ", ".join(parts)
        here = (
            "linux64"
            if sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64")
            else None
        )
        if here is None:
            d.problems.append(
                (
                    f"this machine ({sys.platform} {platform.machine()}) is not Linux x86_64; the doctor "
                    "checks Linux hosts only",
                    "run the FMU on Linux x86_64 (Windows x64: untested)",
                )
            )
            return d
        loader = f"{folder}/{ident}.so"
        if loader not in names:
            d.problems.append(
                (f"no {folder} binary", "rebuild the FMU on Linux with `iwip-fmu build`")
            )
            return d
        for n, need in d.glibc.items():
            if need and glibc and version_key(need) > version_key(glibc):
                d.problems.append(
                    (
                        f"{n} needs {need}, this machine has {glibc}",
                        "run on a newer Linux (glibc >= %s)" % need.split("_")[1],  # noqa: UP031
                    )
                )
        for n, need in d.glibcxx.items():
            if need and glibcxx and version_key(need) > version_key(glibcxx):
                d.problems.append(
                    (
                        f"{n} needs libstdc++ {need}, this machine has {glibcxx}",
                        "install a newer libstdc++6 (GCC 12 or later)",
                    )
                )
        if version.marker not in zf.read(loader):
            d.problems.append(
                (
                    f"{loader} is not loader {revision}: native hosts "
                    "cannot find a Python by themselves",
                    "rebuild the FMU with `iwip-fmu build`",
                )
            )
            return d
        # the FMU's layout: the loader reads ../../resources/iwip_python.txt next to itself
        so = Path(tmp) / "fmu" / loader
        so.parent.mkdir(parents=True)
        so.write_bytes(zf.read(loader))
        if f"resources/{BUILD_INFO}" in names:
            info = Path(tmp) / "fmu" / "resources" / BUILD_INFO
            info.parent.mkdir()
            info.write_bytes(zf.read(f"resources/{BUILD_INFO}"))
        d.python = probe(so)
        if d.python.get("found") != "1":
            d.problems.append(
                (
                    f"no CPython {SUPPORTED} a native host could load; searched: {d.python.get('searched', '?')}",
                    f"install CPython {SUPPORTED} with its shared library (apt-get install python3 libpython3.11) "
                    "and put its python3 on PATH, or set IWIP_FMU_LIBPYTHON to its libpython3.X.so.1.0 or python3",
                )
            )
            return d
        exe = _interpreter(d.python)
        if exe is None:
            d.imports = "not checked: no interpreter executable next to " + d.python.get("lib", "?")
            return d
        res = Path(tmp) / "resources"
        for n in names:
            if n.startswith("resources/") and not n.endswith("/"):
                zf.extract(n, tmp)
        module = (
            (res / "slavemodule.txt").read_text().strip()
            if (res / "slavemodule.txt").is_file()
            else ""
        )
        if not module:
            d.imports = "not checked: no resources/slavemodule.txt"
            return d
        d.imports = import_check(exe, res, module)
        if d.imports != "yes":
            d.problems.append(
                (
                    f"{exe} cannot import the FMU's module {module}: {d.imports[4:]}",
                    f"install what is missing into it ({exe} -m pip install ...), or point IWIP_FMU_LIBPYTHON "
                    "at a Python that has it",
                )
            )
    return d


def report_lines(
    diagnoses: list[FmuDiagnosis], glibc: str | None, glibcxx: str | None
) -> list[str]:
    """The doctor's printout."""
    lines = [
        f"machine: {sys.platform} {platform.machine()}, glibc {(glibc or '?').split('_')[-1]}, "
        f"libstdc++ {glibcxx or '?'}; FMUs run in CPython {SUPPORTED}"
    ]
    for d in diagnoses:
        lines.append(f"{d.path}:")
        for plat, what in d.platforms.items():
            lines.append(f"  {plat}: {what}")
        for n in d.glibc:
            lines.append(
                f"  {n.rsplit('/', 1)[1]}: needs glibc {(d.glibc[n] or 'GLIBC_-').split('_')[1]}"
                + (f", libstdc++ {d.glibcxx[n]}" if d.glibcxx.get(n) else "")
                + f" (present: glibc {(glibc or '?').split('_')[-1]}, {glibcxx or '?'})"
            )
        py = d.python
        if py.get("found") == "1":
            how = (
                f"program name {py['program']}"
                if py.get("program")
                else (f"home {py['home']}" if py.get("home") else "default home")
            )
            lines.append(
                f"  Python for a native host: CPython {py.get('version')} {py.get('lib')} (via {py.get('via')}; {how})"
            )
            lines.append(f"  imports the FMU's module: {d.imports}")
        for what, fix in d.problems:
            lines.append(f"  PROBLEM: {what}")
            lines.append(f"    fix: {fix}")
        lines.append(f"  {len(d.problems)} problem(s)")
    return lines


def doctor(fmus: list[str | os.PathLike]) -> tuple[list[str], int]:
    """Diagnose ``fmus`` on this machine: (the lines to print, the number of problems)."""
    glibc, glibcxx = glibc_present(), libstdcxx_present()
    diagnoses = [diagnose_fmu(f, glibc, glibcxx) for f in fmus]
    return report_lines(diagnoses, glibc, glibcxx), sum(len(d.problems) for d in diagnoses)
