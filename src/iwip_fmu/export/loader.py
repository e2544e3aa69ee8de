"""Make pythonfmu / pythonfmu3 FMUs loadable in native (non-Python) FMI hosts such as ``ecos``.

The problem
-----------
pythonfmu 0.7.0's (and pythonfmu3's) Linux binary calls the Python C API but has no
``DT_NEEDED`` on libpython (PythonFMU #192, #187, #202).  A Python host (fmpy, libcosimpy)
already has the C API in its process, so the FMU runs there.  A native host's ``dlopen`` of
the binary fails on an undefined symbol (``_Py_NoneStruct``), and ecos then crashes
(SIGSEGV).  Adding libpython as a ``DT_NEEDED`` (patchelf) is not enough: libpython is then
loaded into the FMU's *local* scope, and the extension modules the FMU imports resolve the C
API in the *global* scope, so they fail.

The fix
-------
:func:`make_native_loadable` rewrites a built ``.fmu`` in place, FMI 2.0 or 3.0 alike (the
version is read from its modelDescription): pythonfmu's binary ``binaries/<platform>/<id>.so``
(``.dll``) becomes ``<id>_pythonfmu.so`` (``.dll``) and the project's loader takes its name.
The loader is one C core (``native/pyhost_core.c``) with a thin file per FMI version
(``pyhost_fmi2.c``, ``pyhost_fmi3.c``) and a platform part (``pyfind_posix.c``,
``pyfind_win32.c``). On the first instantiation it finds a CPython 3.10-3.13 at run time
(docs/portability.md), loads pythonfmu's binary and forwards every ``fmiN*`` call; every host
thread gets one lasting Python thread state (no thread state made and destroyed per call).
The build machine's interpreter (the search's second step) goes into the FMU as data,
``resources/iwip_python.txt``, not into the binary.

Where the loaders come from (:func:`loader_binaries`): the wheel carries them prebuilt
(``native/prebuilt/``, built by ``setup.py`` with the source hash they were built from);
a prebuilt loader whose sources changed since (an editable checkout) is compiled again when
a compiler is there (``gcc``/``cc``, ``x86_64-w64-mingw32-gcc``). A loader that cannot be had
is said once (what is missing, what the FMU then lacks), and the FMU keeps pythonfmu's own
binary for that platform; the description note then does not promise it.

A failure at run time is reported through the FMI logger of the instantiation (which returns
NULL), saying what was searched, what was found and how to fix it, instead of a crash.
"""

from __future__ import annotations

import hashlib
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
#: where the wheel carries the prebuilt loaders (setup.py writes them)
PREBUILT_DIR = NATIVE_DIR / "prebuilt"
#: the loader core, shared by both FMI versions and both platforms
CORE_SOURCE = NATIVE_DIR / "pyhost_core.c"
#: platform -> the platform part of the loader
PLATFORM_SOURCES = {
    "linux64": NATIVE_DIR / "pyfind_posix.c",
    "win64": NATIVE_DIR / "pyfind_win32.c",
}
#: the headers every loader build reads (part of the source hash)
HEADERS = (
    NATIVE_DIR / "pyhost.h",
    NATIVE_DIR / "pyhost_core.h",
    NATIVE_DIR / "fmi3" / "fmi3FunctionTypes.h",
    NATIVE_DIR / "fmi3" / "fmi3PlatformTypes.h",
)
#: platform -> suffix the pythonfmu binary gets once the loader takes its name
REAL_SUFFIXES = {"linux64": "_pythonfmu.so", "win64": "_pythonfmu.dll"}
#: platform -> extension of the FMU's binary
BINARY_EXT = {"linux64": ".so", "win64": ".dll"}
#: a string in every loader (any version), used to recognise an older one
LOADER_FAMILY = b"pyhost_loader"
#: the CPython minor versions the loader accepts (3.10-3.13; tests/test_portability.py)
PY_MIN, PY_MAX = 10, 13
SUPPORTED = f"3.{PY_MIN}-3.{PY_MAX}"
#: the mingw-w64 cross compiler (Debian gcc-mingw-w64-x86-64)
MINGW_CC = "x86_64-w64-mingw32-gcc"
#: the FMU's file (in ``resources/``) naming the build machine's interpreter for the loader
BUILD_INFO = "iwip_python.txt"


@dataclass(frozen=True)
class LoaderVersion:
    """What differs between the FMI 2.0 and FMI 3.0 loaders."""

    fmi_version: int
    #: the version file (the exported ``fmiN*`` functions)
    source: Path
    #: a string compiled into that loader, used to recognise it (and its revision)
    marker: bytes
    #: platform -> the FMU's binaries folder
    folders: dict[str, str]
    #: what pythonfmu's Linux binary of this version needs (for the description note)
    linux_needs: str

    def sources(self, platform: str) -> tuple[Path, ...]:
        """The C files of this loader for ``platform`` (``linux64``, ``win64``)."""
        return (self.source, CORE_SOURCE, PLATFORM_SOURCES[platform])


#: FMI major version -> its loader
VERSIONS = {
    2: LoaderVersion(
        2,
        NATIVE_DIR / "pyhost_fmi2.c",
        b"iwip pyhost_loader 6",
        {"linux64": "binaries/linux64", "win64": "binaries/win64"},
        "glibc 2.32 and GCC 12's libstdc++ or newer",
    ),
    3: LoaderVersion(
        3,
        NATIVE_DIR / "pyhost_fmi3.c",
        b"iwip pyhost_loader3 2",
        {"linux64": "binaries/x86_64-linux", "win64": "binaries/x86_64-windows"},
        "glibc 2.17 and GCC 6's libstdc++ or newer",
    ),
}
#: the FMI 2.0 loader's marker and Linux folder (``iwip-fmu doctor``)
LOADER_MARKER = VERSIONS[2].marker
PLATFORM_DIR = VERSIONS[2].folders["linux64"]
REAL_SUFFIX = REAL_SUFFIXES["linux64"]

_said: set[str] = set()  # what :func:`loader_binaries` already told (once per process)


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
    """The libpython the loader will look for, from ``sysconfig`` of this interpreter."""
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


def build_info(runtime: PythonRuntime | None = None) -> bytes:
    """The content of ``resources/iwip_python.txt``: the build machine's libpython and interpreter."""
    rt = runtime or python_runtime()
    return f"libpython={rt.libpython_path}\nexecutable={rt.executable}\n".encode()


def loader_version(fmi_version) -> LoaderVersion:
    """The :class:`LoaderVersion` of ``fmi_version`` (2, 3, "2.0", "3.0")."""
    try:
        return VERSIONS[int(str(fmi_version).split(".")[0])]
    except (KeyError, ValueError):
        raise NativeLoaderError(f"no loader for FMI version {fmi_version!r}") from None


def run_cc(cmd: list[str], what: str) -> None:
    """Run a compiler command; :class:`NativeLoaderError` with its stderr when it fails."""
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


def c_compiler() -> str | None:
    """The C compiler for the Linux loader (``$CC``, ``gcc``, ``cc``), or None."""
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")


def linux_command(cc: str, version: LoaderVersion, out: Path) -> list[str]:
    """The compiler command of the Linux loader.

    Its glibc floor is kept low (2.17): the ``dl*`` and ``pthread_*`` symbols that glibc 2.34
    moved into libc are bound to their ``GLIBC_2.2.5`` versions (``.symver`` in
    ``pyfind_posix.c``) and ``libdl.so.2`` / ``libpthread.so.0`` are linked, where older glibc
    defines them.
    """
    return [
        cc,
        "-shared",
        "-fPIC",
        "-O2",
        "-fvisibility=hidden",
        "-Wall",
        "-Wno-format-truncation",
        f"-I{NATIVE_DIR}",
        "-o",
        str(out),
        *map(str, version.sources("linux64")),
        "-Wl,--no-as-needed",
        "-l:libdl.so.2",
        "-l:libpthread.so.0",
        "-Wl,--as-needed",
    ]


def win64_command(cc: str, version: LoaderVersion, out: Path) -> list[str]:
    """The mingw-w64 command of the win64 loader (imports only KERNEL32, ADVAPI32, msvcrt)."""
    return [
        cc,
        "-shared",
        "-O2",
        "-Wall",
        "-Wno-format-truncation",
        f"-I{NATIVE_DIR}",
        "-o",
        str(out),
        *map(str, version.sources("win64")),
        "-static-libgcc",
        "-s",
        "-ladvapi32",
    ]


def source_hash(fmi_version=2, platform: str = "linux64") -> str:
    """SHA-256 of the sources a loader is built from (a prebuilt one records it)."""
    h = hashlib.sha256()
    for p in (*loader_version(fmi_version).sources(platform), *HEADERS):
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def prebuilt_name(fmi_version, platform: str) -> str:
    """File name of a prebuilt loader in :data:`PREBUILT_DIR` (``loader2-linux64.so``...)."""
    return f"loader{loader_version(fmi_version).fmi_version}-{platform}{BINARY_EXT[platform]}"


def build_prebuilt(out_dir: Path) -> dict[str, str]:
    """Compile every loader that this machine can into ``out_dir`` (``setup.py``'s build step).

    Each loader gets a ``<name>.sha256`` next to it (its :func:`source_hash`). Returns
    ``{file name: why not built}`` for the ones that could not be built.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    missing = {}
    tools = {"linux64": c_compiler(), "win64": mingw_compiler()}
    for v in VERSIONS:
        for plat, cc in tools.items():
            name = prebuilt_name(v, plat)
            if not cc:
                missing[name] = "no " + ("gcc/cc" if plat == "linux64" else MINGW_CC)
                continue
            command = linux_command if plat == "linux64" else win64_command
            run_cc(command(cc, VERSIONS[v], out_dir / name), f"FMI {v}.0 {plat}")
            (out_dir / (name + ".sha256")).write_text(source_hash(v, plat) + "\n")
    return missing


def _say_once(text: str) -> None:
    if text not in _said:
        _said.add(text)
        print(f"iwip-fmu build: {text}", file=sys.stderr)


def _prebuilt(fmi_version, platform: str) -> Path | None:
    """The prebuilt loader, if the wheel has one built from the current sources."""
    lib = PREBUILT_DIR / prebuilt_name(fmi_version, platform)
    stamp = Path(str(lib) + ".sha256")
    if not (lib.is_file() and stamp.is_file()):
        return None
    if stamp.read_text().strip() != source_hash(fmi_version, platform):
        return None
    return lib


def loader_binaries(
    out_dir: Path, fmi_version=2, cc: str | None = None, mingw: str | None = None
) -> dict[str, Path]:
    """The loaders of ``fmi_version`` for every platform that can have one: ``{platform: path}``.

    Prebuilt (wheel) loaders are copied into ``out_dir``; missing or stale ones are compiled
    there when the compiler is present. A platform with neither is left out and said once:
    what is missing and what the FMUs then lack.
    """
    version = loader_version(fmi_version)
    out_dir.mkdir(parents=True, exist_ok=True)
    found = {}
    tools = {"linux64": cc or c_compiler(), "win64": mingw or mingw_compiler()}
    lacks = {
        "linux64": "their Linux binary is pythonfmu's own, which loads only in Python hosts "
        "(fmpy, libcosimpy, ecospy), not in native ones (ecos, fmusim, C/C++ tools)",
        "win64": "their win64 binary is pythonfmu's own DLL, which imports python3.dll and the "
        "MSVC runtime directly and finds no Python by itself",
    }
    for plat, tool in tools.items():
        out = out_dir / prebuilt_name(version.fmi_version, plat)
        pre = _prebuilt(version.fmi_version, plat)
        if pre is not None:
            shutil.copyfile(pre, out)
        elif tool:
            command = linux_command if plat == "linux64" else win64_command
            run_cc(command(tool, version, out), f"FMI {version.fmi_version}.0 {plat}")
        else:
            need = "gcc or cc" if plat == "linux64" else f"{MINGW_CC} (gcc-mingw-w64-x86-64)"
            _say_once(
                f"no {plat} loader for the FMI {version.fmi_version}.0 FMUs: this installation "
                f"has no prebuilt one and there is no {need} to compile it; {lacks[plat]}"
            )
            continue
        found[plat] = out
    return found


def compile_loader(
    out: Path,
    cc: str | None = None,
    win64: bool | None = None,
    fmi_version=2,
) -> Path:
    """The Linux loader of ``fmi_version`` at ``out``, its win64 twin at :func:`win64_loader_path`.

    Prebuilt loaders are used when current (:func:`loader_binaries`); ``cc`` forces a
    compilation with that compiler. ``win64=False`` leaves the win64 loader out. A loader that
    cannot be had is absent (said once); returns ``out``.
    """
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix="iwip_loader_") as tmp:
        if cc:  # an explicit compiler: compile the Linux loader with it
            run_cc(linux_command(cc, loader_version(fmi_version), out), "Linux")
            got = loader_binaries(Path(tmp), fmi_version, cc=cc) if win64 is not False else {}
            got.pop("linux64", None)
        else:
            got = loader_binaries(Path(tmp), fmi_version)
            if "linux64" in got:
                shutil.copyfile(got.pop("linux64"), out)
        if "win64" in got and win64 is not False:
            shutil.copyfile(got["win64"], win64_loader_path(out))
    return out


def compile_win64_loader(out: Path, cc: str | None = None, fmi_version=2) -> Path:
    """Cross-compile the win64 loader DLL with mingw-w64 into ``out``; returns ``out``."""
    cc = cc or mingw_compiler()
    if not cc:
        raise NativeLoaderError(
            f"no {MINGW_CC} for the win64 loader (apt-get install gcc-mingw-w64-x86-64)"
        )
    run_cc(win64_command(cc, loader_version(fmi_version), out), "win64")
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


def fmu_loader_version(zf: zipfile.ZipFile) -> LoaderVersion:
    """The :class:`LoaderVersion` for the FMU open as ``zf`` (from its ``fmiVersion``)."""
    root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    return loader_version(root.get("fmiVersion", ""))


def is_native_loadable(fmu_path: str | os.PathLike) -> bool:
    """True when the FMU's Linux binary is this revision of its version's loader (already patched)."""
    with zipfile.ZipFile(fmu_path) as zf:
        version = fmu_loader_version(zf)
        ident = model_identifier(zf)
        folder = version.folders["linux64"]
        if f"{folder}/{ident}{REAL_SUFFIX}" not in set(zf.namelist()):
            return False
        return version.marker in zf.read(f"{folder}/{ident}.so")


def description_note(fmi_version=2, platforms=("linux64", "win64")) -> str:
    """The sentence the description gets: what the loaders of ``platforms`` promise ("" for none)."""
    version = loader_version(fmi_version)
    where = []
    if "linux64" in platforms:
        where.append(f"Linux x86_64 with {version.linux_needs}")
    if "win64" in platforms:
        where.append("Windows x64 with its Python side untested")
    if not where:
        return ""
    return (
        f"Runs its model in a CPython {SUPPORTED} found on the importing machine at run "
        f"time ({'; '.join(where)}; docs/portability.md)."
    )


#: the FMI 2.0 note with both loaders (what a full build writes)
DESCRIPTION_NOTE = description_note(2)


def with_note(xml: bytes, note: str) -> bytes:
    """modelDescription.xml with ``note`` (replacing an older one) in the root's ``description``."""
    root = ElementTree.fromstring(xml)
    desc = root.get("description") or ""
    if note and note in desc:
        return xml
    desc = re.sub(
        r"\s*Runs its model in a CPython .*?docs/portability\.md\)\.", "", desc
    ).rstrip()  # an older note
    if not note:
        new = desc
    elif desc:
        new = f"{desc}{' ' if desc.endswith('.') else '. '}{note}"
    else:
        new = note
    head, sep, rest = xml.partition(b"<fmiModelDescription")
    m = re.match(rb'([^>]*?\sdescription=)("[^"]*"|\'[^\']*\')', rest)
    value = quoteattr(new).encode()
    if m:
        rest = rest[: m.start(2)] + value + rest[m.end(2) :]
    else:
        rest = b" description=" + value + rest
    return head + sep + rest


def _entry(name: str, like: zipfile.ZipInfo) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, like.date_time)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = like.external_attr
    return info


def make_native_loadable(
    fmu_path: str | os.PathLike,
    loader: str | os.PathLike | None = None,
    win64_loader: str | os.PathLike | None = None,
    runtime: PythonRuntime | None = None,
) -> bool:
    """Patch a built pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0) ``.fmu`` in place for native hosts.

    ``binaries/<linux folder>/<id>.so`` (and the win64 ``<id>.dll`` when a win64 loader is
    available) becomes the loader of the FMU's version; pythonfmu's binary is kept as
    ``<id>_pythonfmu.so`` / ``.dll``. ``resources/iwip_python.txt`` names the build machine's
    interpreter (``runtime``, default this one). The modelDescription's description gets
    :func:`description_note` of the platforms that got a loader. Idempotent: an FMU already
    patched with this loader revision is left as it is (one patched by an older loader gets
    the new loader). ``loader`` is an already compiled Linux loader of the FMU's version, with
    its win64 twin at :func:`win64_loader_path` if there (``win64_loader`` overrides); by
    default they come from :func:`compile_loader`. Returns True when the FMU was changed.
    """
    fmu_path = Path(fmu_path)
    if is_native_loadable(fmu_path):
        return False
    with zipfile.ZipFile(fmu_path) as zf:
        version = fmu_loader_version(zf)
    with tempfile.TemporaryDirectory(prefix="iwip_native_") as tmp:
        lib = (
            Path(loader)
            if loader
            else compile_loader(Path(tmp) / "loader.so", fmi_version=version.fmi_version)
        )
        win = Path(win64_loader) if win64_loader else win64_loader_path(lib)
        payloads = {p: f.read_bytes() for p, f in (("linux64", lib), ("win64", win)) if f.is_file()}
        out = Path(tmp) / fmu_path.name
        with zipfile.ZipFile(fmu_path) as zin:
            ident = model_identifier(zin)
            names = zin.namelist()
            plan = {}  # binary entry -> (real entry, platform, keep the existing real entry)
            for plat in list(payloads):
                binary = f"{version.folders[plat]}/{ident}{BINARY_EXT[plat]}"
                real_name = f"{version.folders[plat]}/{ident}{REAL_SUFFIXES[plat]}"
                if binary not in names:
                    if plat == "linux64":
                        raise NativeLoaderError(f"{fmu_path.name}: no {binary} in the FMU")
                    payloads.pop(plat)
                    continue
                repatch = real_name in names  # an older loader: replace it, keep the real binary
                if repatch and LOADER_FAMILY not in zin.read(binary):
                    raise NativeLoaderError(
                        f"{fmu_path.name}: both {binary} and {real_name} exist, and {binary} is not our loader"
                    )
                plan[binary] = (real_name, plat, repatch)
            info_name = f"resources/{BUILD_INFO}"
            with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
                for info in zin.infolist():
                    if info.filename == info_name:
                        continue
                    data = zin.read(info)
                    if info.filename in plan:
                        real_name, plat, repatch = plan[info.filename]
                        if not repatch:
                            zout.writestr(_entry(real_name, info), data)
                        zout.writestr(_entry(info.filename, info), payloads[plat])
                    elif info.filename == "modelDescription.xml":
                        zout.writestr(
                            info, with_note(data, description_note(version.fmi_version, payloads))
                        )
                        zout.writestr(_entry(info_name, info), build_info(runtime))
                    else:
                        zout.writestr(info, data)
        shutil.move(str(out), str(fmu_path))
    return True


def make_all_native_loadable(paths: list[str | os.PathLike]) -> list[Path]:
    """Patch several FMUs (FMI 2.0 and 3.0) with one set of loaders; returns the ones that changed."""
    changed = []
    with tempfile.TemporaryDirectory(prefix="iwip_native_") as tmp:
        libs: dict[int, Path] = {}
        for p in paths:
            with zipfile.ZipFile(p) as zf:
                v = fmu_loader_version(zf).fmi_version
            if v not in libs:
                libs[v] = compile_loader(Path(tmp) / f"loader{v}.so", fmi_version=v)
            if make_native_loadable(p, loader=libs[v]):
                changed.append(Path(p))
    return changed


def native_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """An environment for a native host process without any preloading (LD_PRELOAD removed)."""
    env = dict(os.environ if base is None else base)
    env.pop("LD_PRELOAD", None)
    return env
