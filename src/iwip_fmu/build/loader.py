"""Make pythonfmu FMUs loadable in native (non-Python) FMI hosts such as ``ecos``.

The problem
-----------
pythonfmu 0.7.0's Linux binary calls the Python C API but has no ``DT_NEEDED`` on
libpython (PythonFMU #192, #187, #202).  A Python host (fmpy, libcosimpy) already has the
C API in its process, so the FMU runs there.  A native host's ``dlopen`` of the binary
fails on an undefined symbol (``_Py_NoneStruct``), and ecos then crashes (SIGSEGV).
Adding libpython as a ``DT_NEEDED`` (patchelf) is not enough: libpython is then loaded
into the FMU's *local* scope, and the extension modules the FMU imports (numpy's
``_multiarray_umath`` ...) resolve the C API in the *global* scope, so they fail.
``LD_PRELOAD=libpython...`` works but the user has to know it.

The fix
-------
:func:`make_native_loadable` rewrites a built ``.fmu`` in place: the pythonfmu binary
``binaries/linux64/<id>.so`` becomes ``<id>_pythonfmu.so`` and a small C loader
(``iwip_fmu/native/pyhost_loader.c``, compiled here with the machine's ``gcc``) takes
its name.  On the first FMI call the loader

1. uses the host's interpreter when the process already has one
   (``dlsym(RTLD_DEFAULT, "Py_IsInitialized")``: fmpy, libcosimpy, any Python host);
2. otherwise ``dlopen``\\ s libpython ``RTLD_NOW | RTLD_GLOBAL`` from ``$IWIP_FMU_LIBPYTHON``,
   the build machine's ``LIBDIR/INSTSONAME``, or the soname on the library path, and points
   the interpreter at the build machine's executable (standard library, site-packages with
   numpy) unless ``PYTHONHOME`` or ``$IWIP_FMU_PYTHON`` says otherwise;
3. ``dlopen``\\ s the pythonfmu binary and forwards every ``fmi2*`` function to it.

A failure is reported through the FMI logger of ``fmi2Instantiate`` (which returns NULL),
naming the library it looked for, instead of a crash.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

from ..errors import IwipError

#: the C source of the loader
LOADER_SOURCE = Path(__file__).resolve().parent.parent / "native" / "pyhost_loader.c"
#: suffix the pythonfmu binary gets once the loader takes its name
REAL_SUFFIX = "_pythonfmu.so"
#: a string compiled into the loader, used to recognise it (and its version)
LOADER_MARKER = b"iwip pyhost_loader 4"
LOADER_FAMILY = b"pyhost_loader"
PLATFORM_DIR = "binaries/linux64"


class NativeLoaderError(IwipError):
    """The loader could not be built or the FMU could not be patched."""


@dataclass(frozen=True)
class PythonRuntime:
    """Where the build machine's libpython and interpreter are."""

    libpython_path: str  # absolute path, "" when the interpreter is statically linked
    libpython_soname: str  # e.g. libpython3.11.so.1.0
    executable: str  # the interpreter whose stdlib and site-packages the FMU uses
    version: str  # "3.11"


def python_runtime() -> PythonRuntime:
    """The libpython the loader will look for, from :mod:`sysconfig` of this interpreter."""
    ver = f"{sys.version_info.major}.{sys.version_info.minor}"
    soname = sysconfig.get_config_var("INSTSONAME") or ""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    path = ""
    if soname.endswith(".a") or not soname:  # a static interpreter: no libpython of its own
        soname = f"libpython{ver}.so.1.0"
    else:
        cand = Path(libdir) / soname
        if cand.is_file():
            path = str(cand)
    return PythonRuntime(path, soname, os.path.realpath(sys.executable), ver)


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def compile_loader(out: Path, runtime: PythonRuntime | None = None, cc: str | None = None) -> Path:
    """Compile the loader into the shared library ``out``; returns ``out``.

    Raises :class:`NativeLoaderError` when there is no C compiler or it fails.
    """
    rt = runtime or python_runtime()
    cc = cc or os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if not cc:
        raise NativeLoaderError("no C compiler (gcc/cc) found to build the native-host loader; install gcc")
    if not LOADER_SOURCE.is_file():
        raise NativeLoaderError(f"loader source missing: {LOADER_SOURCE}")
    cmd = [
        cc, "-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-Wall",
        f"-DIWIP_LIBPYTHON_PATH={_c_string(rt.libpython_path)}",
        f"-DIWIP_LIBPYTHON_SONAME={_c_string(rt.libpython_soname)}",
        f"-DIWIP_PYTHON_EXECUTABLE={_c_string(rt.executable)}",
        "-o", str(out), str(LOADER_SOURCE), "-ldl", "-lpthread",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeLoaderError(f"compiling the loader failed ({' '.join(cmd)}): {proc.stderr.strip()}")
    return out


def _model_identifier(zf: zipfile.ZipFile) -> str:
    root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    if cs is None:
        raise NativeLoaderError("not a co-simulation FMU (no <CoSimulation> in modelDescription.xml)")
    return cs.attrib["modelIdentifier"]


def is_native_loadable(fmu_path: str | os.PathLike) -> bool:
    """True when the FMU's Linux binary is the loader (already patched)."""
    with zipfile.ZipFile(fmu_path) as zf:
        ident = _model_identifier(zf)
        names = set(zf.namelist())
        if f"{PLATFORM_DIR}/{ident}{REAL_SUFFIX}" not in names:
            return False
        return LOADER_MARKER in zf.read(f"{PLATFORM_DIR}/{ident}.so")


def make_native_loadable(fmu_path: str | os.PathLike, loader: str | os.PathLike | None = None) -> bool:
    """Patch a built pythonfmu ``.fmu`` in place so native FMI hosts load it.

    Idempotent: an FMU already patched with this loader version is left as it is (one
    patched by an older loader gets the new loader). ``loader`` is an already compiled
    loader to reuse (e.g. for several FMUs); by default one is compiled for this
    interpreter. Returns True when the FMU was changed.
    """
    fmu_path = Path(fmu_path)
    if is_native_loadable(fmu_path):
        return False
    with tempfile.TemporaryDirectory(prefix="iwip_native_") as tmp:
        lib = Path(loader) if loader else compile_loader(Path(tmp) / "loader.so")
        payload = lib.read_bytes()
        out = Path(tmp) / fmu_path.name
        with zipfile.ZipFile(fmu_path) as zin:
            ident = _model_identifier(zin)
            binary = f"{PLATFORM_DIR}/{ident}.so"
            real_name = f"{PLATFORM_DIR}/{ident}{REAL_SUFFIX}"
            names = zin.namelist()
            if binary not in names:
                raise NativeLoaderError(f"{fmu_path.name}: no {binary} in the FMU")
            repatch = real_name in names  # an older loader: replace it, keep the real binary
            if repatch and LOADER_FAMILY not in zin.read(binary):
                raise NativeLoaderError(f"{fmu_path.name}: both {binary} and {real_name} exist, and {binary} is not our loader")
            with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
                for info in zin.infolist():
                    data = zin.read(info)
                    if info.filename == binary:
                        if not repatch:
                            real = zipfile.ZipInfo(real_name, info.date_time)
                            real.compress_type = zipfile.ZIP_DEFLATED
                            real.external_attr = info.external_attr
                            zout.writestr(real, data)
                        shim = zipfile.ZipInfo(binary, info.date_time)
                        shim.compress_type = zipfile.ZIP_DEFLATED
                        shim.external_attr = info.external_attr
                        zout.writestr(shim, payload)
                    else:
                        zout.writestr(info, data)
        shutil.move(str(out), str(fmu_path))
    return True


def make_all_native_loadable(paths: list[str | os.PathLike]) -> list[Path]:
    """Patch several FMUs with one compiled loader; returns the ones that changed."""
    changed = []
    with tempfile.TemporaryDirectory(prefix="iwip_native_") as tmp:
        lib = compile_loader(Path(tmp) / "loader.so")
        for p in paths:
            if make_native_loadable(p, loader=lib):
                changed.append(Path(p))
    return changed


def native_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """An environment for a native host process without any preloading (LD_PRELOAD removed)."""
    env = dict(os.environ if base is None else base)
    env.pop("LD_PRELOAD", None)
    return env
