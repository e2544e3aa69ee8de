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
(``iwip_fmu/native/pyhost_loader.c`` + ``pyfind_posix.c``, compiled here with the
machine's ``gcc``) takes its name; likewise ``binaries/win64/<id>.dll`` when
``x86_64-w64-mingw32-gcc`` is there (``pyfind_win32.c``). On the first ``fmi2Instantiate``
the loader finds a CPython 3.10-3.13 at run time: the host's own interpreter (Python
hosts), else ``$IWIP_FMU_LIBPYTHON``, the build machine's libpython, the ``python3`` on
``PATH`` (its sysconfig, read in a child process), ``libpython3.X.so.1.0`` in the linker's
path and the usual folders, newest first; it ``dlopen``\\ s it ``RTLD_GLOBAL``, points a
not yet started interpreter at its own standard library, loads the pythonfmu binary and
forwards every ``fmi2*`` function to it. docs/portability.md has the details and what the
tests prove.

A failure is reported through the FMI logger of ``fmi2Instantiate`` (which returns NULL),
saying what was searched, what was found and how to fix it, instead of a crash.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree
from xml.sax.saxutils import quoteattr

from ..errors import IwipError

NATIVE_DIR = Path(__file__).resolve().parent.parent / "native"
#: the C source of the loader's FMI side (platform-neutral)
LOADER_SOURCE = NATIVE_DIR / "pyhost_loader.c"
#: platform -> the sources of the loader for it
LOADER_SOURCES = {
    "linux64": (LOADER_SOURCE, NATIVE_DIR / "pyfind_posix.c"),
    "win64": (LOADER_SOURCE, NATIVE_DIR / "pyfind_win32.c"),
}
#: platform -> suffix the pythonfmu binary gets once the loader takes its name
REAL_SUFFIXES = {"linux64": "_pythonfmu.so", "win64": "_pythonfmu.dll"}
REAL_SUFFIX = REAL_SUFFIXES["linux64"]
#: platform -> extension of the FMU's binary
BINARY_EXT = {"linux64": ".so", "win64": ".dll"}
#: a string compiled into the loader, used to recognise it (and its version)
LOADER_MARKER = b"iwip pyhost_loader 5"
LOADER_FAMILY = b"pyhost_loader"
PLATFORM_DIR = "binaries/linux64"
#: the CPython minor versions the loader accepts (3.10-3.13; tests/test_portability.py)
PY_MIN, PY_MAX = 10, 13
SUPPORTED = f"3.{PY_MIN}-3.{PY_MAX}"
#: the mingw-w64 cross compiler (Debian gcc-mingw-w64-x86-64)
MINGW_CC = "x86_64-w64-mingw32-gcc"
#: appended to each FMU's modelDescription description by :func:`make_native_loadable`
DESCRIPTION_NOTE = (
    f"Runs its model in a CPython {SUPPORTED} found on the importing machine at run "
    "time (Linux x86_64 with glibc 2.32 and GCC 12's libstdc++ or newer; Windows x64 with its Python side untested; "
    "docs/portability.md)."
)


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


def c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def run_cc(cmd: list[str], what: str) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeLoaderError(
            f"compiling the {what} loader failed ({' '.join(cmd)}): {proc.stderr.strip()}"
        )


def win64_loader_path(linux_loader: str | os.PathLike) -> Path:
    """Where :func:`compile_loader` puts the win64 loader next to the Linux one."""
    return Path(str(linux_loader) + ".win64.dll")


def mingw_compiler() -> str | None:
    """Path of ``x86_64-w64-mingw32-gcc``, or None."""
    return shutil.which(MINGW_CC)


def compile_loader(
    out: Path,
    runtime: PythonRuntime | None = None,
    cc: str | None = None,
    win64: bool | None = None,
) -> Path:
    """Compile the Linux loader into the shared library ``out``; returns ``out``.

    Its glibc floor is kept low: the ``dl*`` and ``pthread_once`` symbols that glibc 2.34
    moved into libc are bound to their ``GLIBC_2.2.5`` versions (``.symver`` in
    ``pyfind_posix.c``) and ``libdl.so.2`` / ``libpthread.so.0`` are linked, where older
    glibc defines them. With ``win64`` (default: when ``x86_64-w64-mingw32-gcc`` exists) the
    win64 loader is compiled too, into :func:`win64_loader_path` ``(out)``.
    Raises :class:`NativeLoaderError` when there is no C compiler or it fails.
    """
    rt = runtime or python_runtime()
    cc = cc or os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if not cc:
        raise NativeLoaderError(
            "no C compiler (gcc/cc) found to build the native-host loader; install gcc"
        )
    for src in LOADER_SOURCES["linux64"]:
        if not src.is_file():
            raise NativeLoaderError(f"loader source missing: {src}")
    cmd = [
        cc,
        "-shared",
        "-fPIC",
        "-O2",
        "-fvisibility=hidden",
        "-Wall",
        "-Wno-format-truncation",
        f"-I{NATIVE_DIR}",
        f"-DIWIP_LIBPYTHON_PATH={c_string(rt.libpython_path)}",
        f"-DIWIP_PYTHON_EXECUTABLE={c_string(rt.executable)}",
        "-o",
        str(out),
        *map(str, LOADER_SOURCES["linux64"]),
        "-Wl,--no-as-needed",
        "-l:libdl.so.2",
        "-l:libpthread.so.0",
        "-Wl,--as-needed",
    ]
    run_cc(cmd, "Linux")
    if win64 or (win64 is None and mingw_compiler()):
        compile_win64_loader(win64_loader_path(out))
    return out


def compile_win64_loader(out: Path, cc: str | None = None) -> Path:
    """Cross-compile the win64 loader DLL with mingw-w64 into ``out``; returns ``out``.

    It imports only ``KERNEL32.dll``, ``ADVAPI32.dll`` (registry) and ``msvcrt.dll``.
    """
    cc = cc or mingw_compiler()
    if not cc:
        raise NativeLoaderError(
            f"no {MINGW_CC} for the win64 loader (apt-get install gcc-mingw-w64-x86-64)"
        )
    cmd = [
        cc,
        "-shared",
        "-O2",
        "-Wall",
        "-Wno-format-truncation",
        f"-I{NATIVE_DIR}",
        "-o",
        str(out),
        *map(str, LOADER_SOURCES["win64"]),
        "-static-libgcc",
        "-s",
        "-ladvapi32",
    ]
    run_cc(cmd, "win64")
    return out


def model_identifier(zf: zipfile.ZipFile, fmi_major: str | None = None) -> str:
    """The co-simulation ``modelIdentifier`` of the FMU open as ``zf`` (of FMI ``fmi_major``.x if given)."""
    root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    if fmi_major is not None and (
        cs is None or not root.get("fmiVersion", "").startswith(fmi_major + ".")
    ):
        raise NativeLoaderError(f"not an FMI {fmi_major}.0 co-simulation FMU")
    if cs is None:
        raise NativeLoaderError(
            "not a co-simulation FMU (no <CoSimulation> in modelDescription.xml)"
        )
    return cs.attrib["modelIdentifier"]


def is_native_loadable(fmu_path: str | os.PathLike) -> bool:
    """True when the FMU's Linux binary is this version of the loader (already patched)."""
    with zipfile.ZipFile(fmu_path) as zf:
        ident = model_identifier(zf)
        names = set(zf.namelist())
        if f"{PLATFORM_DIR}/{ident}{REAL_SUFFIX}" not in names:
            return False
        return LOADER_MARKER in zf.read(f"{PLATFORM_DIR}/{ident}.so")


def _with_note(xml: bytes) -> bytes:
    """modelDescription.xml with :data:`DESCRIPTION_NOTE` in the root's ``description``."""
    root = ElementTree.fromstring(xml)
    desc = root.get("description") or ""
    if DESCRIPTION_NOTE in desc:
        return xml
    desc = re.sub(
        r"\s*Runs its model in a CPython .*?docs/portability\.md\)\.", "", desc
    )  # an older note
    desc = desc.rstrip()
    new = (
        f"{desc}{' ' if desc.endswith('.') else '. '}{DESCRIPTION_NOTE}"
        if desc
        else DESCRIPTION_NOTE
    )
    head, sep, rest = xml.partition(b"<fmiModelDescription")
    m = re.match(rb'([^>]*?\sdescription=)("[^"]*"|\'[^\']*\')', rest)
    value = quoteattr(new).encode()
    if m:
        rest = rest[: m.start(2)] + value + rest[m.end(2) :]
    else:
        rest = b" description=" + value + rest
    return head + sep + rest


def make_native_loadable(
    fmu_path: str | os.PathLike,
    loader: str | os.PathLike | None = None,
    win64_loader: str | os.PathLike | None = None,
) -> bool:
    """Patch a built pythonfmu ``.fmu`` in place so native FMI hosts load it.

    ``binaries/linux64/<id>.so`` (and ``binaries/win64/<id>.dll`` when a win64 loader is
    available) becomes the loader; pythonfmu's binary is kept as ``<id>_pythonfmu.so`` /
    ``.dll``. The modelDescription's description gets :data:`DESCRIPTION_NOTE`.
    Idempotent: an FMU already patched with this loader version is left as it is (one
    patched by an older loader gets the new loader). ``loader`` is an already compiled
    Linux loader to reuse (e.g. for several FMUs), with its win64 twin at
    :func:`win64_loader_path` if compiled (``win64_loader`` overrides); by default they are
    compiled here. Returns True when the FMU was changed.
    """
    fmu_path = Path(fmu_path)
    if is_native_loadable(fmu_path):
        return False
    with tempfile.TemporaryDirectory(prefix="iwip_native_") as tmp:
        lib = Path(loader) if loader else compile_loader(Path(tmp) / "loader.so")
        win = Path(win64_loader) if win64_loader else win64_loader_path(lib)
        payloads = {"linux64": lib.read_bytes()}
        if win.is_file():
            payloads["win64"] = win.read_bytes()
        out = Path(tmp) / fmu_path.name
        with zipfile.ZipFile(fmu_path) as zin:
            ident = model_identifier(zin)
            names = zin.namelist()
            plan = {}  # binary entry -> (real entry, platform, keep the existing real entry)
            for plat, payload in payloads.items():  # noqa: B007
                binary = f"binaries/{plat}/{ident}{BINARY_EXT[plat]}"
                real_name = f"binaries/{plat}/{ident}{REAL_SUFFIXES[plat]}"
                if binary not in names:
                    if plat == "linux64":
                        raise NativeLoaderError(f"{fmu_path.name}: no {binary} in the FMU")
                    continue
                repatch = real_name in names  # an older loader: replace it, keep the real binary
                if repatch and LOADER_FAMILY not in zin.read(binary):
                    raise NativeLoaderError(
                        f"{fmu_path.name}: both {binary} and {real_name} exist, and {binary} is not our loader"
                    )
                plan[binary] = (real_name, plat, repatch)
            with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
                for info in zin.infolist():
                    data = zin.read(info)
                    if info.filename in plan:
                        real_name, plat, repatch = plan[info.filename]
                        if not repatch:
                            real = zipfile.ZipInfo(real_name, info.date_time)
                            real.compress_type = zipfile.ZIP_DEFLATED
                            real.external_attr = info.external_attr
                            zout.writestr(real, data)
                        shim = zipfile.ZipInfo(info.filename, info.date_time)
                        shim.compress_type = zipfile.ZIP_DEFLATED
                        shim.external_attr = info.external_attr
                        zout.writestr(shim, payloads[plat])
                    elif info.filename == "modelDescription.xml":
                        zout.writestr(info, _with_note(data))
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
