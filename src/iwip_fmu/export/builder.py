"""Build the IWIP FMUs (``iwip-fmu build``; validation: :mod:`iwip_fmu.export.validate`).

Vendoring and isolation
-----------------------
pythonfmu runs every FMU in the host's interpreter, so all FMUs share ``sys.modules``
(PythonFMU #228): an FMU importing ``iwip_fmu`` would silently run whatever ``iwip_fmu``
the host has imported. Each build therefore

* copies ``src/iwip_fmu`` (without :data:`NOT_VENDORED`: ``interop/`` and ``native/``,
  which no slave imports) into the FMU's ``resources/`` as the package
  ``iwip_fmu_core_<hash>``, where ``<hash>`` is the first 10 hex digits of the SHA-256 of
  the core's sources, the model name and the slave script (the core uses only relative
  imports, so the renamed copy works);
* writes the slave script as ``resources/<stem>_<hash>.py`` with its
  ``CORE = "iwip_fmu"`` line rewritten to the vendored name; this module name is what
  pythonfmu's loader imports (``resources/slavemodule.txt``), and a unique one keeps two
  different builds of one FMU apart in one process;
* removes what pythonfmu's builder leaves behind in the building process (the imported
  slave module and core copy, its ``sys.path`` entry), so that the FMU, once
  instantiated, imports its own resources.

The core name is per FMU, not shared by the three FMUs: a package imported from one
FMU's unzip folder keeps that folder as its ``__path__``, and a tool that deletes the
folder after freeing the instance (``fmpy.simulate_fmu`` does) would break a later FMU
importing a submodule not yet loaded. Within one FMU this cannot happen because its
slave script imports every core module it needs at import time (keep it so: no lazy
imports of core modules in slave code).

Same sources give the same names, so two builds of identical code may share modules.

modelDescription
----------------
The slave classes write their whole ``modelDescription.xml`` from their declaration table
(``iwip_fmu.model.variables``; ``iwip_fmu.slave.fmi2.AdapterSlave.to_xml``, which
pythonfmu's builder calls): units, ``UnitDefinitions``, min/max, ``ModelStructure`` with
dependencies and ``InitialUnknowns``, ``DefaultExperiment``, ``needsExecutionTool="false"``.
The build does not rewrite the zip.

Native loader
-------------
Every FMU built here gets the loader of :mod:`iwip_fmu.export.loader` as its Linux binary
(``make_native_loadable``; needs ``gcc``): it loads in native hosts (ecos as a plain
process) and turns a slave's logged error into a real ``fmi2Error`` (see
:mod:`iwip_fmu.slave.fmi2`).

``iwip-fmu build --closed-loop [SCENARIO]`` also writes ``IWIPClosedLoop.fmu``, the three
loop FMUs in one container FMU (:mod:`iwip_fmu.orchestration.studies.interop.container`).

Running the FMUs in one process: see :mod:`iwip_fmu.host.fmu` (``open_slave``/``close_slave``).
"""

from __future__ import annotations

import hashlib
import inspect
import re
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path

import iwip_fmu.fmus as _slaves

from .loader import compile_loader, make_native_loadable

#: The package whose allowlisted parts are vendored into every FMU (``src/iwip_fmu``).
CORE_DIR = Path(__file__).resolve().parents[1]
#: Folder of the slave scripts (the ``iwip_fmu.fmus`` package data; ``fmus/`` in the source tree).
SLAVE_DIR = Path(_slaves.__file__).resolve().parent
#: Default output folder of ``iwip-fmu build``: ``fmus/build`` under the current folder.
DEFAULT_OUT = Path("fmus") / "build"

#: model name -> slave script (relative to :data:`SLAVE_DIR`, or absolute).
FMUS: dict[str, Path] = {
    "IWIPPlant": Path("iwip_plant.py"),
    "STWController": Path("stw_controller.py"),
    "DisturbanceObserver": Path("disturbance_observer.py"),
    "HardwareGateway": Path("hardware_gateway.py"),
}

#: The line of a slave script naming the core package; rewritten to the vendored name.
CORE_LINE = re.compile(r'^CORE = "iwip_fmu"(?P<rest>.*)$', re.MULTILINE)
#: Prefix of the vendored core package name.
CORE_PREFIX = "iwip_fmu_core_"
#: What of the core is copied into the FMUs (relative to :data:`CORE_DIR`): what a slave
#: script imports, nothing else (no CLI, build, host or orchestration code).
VENDORED = (
    "__init__.py",
    "errors.py",
    "model/__init__.py",
    "model/params.py",
    "model/plant.py",
    "model/controller.py",
    "model/observer.py",
    "model/events.py",
    "model/variables.py",
    "slave",
    "gateway/__init__.py",
    "gateway/protocol.py",
    "gateway/client.py",
    "gateway/clienthello.py",
    "gateway/plantcfg.py",
)


class BuildError(Exception):
    """A slave script or a built FMU is not as expected."""


def script_path(script: Path) -> Path:
    return script if script.is_absolute() else SLAVE_DIR / script


def _core_files() -> list[Path]:
    files = set()
    for entry in VENDORED:
        path = CORE_DIR / entry
        files.update(path.rglob("*.py") if path.is_dir() else [path] if path.is_file() else [])
    return sorted(f for f in files if "__pycache__" not in f.parts)


def core_hash() -> str:
    """First 10 hex digits of the SHA-256 of the core's files (names and contents)."""
    h = hashlib.sha256()
    for f in _core_files():
        h.update(f.relative_to(CORE_DIR).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:10]


def vendor_core(dest: Path, name: str) -> Path:
    """Copy the core package to ``dest / name`` (no caches) and return that folder."""
    target = dest / name
    for f in _core_files():
        out = target / f.relative_to(CORE_DIR)
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, out)
    return target


def _slave_class(module) -> type:
    from pythonfmu import Fmi2Slave

    classes = [
        c
        for _, c in inspect.getmembers(module, inspect.isclass)
        if issubclass(c, Fmi2Slave)
        and not inspect.isabstract(c)
        and c.__module__ == module.__name__
    ]
    if len(classes) != 1:
        raise BuildError(
            f"{module.__name__}: expected exactly one Fmi2Slave class, found {classes}"
        )
    return classes[0]


def forget_modules(*prefixes: str) -> None:
    for name in list(sys.modules):
        if any(name == p or name.startswith(p + ".") for p in prefixes):
            del sys.modules[name]


def slave_module_name(name: str) -> str:
    """The slave module name a build of ``name`` from the installed sources gets (the FMU's
    ``resources/slavemodule.txt``): it changes whenever the core or the slave script changes."""
    script = script_path(FMUS[name])
    return f"{script.stem}_{source_hash(name, script.read_text())}"


def built_from_current_sources(fmu: str | Path, name: str) -> bool:
    """Whether the FMI 2.0 FMU file ``fmu`` of model ``name`` was built from the installed sources."""
    try:
        with zipfile.ZipFile(fmu) as z:
            return z.read("resources/slavemodule.txt").decode().strip() == slave_module_name(name)
    except (OSError, KeyError, zipfile.BadZipFile):
        return False


def source_hash(name: str, source: str, tag: str = "") -> str:
    """First 10 hex digits of the SHA-256 of the core, the model ``name`` (after ``tag``) and the slave ``source``."""
    salt = f"\0{tag}\0" if tag else "\0"
    return hashlib.sha256((core_hash() + salt + name + "\0" + source).encode()).hexdigest()[:10]


def pack_slave(
    name: str,
    script: Path,
    source: str,
    out_dir: Path,
    builder,
    class_error,
    tag: str = "",
    prefix: str = "iwip_fmu_build_",
) -> Path:
    """Pack ``source`` (the slave ``script`` as it goes into the FMU) with the vendored core into
    ``out_dir / (name + ".fmu")`` with pythonfmu's (or pythonfmu3's) ``builder``; returns the path.

    ``class_error(module_name, fmu, name)``, called while the built slave module is imported,
    gives the text of a :class:`BuildError` (the slave class is not ``name``), or None.
    ``tag`` keeps the module names of the FMI versions apart.
    """
    shash = source_hash(name, source, tag)
    core_name = CORE_PREFIX + shash
    module_name = f"{script.stem}_{shash}"
    source, n = CORE_LINE.subn(lambda m: f'CORE = "{core_name}"{m["rest"]}', source)
    if n != 1:
        raise BuildError(f'{script}: needs exactly one line `CORE = "iwip_fmu"`, found {n}')
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=prefix) as tmp:
        tmp = Path(tmp)
        stage = tmp / "stage"
        stage.mkdir()
        slave = stage / f"{module_name}.py"
        slave.write_text(source)
        core = vendor_core(stage, core_name)
        forget_modules(module_name, core_name)
        saved_path = list(sys.path)
        try:
            fmu = Path(builder.build_FMU(slave, dest=tmp, project_files=[core]))
            error = class_error(module_name, fmu, name)
        finally:
            sys.path[:] = saved_path
            forget_modules(module_name, core_name)
        if error:
            raise BuildError(f"{script}: {error}")
        target = out_dir / f"{name}.fmu"
        part = target.with_name(target.name + ".part")
        shutil.copyfile(fmu, part)
        part.replace(target)
    return target


def _class_error(module_name: str, fmu: Path, name: str) -> str | None:
    cls = _slave_class(sys.modules[module_name])
    return (
        None
        if cls.__name__ == name
        else f"the slave class is {cls.__name__!r}, the registry says {name!r}"
    )


def build_fmu(name: str, script: Path, out_dir: Path, loader: Path | None = None) -> Path:
    """Build one FMU from ``script`` into ``out_dir`` and return the ``.fmu`` path.

    The FMU gets the native loader (``loader``: an already compiled one, else compiled here).
    """
    from pythonfmu import FmuBuilder

    script = script_path(Path(script))
    if not script.is_file():
        raise BuildError(f"{name}: slave script {script} not found ")
    target = pack_slave(name, script, script.read_text(), out_dir, FmuBuilder, _class_error)
    make_native_loadable(target, loader)
    return target


def fmu_names(names: list[str] | None = None) -> list[str]:
    """``names`` (default: every FMU of :data:`FMUS`), checked: an unknown one is a :class:`BuildError`."""
    names = list(FMUS) if names is None else list(names)
    unknown = [n for n in names if n not in FMUS]
    if unknown:
        raise BuildError(f"unknown FMU(s) {unknown}; known: {sorted(FMUS)}")
    return names


def build_fmus(out_dir: Path = DEFAULT_OUT, names: list[str] | None = None) -> dict[str, Path]:
    """Build the FMUs of :data:`FMUS` (or only ``names``) into ``out_dir``; returns name -> path.

    A relative ``out_dir`` is taken relative to the current directory; the default is
    ``fmus/build`` under the current folder.
    """
    names = fmu_names(names)
    with tempfile.TemporaryDirectory(prefix="iwip_fmu_loader_") as tmp:
        loader = compile_loader(Path(tmp) / "loader.so")
        return {n: build_fmu(n, FMUS[n], Path(out_dir), loader) for n in names}
