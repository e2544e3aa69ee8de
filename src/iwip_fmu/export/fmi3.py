"""Build the FMI 3.0 co-simulation variants of the IWIP FMUs with pythonfmu3 (``iwip-fmu build --fmi-version 3``).

One source for both versions: the same slave scripts (``fmus/*.py``), the same declaration
tables (:mod:`iwip_fmu.model.variables`), the same vendored core. The copy of a script
packed into an FMI 3.0 FMU has, besides the ``CORE = ...`` line of
:mod:`iwip_fmu.export.builder`, two lines rewritten (each must occur exactly once, else
:class:`BuildError`):

* the adapter import ``CORE + ".slave.fmi2"`` -> ``CORE + ".slave.fmi3"``
  (:mod:`iwip_fmu.slave.fmi3`, pythonfmu3's base);
* the base class ``(_adapter.AdapterSlave)`` -> ``(_adapter.Fmi3Slave)``: pythonfmu3's
  builder and binary find the slave class by a ``class X(...Fmi3Slave...)`` pattern.

Same file names as FMI 2.0 (``IWIPPlant.fmu``...), so one SSD serves both folders. pythonfmu3
embeds its own Python package into ``resources/pythonfmu3`` (the host needs no pythonfmu3).

The binary: pythonfmu3 0.3.4's ``libpythonfmu-export.so`` does not link libpython (checked:
no ``DT_NEEDED`` on it, undefined ``Py*`` symbols), so native hosts cannot ``dlopen`` it
alone, as with pythonfmu. :func:`make_native_loadable3` gives the FMU the FMI 3.0 loader
(``native/pyhost_loader3.c`` + the platform part ``pyfind_posix.c`` shared with the FMI 2.0
loader) as ``binaries/x86_64-linux/<id>.so`` and keeps pythonfmu3's binary as
``<id>_pythonfmu.so``; the loader also turns a slave's logged error into ``fmi3Error``.
The ``x86_64-windows`` DLL pythonfmu3 ships is kept as it is (no FMI 3.0 win64 loader:
untested, docs/fmi3.md).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree

from ..model.variables import SPECS
from .builder import FMUS, BuildError, fmu_names, pack_slave, script_path
from .loader import NATIVE_DIR, NativeLoaderError, c_string, python_runtime, run_cc
from .loader import model_identifier as loader_model_identifier

#: the pythonfmu3 version this build is verified with (pyproject pins it)
PYTHONFMU3_VERSION = "0.3.4"
#: FMI 3.0 platform folder of the Linux binary
PLATFORM_DIR3 = "binaries/x86_64-linux"
#: pythonfmu3's binary once the loader takes its name
REAL_SUFFIX3 = "_pythonfmu.so"
#: a string compiled into the FMI 3.0 loader, used to recognise it
LOADER3_MARKER = b"iwip pyhost_loader3 1"
LOADER3_SOURCES = (NATIVE_DIR / "pyhost_loader3.c", NATIVE_DIR / "pyfind_posix.c")

ADAPTER_LINE = re.compile(r'(import_module\(CORE \+ "\.slave\.fmi)2("\))')
BASE_LINE = re.compile(r"^(class \w+\()_adapter\.AdapterSlave(\):)", re.MULTILINE)


def pythonfmu3_dir() -> Path:
    """The installed pythonfmu3 package (:class:`BuildError` naming the fix if missing)."""
    try:
        import pythonfmu3
    except ImportError:
        raise BuildError(
            f"FMI 3.0 needs pythonfmu3 (pip install pythonfmu3=={PYTHONFMU3_VERSION})"
        ) from None
    return Path(pythonfmu3.__file__).resolve().parent


def fmi3_source(source: str, script: Path | str = "script") -> str:
    """The FMI 3.0 slave script of an FMI 2.0 one (adapter import and base class rewritten)."""
    source, n1 = ADAPTER_LINE.subn(r"\g<1>3\g<2>", source)
    source, n2 = BASE_LINE.subn(r"\g<1>_adapter.Fmi3Slave\g<2>", source)
    if n1 != 1 or n2 != 1:
        raise BuildError(
            f'{script}: an FMI 3.0 build needs exactly one `import_module(CORE + ".slave.fmi2")` '
            f"(found {n1}) and one `class X(_adapter.AdapterSlave):` (found {n2})"
        )
    return source


def compile_loader3(out: Path, cc: str | None = None) -> Path:
    """Compile the FMI 3.0 Linux loader into ``out`` (needs gcc and pythonfmu3's FMI 3.0 headers)."""
    rt = python_runtime()
    cc = cc or os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if not cc:
        raise NativeLoaderError(
            "no C compiler (gcc/cc) found to build the FMI 3.0 loader; install gcc"
        )
    headers = pythonfmu3_dir() / "pythonfmu-export" / "src" / "fmi"
    cmd = [
        cc,
        "-shared",
        "-fPIC",
        "-O2",
        "-fvisibility=hidden",
        "-Wall",
        "-Wno-format-truncation",
        f"-I{NATIVE_DIR}",
        f"-I{headers}",
        f"-DIWIP_LIBPYTHON_PATH={c_string(rt.libpython_path)}",
        f"-DIWIP_PYTHON_EXECUTABLE={c_string(rt.executable)}",
        "-o",
        str(out),
        *map(str, LOADER3_SOURCES),
        "-Wl,--no-as-needed",
        "-l:libdl.so.2",
        "-l:libpthread.so.0",
        "-Wl,--as-needed",
    ]
    run_cc(cmd, "FMI 3.0 Linux")
    return out


def model_identifier(zf: zipfile.ZipFile) -> str:
    """The co-simulation ``modelIdentifier`` of the FMI 3.0 FMU open as ``zf``."""
    return loader_model_identifier(zf, fmi_major="3")


def is_native_loadable3(fmu_path: str | os.PathLike) -> bool:
    """True when the FMU's Linux binary is this version of the FMI 3.0 loader."""
    with zipfile.ZipFile(fmu_path) as zf:
        ident = model_identifier(zf)
        names = set(zf.namelist())
        return f"{PLATFORM_DIR3}/{ident}{REAL_SUFFIX3}" in names and LOADER3_MARKER in zf.read(
            f"{PLATFORM_DIR3}/{ident}.so"
        )


def make_native_loadable3(
    fmu_path: str | os.PathLike, loader: str | os.PathLike | None = None
) -> bool:
    """Give a built pythonfmu3 ``.fmu`` the FMI 3.0 loader (in place); True when changed."""
    fmu_path = Path(fmu_path)
    if is_native_loadable3(fmu_path):
        return False
    with tempfile.TemporaryDirectory(prefix="iwip_native3_") as tmp:
        lib = Path(loader) if loader else compile_loader3(Path(tmp) / "loader3.so")
        payload = lib.read_bytes()
        out = Path(tmp) / fmu_path.name
        with (
            zipfile.ZipFile(fmu_path) as zin,
            zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout,
        ):
            ident = model_identifier(zin)
            binary = f"{PLATFORM_DIR3}/{ident}.so"
            real_name = f"{PLATFORM_DIR3}/{ident}{REAL_SUFFIX3}"
            names = zin.namelist()
            if binary not in names:
                raise NativeLoaderError(f"{fmu_path.name}: no {binary} in the FMU")
            repatch = real_name in names
            for info in zin.infolist():
                data = zin.read(info)
                if info.filename == binary:
                    if not repatch:
                        real = zipfile.ZipInfo(real_name, info.date_time)
                        real.compress_type, real.external_attr = (
                            zipfile.ZIP_DEFLATED,
                            info.external_attr,
                        )
                        zout.writestr(real, data)
                    shim = zipfile.ZipInfo(binary, info.date_time)
                    shim.compress_type, shim.external_attr = (
                        zipfile.ZIP_DEFLATED,
                        info.external_attr,
                    )
                    zout.writestr(shim, payload)
                else:
                    zout.writestr(info, data)
        shutil.move(str(out), str(fmu_path))
    return True


def _class_error3(module_name: str, fmu: Path, name: str) -> str | None:
    mod = sys.modules.get(module_name)
    cls_name = _slave_class3(mod).__name__ if mod is not None else fmu.stem
    if cls_name != name or fmu.stem != name:
        return f"the FMI 3.0 slave class is {cls_name!r}, the registry says {name!r}"
    return None


def _slave_class3(module) -> type:
    from pythonfmu3 import Fmi3SlaveBase

    classes = [
        c
        for c in vars(module).values()
        if isinstance(c, type) and issubclass(c, Fmi3SlaveBase) and c.__module__ == module.__name__
    ]
    if len(classes) != 1:
        raise BuildError(
            f"{module.__name__}: expected exactly one Fmi3Slave class, found {classes}"
        )
    return classes[0]


def build_fmu3(name: str, script: Path, out_dir: Path, loader: Path | None = None) -> Path:
    """Build the FMI 3.0 FMU ``name`` from the (FMI 2.0) slave ``script`` into ``out_dir``; returns its path."""
    pythonfmu3_dir()
    from pythonfmu3 import FmuBuilder

    script = script_path(Path(script))
    if not script.is_file():
        raise BuildError(f"{name}: slave script {script} not found")
    source = fmi3_source(script.read_text(), script)
    target = pack_slave(
        name,
        script,
        source,
        out_dir,
        FmuBuilder,
        _class_error3,
        tag="fmi3",
        prefix="iwip_fmu_build3_",
    )
    make_native_loadable3(target, loader)
    return target


def build_fmus3(out_dir: Path, names: list[str] | None = None) -> dict[str, Path]:
    """Build the FMI 3.0 variants of :data:`iwip_fmu.export.builder.FMUS` (or ``names``) into ``out_dir``."""
    names = fmu_names(names)
    with tempfile.TemporaryDirectory(prefix="iwip_fmu_loader3_") as tmp:
        loader = compile_loader3(Path(tmp) / "loader3.so")
        return {n: build_fmu3(n, FMUS[n], Path(out_dir), loader) for n in names}


def fmi_version(fmu_path: str | os.PathLike) -> str:
    """The ``fmiVersion`` of an ``.fmu`` (``"2.0"``, ``"3.0"``)."""
    with zipfile.ZipFile(fmu_path) as zf:
        return ElementTree.fromstring(zf.read("modelDescription.xml")).get("fmiVersion", "")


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
DOC_BEGIN, DOC_END = "<!-- generated: iwip_fmu.export.fmi3.io_tables3 -->", "<!-- end generated -->"


def io_tables3() -> str:
    """The FMI 2.0 / FMI 3.0 I/O tables of every FMU (Markdown), from :data:`iwip_fmu.model.variables.SPECS`."""
    types3 = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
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
                f"| {i} | `{v.name}` | {v.causality} | {v.type} | {types3[v.type]} | {start} | {v.unit or '-'} |"
            )
        out += [f"| {len(spec.variables)} | `time` | independent | - | Float64 | | s |", ""]
    return "\n".join(out)
