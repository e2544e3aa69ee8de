"""Scenario files (TOML) for the co-simulation master.

A scenario says how long and with which coupling scheme to run, which parameters and
start values each component gets (by FMU variable name), which timed events happen and
which extra variables to record::

    description = "..."
    [simulation]
    stop_time = 30.0                # [s], a multiple of step
    step = 1e-3                     # communication step [s], > 0
    scheme = "gauss-seidel"         # or "jacobi"
    system = "../SystemStructure.ssd"   # optional, relative to the scenario file
    [plant]                         # start values by FMU variable name (initial state too)
    theta1_0 = 0.05
    [controller]
    preset = "paper-torque"         # iwip_fmu.model.controller.PRESETS -> k1, k2, alpha1, reading
    use_observer = true
    [observer]
    phi = 5.0
    [[pulse]]                       # rectangular pulse added to an unconnected Real input
    target = "plant.d1"
    start = 10.0
    duration = 0.05
    magnitude = 0.5
    [[change]]                      # set a tunable parameter or an unconnected input at a time
    time = 15.0
    target = "plant.d2"
    value = 0.01
    [output]
    extra = ["controller.sigma", "controller.theta1d"]

Explicit keys in a component table win over the preset's values. ``reading`` may be given
as ``"torque"`` / ``"acceleration"`` or as the integer 0 / 1. The master sets the
controller's sample time ``h`` to the communication step and the observer's ``tau_lag`` to
0 for Gauss-Seidel, 1 for Jacobi, unless the scenario sets them.

Event times are mapped to steps by ``round(t / step)`` (:mod:`iwip_fmu.model.events`).
Every error is one :exc:`ScenarioError` naming the file, the key and what was expected.
Names are checked twice, on purpose: here against the declaration tables of the FMUs the
system structure names (:func:`static_interface`, :data:`iwip_fmu.model.variables.SPECS`;
parsing never loads an FMU), and by the master against the loaded FMUs' modelDescriptions
before the first FMI call (:meth:`iwip_fmu.orchestration.scenario.Scenario.check` with ``fmus``).
"""

from __future__ import annotations

import functools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from iwip_fmu.errors import IwipError
from iwip_fmu.model.controller import PRESETS, READINGS
from iwip_fmu.model.events import Pulse
from iwip_fmu.model.variables import SPECS

from . import checks
from .ssp import SystemStructure, as_system

SCHEMES = ("gauss-seidel", "jacobi")
#: Folder of the shipped scenarios.
SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"


class ScenarioError(IwipError):
    """A scenario is invalid; the message names the file, the key and what was expected."""


#: ``{component: {variable: info} or None}``: what the checks know of each component. ``info``
#: has ``causality``, ``variability`` and ``type``: a :class:`iwip_fmu.model.variables.Var` of
#: the declaration tables at parse time, the loaded FMU's variable at run time. None: the
#: component's FMU has no declaration table; its names are checked by the master only.
Interface = dict[str, dict[str, Any] | None]

#: component -> FMU model name of the shipped SSD
_SHIPPED_MODELS = {
    "plant": "IWIPPlant",
    "controller": "STWController",
    "observer": "DisturbanceObserver",
}


def spec_interface(models: dict[str, str]) -> Interface:
    """``{component: FMU model name}`` -> the interface declared in :data:`iwip_fmu.model.variables.SPECS`.

    Needs no built FMU. A component whose model has no declaration table maps to None.
    """
    return {
        comp: {v.name: v for v in SPECS[model].variables} if model in SPECS else None
        for comp, model in models.items()
    }


def static_interface(system: SystemStructure | str | Path | None = None) -> Interface:
    """The declared interface of the FMUs that ``system`` (a structure, a path, or None for
    the shipped SSD) names.

    Each component maps to the declaration table of the FMU its SSD ``source`` names (the
    file stem is the model name), so the gateway SSD gives the ``HardwareGateway``
    interface without built FMUs. Raises :class:`iwip_fmu.orchestration.ssp.SspError` for an
    unreadable SSD.
    """
    s = as_system(system)
    return spec_interface({c: Path(comp.source).stem for c, comp in s.components.items()})


#: Interface of the shipped SSD, from the declaration tables.
STATIC_INTERFACE: Interface = spec_interface(_SHIPPED_MODELS)

#: Integer variables that also accept a name: ``{(component, variable): {name: value}}``.
ALIASES: dict[tuple[str, str], dict[str, int]] = {
    ("controller", "reading"): {r: i for i, r in enumerate(READINGS)}
}


@dataclass(frozen=True)
class Change:
    """Set ``target`` (``"component.variable"``) to ``value`` at ``time`` (step ``round(time/h)``)."""

    time: float
    target: str
    value: Any


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (see the module docstring for the file format).

    Attributes
    ----------
    source : str
        File (or label) it came from; used in every error message.
    description : str
        Free text from the file.
    stop_time, step : float
        [s]; ``stop_time`` is a multiple of ``step``.
    scheme : str
        ``"gauss-seidel"`` or ``"jacobi"``.
    system : Path or None
        System structure (``.ssd``, folder or ``.ssp``); None = the shipped one.
    start_values : dict
        ``{component: {variable: value}}`` with presets expanded and aliases resolved.
    presets : dict
        ``{component: preset name}`` as given (informational).
    pulses : tuple of Pulse
        Additive input pulses, in file order.
    changes : tuple of Change
        Variable changes at given times, in file order.
    extra_outputs : tuple of str
        ``"component.variable"`` recorded in addition to the connected signals.
    """

    source: str
    description: str = ""
    stop_time: float = 30.0
    step: float = 1e-3
    scheme: str = "gauss-seidel"
    system: Path | None = None
    start_values: dict[str, dict[str, Any]] = field(default_factory=dict)
    presets: dict[str, str] = field(default_factory=dict)
    pulses: tuple[Pulse, ...] = ()
    changes: tuple[Change, ...] = ()
    extra_outputs: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """Short name: the file stem of ``source``."""
        return Path(self.source).stem

    @property
    def n_steps(self) -> int:
        """Number of communication steps."""
        return round(self.stop_time / self.step)

    @property
    def event_times(self) -> list[float]:
        """Sorted distinct start times of the pulses and times of the changes [s]."""
        return sorted({p.start for p in self.pulses} | {c.time for c in self.changes})

    def value(self, component: str, variable: str, default: Any = None) -> Any:
        """Start value the scenario gives ``component.variable`` (or ``default``)."""
        return self.start_values.get(component, {}).get(variable, default)

    @classmethod
    def from_dict(
        cls,
        d: dict,
        source: str = "<dict>",
        base_dir: str | Path | None = None,
        interface: Interface | None = None,
        fmu_dir: str | Path | None = None,
    ) -> Scenario:
        """Validate a scenario given as a dict (the parsed TOML) and build it.

        Parameters
        ----------
        d : dict
            Same structure as the TOML file.
        source : str
            Named in error messages.
        base_dir : path, optional
            Folder against which ``simulation.system`` resolves (default: current folder).
        interface : Interface, optional
            Variables to check names against; default: :func:`static_interface` of the
            scenario's system (read here). The master re-checks against its FMUs before a run.
        fmu_dir : path, optional
            Unused (names are checked against the declaration tables, never against built
            FMUs); accepted for existing callers.
        """
        base = Path(base_dir) if base_dir is not None else Path.cwd()
        return _parse(d, source, base, interface)

    def check(self, interface: Interface, fmus: dict[str, str | Path] | None = None) -> None:
        """Check component and variable names, causalities and types against ``interface``.

        ``fmus`` (``{component: FMU file}``): the FMUs ``interface`` was read from, named in
        the message (the master's check against the modelDescriptions). Raises
        :exc:`ScenarioError` naming the file and key.
        """
        _check_names(self, interface, fmus)


def shipped_path(name_or_path: str | Path, folder: Path, kind: str, error: type[Exception]) -> Path:
    """A file from a path or the name of a shipped ``kind`` file in ``folder`` (``.toml`` optional).

    Raises ``error`` listing the shipped names when neither exists.
    """
    p = Path(name_or_path)
    if p.is_file():
        return p
    for cand in (folder / p.name, folder / f"{p.name}.toml"):
        if cand.is_file():
            return cand
    shipped = ", ".join(sorted(q.stem for q in folder.glob("*.toml")))
    raise error(f"{name_or_path}: no such {kind} file or shipped {kind} (shipped: {shipped})")


def read_toml(path: Path, error: type[Exception]) -> dict:
    """Parse a TOML file; syntax and read errors raise ``error`` naming the file."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: TOML syntax error: {e}") from None
    except OSError as e:
        raise error(f"{path}: cannot read: {e}") from None


def scenario_path(name_or_path: str | Path) -> Path:
    """A scenario file path from a path or the name of a shipped scenario (with or without ``.toml``)."""
    return shipped_path(name_or_path, SCENARIO_DIR, "scenario", ScenarioError)


def list_scenarios() -> list[str]:
    """Names of the shipped scenarios."""
    return sorted(q.stem for q in SCENARIO_DIR.glob("*.toml"))


def scenario_system(name_or_path: str | Path) -> Path | None:
    """The system structure a scenario file names (``[simulation] system``, resolved against
    the file's folder), None for the shipped one; what a command reads before the scenario
    is checked against its interface. Raises :exc:`ScenarioError` as :func:`load_scenario`."""
    p = scenario_path(name_or_path)
    return _system_of(read_toml(p, ScenarioError), str(p), p.parent)


def load_scenario(
    path: str | Path, interface: Interface | None = None, fmu_dir: str | Path | None = None
) -> Scenario:
    """Load and validate a TOML scenario (a path or the name of a shipped scenario).

    ``interface`` (default: :func:`static_interface` of the scenario's system): see
    :meth:`iwip_fmu.orchestration.scenario.Scenario.from_dict`; ``fmu_dir`` is unused, accepted for existing callers.

    Raises
    ------
    ScenarioError
        Unreadable file, TOML syntax error or any invalid key/value (the message names the
        file, the key and what was expected).
    """
    p = scenario_path(path)
    d = read_toml(p, ScenarioError)
    return Scenario.from_dict(d, source=str(p), base_dir=p.parent, interface=interface)


# --------------------------------------------------------------------------- parsing


# the typed-value checks (checks.py), raising ScenarioError
_suggest = checks.suggest
_unknown = functools.partial(checks.unknown, error=ScenarioError)
_number = functools.partial(checks.number, error=ScenarioError)
_string = functools.partial(checks.string, error=ScenarioError)
_table = functools.partial(checks.table, error=ScenarioError)
_array = functools.partial(checks.array, error=ScenarioError)
_split = functools.partial(checks.split_target, error=ScenarioError)


_SIM_KEYS = ("stop_time", "step", "scheme", "system")
_PULSE_KEYS = ("target", "start", "duration", "magnitude")
_CHANGE_KEYS = ("time", "target", "value")
_OUTPUT_KEYS = ("extra",)


def _event_tables(src: str, d: dict, name: str, keys):
    """``(label, table)`` of each ``[[name]]`` entry, checked to have exactly ``keys``."""
    for i, t in enumerate(_array(src, name, d.get(name, []))):
        w = f"[[{name}]] #{i + 1}"
        _table(src, w, t)
        for k in t:
            if k not in keys:
                raise _unknown(src, w, k, keys)
        for k in keys:
            if k not in t:
                raise ScenarioError(f"{src}: {w}: missing key {k!r} (expected {', '.join(keys)})")
        yield w, t


def _system_of(d: dict, src: str, base_dir: Path) -> Path | None:
    """``[simulation] system`` resolved against ``base_dir`` and checked to exist (None: absent)."""
    _table(src, "top level", d)
    sim = _table(src, "[simulation]", d.get("simulation", {}))
    if "system" not in sim:
        return None
    system = (base_dir / _string(src, "[simulation] system", sim["system"])).resolve()
    if not system.exists():
        raise ScenarioError(
            f"{src}: [simulation] system: expected an existing .ssd, folder or .ssp, got {sim['system']!r} ({system})"
        )
    return system


def _parse(d: dict, src: str, base_dir: Path, interface: Interface | None) -> Scenario:
    system = _system_of(d, src, base_dir)
    sim = d.get("simulation", {})
    for k in sim:
        if k not in _SIM_KEYS:
            raise _unknown(src, "[simulation]", k, _SIM_KEYS)
    stop = _number(src, "[simulation] stop_time", sim.get("stop_time", 30.0), positive=True)
    step = _number(src, "[simulation] step", sim.get("step", 1e-3), positive=True)
    n = round(stop / step)
    if n < 1 or abs(n * step - stop) > 1e-9 * max(1.0, stop):
        raise ScenarioError(
            f"{src}: [simulation] stop_time: expected a multiple of step = {step!r}, got {stop!r}"
        )
    scheme = _string(src, "[simulation] scheme", sim.get("scheme", "gauss-seidel"))
    if scheme not in SCHEMES:
        raise ScenarioError(
            f"{src}: [simulation] scheme: expected one of {', '.join(SCHEMES)}, got {scheme!r}"
        )
    if interface is None:
        interface = static_interface(system)
    top_keys = ("description", "simulation", "output", "pulse", "change") + tuple(interface)
    for k in d:
        if k not in top_keys:
            raise _unknown(src, "top level", k, top_keys)
    description = _string(src, "description", d.get("description", ""))

    start_values: dict[str, dict[str, Any]] = {}
    presets: dict[str, str] = {}
    for comp in interface:
        if comp not in d:
            continue
        tab = _table(src, f"[{comp}]", d[comp])
        vals: dict[str, Any] = {}
        if "preset" in tab:
            name = _string(src, f"[{comp}] preset", tab["preset"])
            declared = interface[comp] or {}
            if comp != "controller" and not ("k1" in declared and "reading" in declared):
                raise ScenarioError(f"{src}: [{comp}] preset: presets apply to the controller only")
            if name not in PRESETS:
                raise ScenarioError(
                    f"{src}: [{comp}] preset: expected one of {', '.join(PRESETS)}, got {name!r}"
                )
            g = PRESETS[name]
            vals.update(k1=g.k1, k2=g.k2, alpha1=g.alpha1, reading=READINGS.index(g.reading))
            presets[comp] = name
        for k, v in tab.items():
            if k == "preset":
                continue
            alias = ALIASES.get((comp, k))
            if alias is not None and isinstance(v, str):
                if v not in alias:
                    raise ScenarioError(
                        f"{src}: [{comp}] {k}: expected one of {', '.join(alias)} or an integer, got {v!r}"
                    )
                v = alias[v]
            vals[k] = v
        start_values[comp] = vals

    pulses = []
    for w, pd in _event_tables(src, d, "pulse", _PULSE_KEYS):
        pulses.append(
            Pulse(
                _string(src, f"{w} target", pd["target"]),
                _number(src, f"{w} start", pd["start"], nonneg=True),
                _number(src, f"{w} duration", pd["duration"], positive=True),
                _number(src, f"{w} magnitude", pd["magnitude"]),
            )
        )
    changes = []
    for w, cd in _event_tables(src, d, "change", _CHANGE_KEYS):
        t = _number(src, f"{w} time", cd["time"], nonneg=True)
        target = _string(src, f"{w} target", cd["target"])
        v = cd["value"]
        comp, _, var = target.partition(".")
        alias = ALIASES.get((comp, var))
        if alias is not None and isinstance(v, str) and v in alias:
            v = alias[v]
        changes.append(Change(t, target, v))
    for i, ev in enumerate(pulses):
        if round(ev.start / step) > n:
            raise ScenarioError(
                f"{src}: [[pulse]] #{i + 1} start: expected a time <= stop_time = {stop!r}, got {ev.start!r}"
            )
    for i, ch in enumerate(changes):
        if round(ch.time / step) > n:
            raise ScenarioError(
                f"{src}: [[change]] #{i + 1} time: expected a time <= stop_time = {stop!r}, got {ch.time!r}"
            )

    out = _table(src, "[output]", d.get("output", {}))
    for k in out:
        if k not in _OUTPUT_KEYS:
            raise _unknown(src, "[output]", k, _OUTPUT_KEYS)
    extra = out.get("extra", [])
    if not isinstance(extra, list):
        raise ScenarioError(
            f'{src}: [output] extra: expected a list of "component.variable" strings, got {extra!r}'
        )
    extra = tuple(_string(src, f"[output] extra[{i}]", e) for i, e in enumerate(extra))

    sc = Scenario(
        src,
        description,
        stop,
        step,
        scheme,
        system,
        start_values,
        presets,
        tuple(pulses),
        tuple(changes),
        extra,
    )
    _check_names(sc, interface)
    return sc


def _check_value(src: str, where: str, info: Any, v: Any) -> None:
    t = info.type
    ok = {
        "Real": isinstance(v, (int, float)) and not isinstance(v, bool),
        "Integer": isinstance(v, int) and not isinstance(v, bool),
        "Enumeration": isinstance(v, int) and not isinstance(v, bool),
        "Boolean": isinstance(v, bool),
        "String": isinstance(v, str),
    }.get(t, False)
    if not ok:
        want = {
            "Real": "a number",
            "Integer": "an integer",
            "Enumeration": "an integer",
            "Boolean": "true or false",
            "String": "a string",
        }.get(t, t)
        raise ScenarioError(
            f"{src}: {where}: expected {want} ({t} variable), got {type(v).__name__} {v!r}"
        )


def _check_names(
    sc: Scenario, interface: Interface, fmus: dict[str, str | Path] | None = None
) -> None:
    src = sc.source

    def fail(comp: str, msg: str) -> ScenarioError:
        if fmus and comp in fmus:
            msg += f" (modelDescription of {fmus[comp]})"
        return ScenarioError(msg)

    def split(where: str, target: str):
        try:
            return _split(src, where, target, interface)
        except ScenarioError as e:
            raise fail(target.partition(".")[0], str(e)) from None

    for comp, vals in sc.start_values.items():
        if comp not in interface:
            raise ScenarioError(
                f"{src}: [{comp}]: unknown component{_suggest(comp, interface)}; expected one of: {', '.join(interface)}"
            )
        declared = interface[comp]
        if declared is None:  # no declaration table: the master checks against the FMU
            continue
        for k, v in vals.items():
            where = f"[{comp}] {k}"
            if k not in declared:
                allowed = [n for n, i in declared.items() if i.causality in ("parameter", "input")]
                raise fail(
                    comp,
                    f"{src}: {where}: unknown key{_suggest(k, allowed)}; expected a parameter or input of {comp!r}: {', '.join(allowed)}",
                )
            info = declared[k]
            if info.causality not in ("parameter", "input") or info.variability == "constant":
                raise fail(
                    comp,
                    f"{src}: {where}: expected a parameter or input, but {comp}.{k} has causality {info.causality!r}",
                )
            try:
                _check_value(src, where, info, v)
            except ScenarioError as e:
                raise fail(comp, str(e)) from None
    for i, p in enumerate(sc.pulses):
        where = f"[[pulse]] #{i + 1} target"
        comp, var, info = split(where, p.target)
        if info is None:
            continue
        if info.causality != "input" or info.type != "Real":
            raise fail(
                comp,
                f"{src}: {where}: expected a Real input, but {p.target} is a {info.type} {info.causality}",
            )
    for i, c in enumerate(sc.changes):
        where = f"[[change]] #{i + 1} target"
        comp, var, info = split(where, c.target)
        if info is None:
            continue
        if info.causality == "parameter":
            if info.variability != "tunable":
                raise fail(
                    comp,
                    f"{src}: {where}: expected a tunable parameter or an input, but {c.target} is a {info.variability} parameter (set it in [{comp}] instead)",
                )
        elif info.causality != "input":
            raise fail(
                comp,
                f"{src}: {where}: expected a tunable parameter or an input, but {c.target} has causality {info.causality!r}",
            )
        if (
            info.type == "Real"
            and isinstance(c.value, (int, float))
            and not isinstance(c.value, bool)
        ):
            continue  # NaN/inf allowed on purpose: they test the FMUs' error paths
        try:
            _check_value(src, f"[[change]] #{i + 1} value", info, c.value)
        except ScenarioError as e:
            raise fail(comp, str(e)) from None
    for i, name in enumerate(sc.extra_outputs):
        comp, var, info = split(f"[output] extra[{i}]", name)
        if info is not None and info.type != "Real":
            raise fail(
                comp,
                f"{src}: [output] extra[{i}]: expected a Real variable, but {name} is {info.type}",
            )
