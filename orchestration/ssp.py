"""Reading and packing the SSP 1.0 system structure (``SystemStructure.ssd``).

The SSD is the single source of the wiring: the fmpy master (:mod:`iwip_fmu.orchestration.master`)
reads its components and connections from here, and third-party SSP importers (ecos,
libcosim) load the same file, either from a folder holding ``SystemStructure.ssd`` and
``resources/*.fmu`` or from an ``.ssp`` zip made by :func:`pack_ssp`.

Swapping the plant for another FMU with the same interface is one line: the ``source``
attribute of the ``plant`` component.

A command reads the SSD once (:func:`read_ssd`) and hands the :class:`SystemStructure` on to
the scenario checks, ``ensure_fmus`` and the master; :meth:`iwip_fmu.orchestration.ssp.SystemStructure.fmu_paths`
resolves every component's FMU once per structure and FMU folder. Reading never touches an
FMU: the schema check reads the SSP 1.0 XSDs that fmpy installs as files, without importing
fmpy (the parse path stays clear of the FMI host side, see the import contracts).
"""

from __future__ import annotations

import atexit
import functools
import importlib.util
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlparse
from urllib.request import url2pathname

from lxml import etree

from iwip_fmu.errors import IwipError
from iwip_fmu.export.builder import DEFAULT_OUT

#: The shipped system structure.
SSD_PATH = Path(__file__).resolve().parent / "SystemStructure.ssd"
#: Default folder of the built FMUs: ``fmus/build`` under the current folder, the folder
#: ``iwip-fmu build`` writes (the same object as :data:`iwip_fmu.export.builder.DEFAULT_OUT`).
DEFAULT_FMU_DIR = DEFAULT_OUT

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
}


#: ``(ssp path, size, mtime_ns) -> extraction folder``: one extraction per file and process
#: (each new copy of a pythonfmu FMU would map one more copy of its library); removed at exit.
_SSP_EXTRACTED: dict[tuple, Path] = {}


@atexit.register
def _remove_extracted() -> None:
    for d in _SSP_EXTRACTED.values():
        shutil.rmtree(d, ignore_errors=True)


class SspError(IwipError):
    """The system structure cannot be read or does not match the FMUs (message names the file)."""


@dataclass(frozen=True)
class Component:
    """One ``ssd:Component``: instance ``name``, ``source`` URI and its connectors ``{name: kind}``."""

    name: str
    source: str
    connectors: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Connection:
    """One ``ssd:Connection`` from ``start`` (``(element, connector)``) to ``end``."""

    start_element: str
    start_connector: str
    end_element: str
    end_connector: str

    @property
    def start(self) -> str:
        return f"{self.start_element}.{self.start_connector}"

    @property
    def end(self) -> str:
        return f"{self.end_element}.{self.end_connector}"


@dataclass(frozen=True)
class SystemStructure:
    """The parsed SSD.

    Attributes
    ----------
    path : Path
        The ``.ssd`` file read (inside a temporary folder for an ``.ssp``).
    origin : Path
        What the user passed: the ``.ssd``, its folder or the ``.ssp``.
    name : str
        ``SystemStructureDescription/@name``.
    components : dict
        ``{instance name: Component}`` in document order.
    connections : tuple of Connection
        In document order.
    """

    path: Path
    origin: Path
    name: str
    components: dict[str, Component]
    connections: tuple[Connection, ...]
    #: ``{fmu_dir key: {component: Path}}``: the resolved FMU paths (:meth:`SystemStructure.fmu_paths`).
    _paths: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def base_dir(self) -> Path:
        """Folder against which relative ``source`` URIs resolve (the SSD's folder)."""
        return self.path.parent

    def fmu_paths(self, fmu_dir: str | Path | None = None) -> dict[str, Path]:
        """``{component: path of its FMU}`` in SSD order, resolved once per ``fmu_dir``.

        With ``fmu_dir`` given, ``resources/X.fmu`` resolves to ``fmu_dir/X.fmu``. Otherwise
        relative to the SSD's folder if that file exists (a folder/.ssp with ``resources/``),
        else to :data:`DEFAULT_FMU_DIR`; a ``file:`` URI is taken as is. The answer is kept
        for the life of this structure (building the FMUs into that folder does not change
        it); read the SSD again to see FMUs placed next to it later.
        """
        key = None if fmu_dir is None else str(Path(fmu_dir))
        paths = self._paths.get(key)
        if paths is None:
            paths = self._paths[key] = {
                c: self._resolve(comp.source, fmu_dir) for c, comp in self.components.items()
            }
        return dict(paths)

    def resolve_source(self, component: str, fmu_dir: str | Path | None = None) -> Path:
        """Path of the FMU of ``component`` (see :meth:`SystemStructure.fmu_paths`)."""
        return self.fmu_paths(fmu_dir)[component]

    def _resolve(self, src: str, fmu_dir: str | Path | None) -> Path:
        if src.startswith("file:"):
            return Path(url2pathname(urlparse(src).path))
        name = Path(src).name
        if fmu_dir is not None:
            return Path(fmu_dir) / name
        local = self.base_dir / src
        if local.exists():
            return local
        return DEFAULT_FMU_DIR / name


@functools.cache
def _schema() -> etree.XMLSchema | None:
    """The SSP 1.0 ``SystemStructureDescription.xsd`` fmpy installs (read as a file: fmpy is
    not imported); None if it is not there or not loadable (the SSD is then not schema-checked)."""
    spec = importlib.util.find_spec("fmpy")
    if spec is None or not spec.submodule_search_locations:
        return None
    xsd = (
        Path(next(iter(spec.submodule_search_locations)))
        / "ssp/schema/SystemStructureDescription.xsd"
    )
    try:
        return etree.XMLSchema(file=str(xsd))
    except (etree.XMLSchemaParseError, OSError):
        return None


def _validate(root, where: Path) -> None:
    schema = _schema()
    if schema is None or schema.validate(root):
        return
    log = "".join(
        f"\n{e.level_name} (line {e.line}, column {e.column}): {e.message}"
        for e in schema.error_log
    )
    raise SspError(f"{where}: Failed to validate SystemStructure.ssd:{log}")


def as_system(ssd: SystemStructure | str | Path | None = None) -> SystemStructure:
    """``ssd`` if it is a :class:`SystemStructure` already, else :func:`read_ssd` of it (None:
    the shipped :data:`SSD_PATH`). For callers that take either; a command reads once and
    passes the structure on."""
    if isinstance(ssd, SystemStructure):
        return ssd
    return read_ssd(ssd if ssd is not None else SSD_PATH)


def read_ssd(path: str | Path = SSD_PATH, validate: bool = True) -> SystemStructure:
    """Read a system structure from an ``.ssd`` file, a folder holding ``SystemStructure.ssd``
    or an ``.ssp`` zip (extracted to a temporary folder that lives as long as the process).

    Raises
    ------
    SspError
        Missing/unreadable file, XML or schema error, duplicate or unknown component in a
        connection, connection to a connector the component does not declare.
    """
    origin = Path(path)
    p = origin
    if p.is_dir():
        p = p / "SystemStructure.ssd"
    elif p.suffix.lower() == ".ssp":
        if not p.is_file():
            raise SspError(f"{p}: no such SSP file")
        st = p.stat()
        key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
        tmp = _SSP_EXTRACTED.get(key)
        if tmp is None or not tmp.is_dir():
            tmp = Path(tempfile.mkdtemp(prefix="iwip-ssp-"))
            try:
                with zipfile.ZipFile(p) as zf:
                    zf.extractall(tmp)
            except (zipfile.BadZipFile, OSError) as e:
                shutil.rmtree(tmp, ignore_errors=True)
                raise SspError(f"{p}: not a valid SSP (zip) file: {e}") from None
            _SSP_EXTRACTED[key] = tmp
        p = tmp / "SystemStructure.ssd"
        if not p.is_file():
            raise SspError(f"{origin}: the SSP holds no SystemStructure.ssd")
    if not p.is_file():
        raise SspError(f"{p}: no such system structure file")
    try:
        root = etree.parse(str(p)).getroot()
    except (etree.XMLSyntaxError, OSError) as e:
        raise SspError(f"{p}: cannot parse the SSD: {e}") from None
    if validate:
        _validate(root, p)
    system = root.find("ssd:System", NS)
    if system is None:
        raise SspError(f"{p}: no ssd:System element")
    components: dict[str, Component] = {}
    for c in system.findall("ssd:Elements/ssd:Component", NS):
        name, source = c.get("name"), c.get("source")
        if name in components:
            raise SspError(f"{p}: duplicate component name {name!r}")
        ctype = c.get("type", "application/x-fmu-sharedlibrary")
        if ctype != "application/x-fmu-sharedlibrary":
            raise SspError(
                f"{p}: component {name!r}: only FMU components are supported, got type {ctype!r}"
            )
        conns = {
            k.get("name"): k.get("kind") for k in c.findall("ssd:Connectors/ssd:Connector", NS)
        }
        components[name] = Component(name, source, conns)
    connections = []
    for c in system.findall("ssd:Connections/ssd:Connection", NS):
        con = Connection(
            c.get("startElement"),
            c.get("startConnector"),
            c.get("endElement"),
            c.get("endConnector"),
        )
        for elem, conn, end in (
            (con.start_element, con.start_connector, "start"),
            (con.end_element, con.end_connector, "end"),
        ):
            if elem is None:
                raise SspError(
                    f"{p}: connection {con.start} -> {con.end}: connections to the system boundary are not supported"
                )
            if elem not in components:
                raise SspError(
                    f"{p}: connection {con.start} -> {con.end}: unknown {end} element {elem!r} (components: {', '.join(components)})"
                )
            declared = components[elem].connectors
            if declared and conn not in declared:
                raise SspError(
                    f"{p}: connection {con.start} -> {con.end}: component {elem!r} declares no connector {conn!r}"
                )
        connections.append(con)
    ends = [c.end for c in connections]
    dup = sorted({e for e in ends if ends.count(e) > 1})
    if dup:
        raise SspError(f"{p}: input(s) {', '.join(dup)} connected more than once")
    return SystemStructure(p, origin, root.get("name", ""), components, tuple(connections))


def pack_ssp(
    fmu_dir: str | Path, out_path: str | Path, ssd: SystemStructure | str | Path = SSD_PATH
) -> Path:
    """Write an ``.ssp`` (zip) holding ``SystemStructure.ssd`` and ``resources/<X>.fmu``.

    Every component's FMU is taken from ``fmu_dir`` by the file name of its ``source``;
    the SSD is copied unchanged, so its ``resources/X.fmu`` URIs resolve inside the zip.
    Returns ``out_path``.

    Raises
    ------
    SspError
        A component's FMU is missing from ``fmu_dir``.
    """
    s = as_system(ssd)
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    members = []
    for name, comp in s.components.items():
        rel = comp.source
        if rel.startswith("file:") or Path(rel).is_absolute():
            raise SspError(
                f"{s.path}: component {name!r}: source {rel!r} is not relative, cannot be packed"
            )
        fmu = Path(fmu_dir) / Path(rel).name
        if not fmu.is_file():
            raise SspError(
                f"{fmu}: FMU of component {name!r} not found (build it with `iwip-fmu build`)"
            )
        members.append((fmu, rel))
    tmp = out.with_name(out.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.write(s.path, "SystemStructure.ssd")
        for fmu, rel in dict((r, (f, r)) for f, r in members).values():
            zf.write(fmu, rel)
    shutil.move(tmp, out)
    return out


def write_ssp_folder(
    fmu_dir: str | Path, out_dir: str | Path, ssd: SystemStructure | str | Path = SSD_PATH
) -> Path:
    """Write the unpacked form: ``out_dir/SystemStructure.ssd`` and ``out_dir/resources/*.fmu``."""
    s = as_system(ssd)
    out = Path(out_dir)
    (out / "resources").mkdir(parents=True, exist_ok=True)
    shutil.copyfile(s.path, out / "SystemStructure.ssd")
    for name, comp in s.components.items():
        fmu = Path(fmu_dir) / Path(comp.source).name
        if not fmu.is_file():
            raise SspError(
                f"{fmu}: FMU of component {name!r} not found (build it with `iwip-fmu build`)"
            )
        dest = out / comp.source
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(fmu, dest)
    return out
