"""Build the IWIP FMUs (``iwip-fmu build``; validation: :mod:`iwip_fmu.export.validate`).

Vendoring and isolation
-----------------------
pythonfmu runs every FMU in the host's interpreter, so all FMUs share ``sys.modules``
(PythonFMU #228): an FMU importing ``iwip_fmu`` would silently run whatever ``iwip_fmu``
the host has imported. Each build therefore

* copies ``src/iwip_fmu`` (without ``NOT_VENDORED``: ``interop/`` and ``native/``,
  which no slave imports) into the FMU's ``resources/`` as the package
  ``iwip_fmu_core_<hash>``, where ``<hash>`` is the first 10 hex digits of the SHA-256 of
  the core's sources, the model name and the slave script (the core uses only relative
  imports, so the renamed copy works);
* writes the slave script as ``resources/<stem>_<hash>.py`` with its
  ``CORE = "iwip_fmu"`` line rewritten to the vendored name (and, for FMI 3.0, its base
  class text: :meth:`Flavor.script`); this module name is what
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

FMI 2.0 and FMI 3.0
-------------------
:func:`build_fmus` ``(out, names, fmi_version=2|3|"both")`` builds either version from the same
scripts, tables and core. What differs is one :class:`Flavor` each (:data:`FLAVORS`): the
pythonfmu package (pythonfmu 0.7.0 or pythonfmu3), the slave base class pythonfmu looks
for, the text of the base class in the packed script, the loader (:mod:`iwip_fmu.export.loader`
or :mod:`iwip_fmu.export.fmi3`). The vendored core carries its version in
``slave/flavor.py`` (:mod:`iwip_fmu.slave.base` picks the base from it), so the scripts import
the same module in both versions; pythonfmu3 finds the slave class by the text
``class X(...Fmi3Slave...)``, the one rewrite of the script an FMI 3.0 build makes.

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
import importlib
import inspect
import re
import shutil
import sys
import tempfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import iwip_fmu.fmus as _slaves

from ..errors import BuildError
from . import fmi3, loader

__all__ = [
    "BuildError",
    "CORE_DIR",
    "DEFAULT_OUT",
    "FLAVORS",
    "FMUS",
    "Flavor",
    "build_fmu",
    "build_fmus",
    "built_from_current_sources",
    "core_hash",
    "fmu_names",
    "slave_module_name",
    "source_hash",
]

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
    "fmi_names.py",
    "model/__init__.py",
    "model/params.py",
    "model/plant.py",
    "model/controller.py",
    "model/observer.py",
    "model/events.py",
    "model/state.py",
    "model/variables.py",
    "slave",
    "gateway/__init__.py",
    "gateway/protocol.py",
    "gateway/client.py",
    "gateway/clienthello.py",
    "gateway/plantcfg.py",
)


#: The base class text of the slave scripts (``class X(_slave.AdapterSlave):``).
BASE_TEXT = "(_slave.AdapterSlave):"


@dataclass(frozen=True)
class Flavor:
    """What an FMI version's build does differently (one per version: :data:`FLAVORS`)."""

    #: FMI major version (2 or 3), also written into the vendored ``slave/flavor.py``
    version: int
    #: the pythonfmu package that packs the FMU (``FmuBuilder``) and its slave base class
    package: str
    slave_base: str
    #: the base class text in the packed script (pythonfmu3 finds the class by it)
    base_text: str
    #: salt of :func:`source_hash` (keeps the module names of the versions apart)
    tag: str
    #: the loader: ``compile_loader(out) -> out``, ``make_native_loadable(fmu, loader)``
    compile_loader: Callable[[Path], Path]
    make_native_loadable: Callable[..., bool]
    #: how the messages name the version ("" for the house version, FMI 2.0)
    label: str = ""

    def script(self, source: str, script: Path | str = "script") -> str:
        """The slave script as packed into an FMU of this version (FMI 3.0: the base class text)."""
        if self.base_text == BASE_TEXT:
            return source
        n = source.count(BASE_TEXT)
        if n != 1:
            raise BuildError(
                f"{script}: an FMI {self.version}.0 build needs exactly one "
                f"`class X{BASE_TEXT}` (found {n})"
            )
        return source.replace(BASE_TEXT, self.base_text)

    def builder(self):
        """pythonfmu's (or pythonfmu3's) ``FmuBuilder`` (:exc:`~iwip_fmu.errors.BuildError` naming the fix if missing)."""
        if self.version == 3:
            fmi3.pythonfmu3_dir()
        return importlib.import_module(f"{self.package}.builder").FmuBuilder

    def slave_class(self, module) -> type:
        """The one slave class ``module`` defines (:exc:`~iwip_fmu.errors.BuildError` otherwise)."""
        base = getattr(importlib.import_module(self.package), self.slave_base)
        classes = [
            c
            for c in vars(module).values()
            if isinstance(c, type)
            and issubclass(c, base)
            and not inspect.isabstract(c)
            and c.__module__ == module.__name__
        ]
        if len(classes) != 1:
            kind = "Fmi2Slave" if self.version == 2 else "Fmi3Slave"
            raise BuildError(
                f"{module.__name__}: expected exactly one {kind} class, found {classes}"
            )
        return classes[0]

    def class_error(self, module_name: str, fmu: Path, name: str) -> str | None:
        """Why the built slave module's class is not ``name`` (None when it is)."""
        mod = sys.modules.get(module_name)
        cls_name = self.slave_class(mod).__name__ if mod is not None else fmu.stem
        if cls_name != name or fmu.stem != name:
            return f"the {self.label}slave class is {cls_name!r}, the registry says {name!r}"
        return None


#: The two FMI versions of the build.
FLAVORS: dict[int, Flavor] = {
    2: Flavor(
        2,
        "pythonfmu",
        "Fmi2Slave",
        BASE_TEXT,
        "",
        loader.compile_loader,
        loader.make_native_loadable,
    ),
    3: Flavor(
        3,
        "pythonfmu3",
        "Fmi3SlaveBase",
        "(_slave.Fmi3Slave):",
        "fmi3",
        fmi3.compile_loader,
        fmi3.make_native_loadable,
        "FMI 3.0 ",
    ),
}


def flavor(fmi_version) -> Flavor:
    """The :class:`Flavor` of ``fmi_version`` (2, 3, "2", "3", "2.0", "3.0")."""
    try:
        return FLAVORS[int(str(fmi_version).split(".")[0])]
    except (KeyError, ValueError):
        raise BuildError(f"fmi_version must be 2, 3 or 'both', got {fmi_version!r}") from None


def script_path(script: Path) -> Path:
    return script if script.is_absolute() else SLAVE_DIR / script


def _core_files() -> list[Path]:
    files: set[Path] = set()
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


def vendor_core(dest: Path, name: str, fmi_version: int = 2) -> Path:
    """Copy the core package to ``dest / name`` (no caches) and return that folder.

    Its ``slave/flavor.py`` says ``FMI_VERSION = fmi_version`` (the base the scripts get).
    """
    target = dest / name
    for f in _core_files():
        out = target / f.relative_to(CORE_DIR)
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, out)
    (target / "slave" / "flavor.py").write_text(
        '"""The FMI version of this vendored core (written by iwip_fmu.export.builder)."""\n\n'
        f"FMI_VERSION = {int(fmi_version)}\n"
    )
    return target


def forget_modules(*prefixes: str) -> None:
    for name in list(sys.modules):
        if any(name == p or name.startswith(p + ".") for p in prefixes):
            del sys.modules[name]


def slave_module_name(name: str, fmi_version: int = 2) -> str:
    """The slave module name a build of ``name`` from the installed sources gets (the FMU's
    ``resources/slavemodule.txt``): it changes whenever the core or the slave script changes."""
    script = script_path(FMUS[name])
    fl = flavor(fmi_version)
    return f"{script.stem}_{source_hash(name, fl.script(script.read_text(), script), fl.tag)}"


def built_from_current_sources(fmu: str | Path, name: str, fmi_version: int = 2) -> bool:
    """Whether the FMU file ``fmu`` of model ``name`` (FMI ``fmi_version``) was built from the installed sources."""
    try:
        with zipfile.ZipFile(fmu) as z:
            found = z.read("resources/slavemodule.txt").decode().strip()
    except (OSError, KeyError, zipfile.BadZipFile):
        return False
    return found == slave_module_name(name, fmi_version)


def source_hash(name: str, source: str, tag: str = "") -> str:
    """First 10 hex digits of the SHA-256 of the core, the model ``name`` (after ``tag``) and the slave ``source``."""
    salt = f"\0{tag}\0" if tag else "\0"
    return hashlib.sha256((core_hash() + salt + name + "\0" + source).encode()).hexdigest()[:10]


def pack_slave(name: str, script: Path, out_dir: Path, fl: Flavor) -> Path:
    """Pack the slave ``script`` (as :meth:`Flavor.script` gives it) with the vendored core into
    ``out_dir / (name + ".fmu")`` with the flavor's pythonfmu builder; returns the path.

    The built slave module's class must be ``name`` (:meth:`Flavor.class_error`).
    """
    source = fl.script(script.read_text(), script)
    shash = source_hash(name, source, fl.tag)
    core_name = CORE_PREFIX + shash
    module_name = f"{script.stem}_{shash}"
    source, n = CORE_LINE.subn(lambda m: f'CORE = "{core_name}"{m["rest"]}', source)
    if n != 1:
        raise BuildError(f'{script}: needs exactly one line `CORE = "iwip_fmu"`, found {n}')
    builder = fl.builder()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    prefix = "iwip_fmu_build_" if fl.version == 2 else f"iwip_fmu_build{fl.version}_"
    with tempfile.TemporaryDirectory(prefix=prefix) as tmp_name:
        tmp = Path(tmp_name)
        stage = tmp / "stage"
        stage.mkdir()
        slave = stage / f"{module_name}.py"
        slave.write_text(source)
        core = vendor_core(stage, core_name, fl.version)
        forget_modules(module_name, core_name)
        saved_path = list(sys.path)
        try:
            fmu = Path(builder.build_FMU(slave, dest=tmp, project_files=[core]))
            error = fl.class_error(module_name, fmu, name)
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


def build_fmu(
    name: str,
    script: Path,
    out_dir: Path,
    loader: Path | None = None,
    fmi_version: int = 2,
) -> Path:
    """Build one FMU (FMI ``fmi_version``) from ``script`` into ``out_dir`` and return the ``.fmu`` path.

    The FMU gets the native loader (``loader``: an already compiled one of that version, else
    compiled here).
    """
    fl = flavor(fmi_version)
    script = script_path(Path(script))
    if not script.is_file():
        raise BuildError(f"{name}: slave script {script} not found")
    target = pack_slave(name, script, out_dir, fl)
    fl.make_native_loadable(target, loader)
    return target


def fmu_names(names: list[str] | None = None) -> list[str]:
    """``names`` (default: every FMU of :data:`FMUS`), checked: an unknown one is a :exc:`~iwip_fmu.errors.BuildError`."""
    names = list(FMUS) if names is None else list(names)
    unknown = [n for n in names if n not in FMUS]
    if unknown:
        raise BuildError(f"unknown FMU(s) {unknown}; known: {sorted(FMUS)}")
    return names


def build_fmus(
    out_dir: Path = DEFAULT_OUT,
    names: list[str] | None = None,
    fmi_version: int | str = 2,
) -> dict[str, Path]:
    """Build the FMUs of :data:`FMUS` (or only ``names``) into ``out_dir``; returns name -> path.

    ``fmi_version`` 2 (pythonfmu) or 3 (pythonfmu3), or ``"both"``: FMI 2.0 into
    ``out_dir / "fmi2"`` and FMI 3.0 into ``out_dir / "fmi3"`` (same file names), returned as
    ``"fmi2/<name>"`` / ``"fmi3/<name>"`` -> path. A relative ``out_dir`` is taken relative
    to the current directory; the default is ``fmus/build`` under the current folder.
    """
    names = fmu_names(names)
    if fmi_version == "both":
        return {
            f"fmi{v}/{n}": p
            for v in FLAVORS
            for n, p in build_fmus(Path(out_dir) / f"fmi{v}", names, v).items()
        }
    fl = flavor(fmi_version)
    if fl.version == 3:
        fmi3.pythonfmu3_dir()
    with tempfile.TemporaryDirectory(prefix="iwip_fmu_loader_") as tmp:
        lib = fl.compile_loader(Path(tmp) / "loader.so")
        return {n: build_fmu(n, FMUS[n], Path(out_dir), lib, fl.version) for n in names}
