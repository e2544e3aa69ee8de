"""Robustness campaigns on Dask: grid sweeps and Monte Carlo over scenarios (``iwip-fmu sweep``).

A **campaign** (TOML, ``orchestration/campaigns/``) expands a base scenario into cases; every
case is one run of the fmpy master (:mod:`iwip_fmu.orchestration.master`), executed on a Dask cluster
(a local cluster of worker processes by default, an existing scheduler with ``--scheduler``)
or serially in-process (``--workers 0``). Results: one table (Parquet + CSV), one row per case.

Campaign file
-------------
::

    description = "..."
    base = "paper_dostw"        # shipped scenario name, or a path relative to this file
    seed = 2024                 # campaign seed (random axes, per-case noise seeds)
    samples = 100               # random draws per grid point (required with random axes)
    success_tol = 0.1           # epsilon [rad] of the success criterion (default 0.1)
    success_hold = 1.0          # [s] it must stay within epsilon before the end (default 1.0)
    seed_target = "plant.seed"  # integer variable set to each case's seed ("" = leave it)

    [scenario]                  # deep-merged over the base scenario's TOML: tables merge,
    simulation = { stop_time = 6.0 }   # values and arrays ([[pulse]], [[change]]) replace
    [[scenario.pulse]]
    target = "plant.d1"
    start = 1.0
    duration = 0.05
    magnitude = 2.0

    [overrides]                 # fixed "target" = value for every case
    "plant.tau_max" = 5.0

    [[scheme]]                  # the schemes compared; every point runs once per scheme
    name = "STW"
    overrides = { "controller.use_observer" = false }
    [[scheme]]
    name = "DO-STW"
    overrides = { "controller.use_observer" = true }   # or "controller.preset" = "..."

    [[axis]]                    # grid axis: the cases are the product of the grid axes
    name = "plant.delay_steps"  # column name; also the target unless targets is given
    values = [0, 10, 20, 40]
    [[axis]]                    # random axis: drawn per point from the point's seed
    name = "model_scale"
    targets = ["plant.m", "plant.M"]    # several targets get the same drawn value
    relative = true             # the value multiplies each target's base value
    dist = "uniform"            # uniform: low, high | normal: mean, std [, low, high] (clipped)
    low = 0.75                  # | choice: values [, weights]
    high = 1.25

    [summary]                   # the summary figures (all optional)
    push = "push_impulse"       # column measuring the push (largest-recoverable-push figure)
    versus = ["mismatch", "plant.noise_std", "plant.delay_steps"]
    mismatch = ["plant.m", "plant.M"]   # relative axes; column mismatch = RMS of (factor - 1)
    map = ["controller.k1", "controller.k2"]   # two axes: success-rate heat map per scheme
    bins = 6                    # bins of a continuous axis in the figures

Targets: ``component.variable`` (a parameter or input of the FMU, checked against the
FMUs' modelDescriptions; ``controller.preset`` selects a preset and drops the base table's
k1/k2/alpha1/reading so the preset applies), ``simulation.stop_time|step|scheme``,
``push.start|time|duration|magnitude|target`` (every pulse of the scenario) and
``push.N.<field>`` (the N-th pulse, from 1). Values for Integer variables are rounded.
Overrides apply in the order base, ``[scenario]``, ``[overrides]``, the scheme's, the axes.

Cases: the grid points (product of grid axes, in file order, the last varying fastest)
times ``samples`` draws are the *points*; each point runs once per scheme, so
``case = point * n_schemes + scheme_index``. A point's random values and the case seed come
from ``numpy.random.SeedSequence([seed, point])``, so all schemes of a point see the same
draws and noise (paired comparison) and a case's inputs depend only on the campaign seed and
its index, never on the order in which workers run. Each case is built through
:meth:`Scenario.from_dict`, so every scenario check applies; a case the scenario checks
reject aborts the campaign before any run (:class:`CampaignError` naming the file, case,
values and key). A case that fails at run time (an FMU rejects a parameter, the loop
produces NaN) is a row with ``status = "failed"`` and its ``error``.

Success (the DFKI robustness benchmark's convention): the run completed and, after the last
event (end of the last pulse, time of the last change; t = 0 without events), |theta1|
returns within ``success_tol`` and stays there to the end, for at least ``success_hold``
seconds. ``recovery_time`` is the time from the last event to that return.

Largest recoverable push, per scheme and bin of a ``versus`` column (``summary.push``
measures the push; ``push_impulse`` = |magnitude x duration| of the strongest pulse), two
readings: *recovered in half the cases*, the largest push whose success rate, estimated by
an isotonic (non-increasing) regression of the bin's success flags on the push, is >= 50 %
(:func:`recoverable_push`); and *worst case*, the largest push among the bin's successes
that is smaller than the smallest push of any unsuccessful case of the bin
(:func:`largest_recoverable`). Either is a lower bound when the bin has no failure above it.
Continuous columns are cut into ``bins`` equal-width bins; columns with at most 12 distinct
values use the values.

Results
-------
``OUT/results.parquet`` and ``OUT/results.csv``, one row per case, in case order: ``case``,
``point``, ``sample``, ``scheme``, ``seed``; one column per axis (the drawn value; the factor
for a relative axis; the applied integer for an Integer target); ``push_impulse``,
``push_magnitude`` and ``mismatch`` when defined; ``status`` (``ok``, ``failed``: the run
raised, ``crashed``: the worker died running it), ``success``, ``recovery_time``,
``peak_abs_theta1_after_last_event``, ``error`` (the one-line message of a failed case),
``wall_time`` and ``cpu_time`` of the case on its worker [s] (the only columns that differ
between two runs of a campaign); then ``metrics.*``, the metrics of ``iwip-fmu run``
(:func:`iwip_fmu.orchestration.metrics.compute_metrics`) flattened: nested keys joined with ``.``,
list items numbered from 1 (``metrics.peak_abs_theta1_after_event.1.peak_abs_theta1``).
``OUT/summary.json``: per scheme the success rate, the rate per axis value or bin and the
largest recoverable push per bin; figures ``success_vs_axes.png``, ``largest_push.png``
(with ``[summary] versus``), ``success_map.png`` (with ``[summary] map``).

Execution and resume
--------------------
The FMUs (and the SSD) are read as bytes once and broadcast to the workers with
``Client.scatter``; each worker process writes them under its temp folder (a folder per
content hash, files created atomically), then loads them once through
:func:`iwip_fmu.orchestration.master.get_master` and re-instantiates them per case. No ctypes object
crosses a process boundary (fmpy #26). Finished cases are collected with ``as_completed``
and each is written at once, atomically, as ``OUT/journal/case-NNNNNN.json`` holding the
row and the case's key (a hash of its scenario, success settings and the FMUs' content).
A restart with the same ``--out`` skips the cases whose journal entry has the same key
(changed cases rerun; cases lost with a killed worker, status ``crashed``, rerun) and runs
the rest. The table (``results.parquet``, ``results.csv``), ``summary.json`` and the figures
are rebuilt from the journal at the end of every run.

What an interruption leaves: Ctrl-C (exit 130) or a killed coordinator loses only the cases
in flight (a journal entry is either complete or absent); a killed worker is replaced (the
nanny restarts it) and Dask reruns its cases, up to ``distributed.scheduler.allowed-failures``
deaths per case, after which the case is a ``crashed`` row; a lost scheduler (``--scheduler``)
stops the run with a :class:`CampaignError` (exit 1). In each case, rerunning with the same
``--out`` completes the campaign. With ``--scheduler`` the workers need this package
installed (the case function is :func:`run_case`); the FMUs travel with the tasks' data.
"""
from __future__ import annotations

import argparse
import contextlib
import copy
import functools
import hashlib
import itertools
import json
import math
import os
import socket
import sys
import tempfile
import time as _time
import tomllib
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..scenario import (STATIC_INTERFACE, Interface, Scenario, ScenarioError, _number, _split, _string, _table,
                       _unknown, scenario_path)
from ..ssp import SSD_PATH, read_ssd

#: Folder of the shipped campaigns.
CAMPAIGN_DIR = Path(__file__).resolve().parents[1] / "campaigns"

DISTRIBUTIONS = ("uniform", "normal", "choice")
_TOP_KEYS = ("description", "base", "seed", "samples", "success_tol", "success_hold", "seed_target",
             "scenario", "overrides", "scheme", "axis", "summary")
_AXIS_KEYS = ("name", "targets", "values", "dist", "low", "high", "mean", "std", "weights", "relative")
_SCHEME_KEYS = ("name", "overrides")
_SUMMARY_KEYS = ("push", "versus", "mismatch", "map", "bins")
_PULSE_FIELDS = {"start": "start", "time": "start", "duration": "duration", "magnitude": "magnitude", "target": "target"}
_SIM_TARGETS = ("stop_time", "step", "scheme")
#: Columns every row has before the axes (axis names must not collide with them).
ID_COLUMNS = ("case", "point", "sample", "scheme", "seed")
RESULT_COLUMNS = ("status", "success", "recovery_time", "peak_abs_theta1_after_last_event", "error", "wall_time",
                  "cpu_time")
#: push_impulse: |magnitude x duration| of the strongest pulse [N.m.s]; push_magnitude: largest
#: |magnitude| [N.m]; mismatch: RMS of (factor - 1) over the [summary] mismatch axes.
DERIVED_COLUMNS = ("push_impulse", "push_magnitude", "mismatch")


class CampaignError(ScenarioError):
    """A campaign is invalid; the message names the file, the key and what was expected."""


# --------------------------------------------------------------------------- campaign model


@dataclass(frozen=True)
class Axis:
    """One axis of a campaign: a grid (``values``) or a distribution (``dist``)."""

    name: str
    targets: tuple[str, ...]
    values: tuple | None = None  # grid values, or the choices of dist = "choice"
    dist: str | None = None
    params: dict = field(default_factory=dict)  # low/high/mean/std/weights
    relative: bool = False

    @property
    def is_grid(self) -> bool:
        return self.dist is None

    def draw(self, rng: np.random.Generator) -> Any:
        """One value of a random axis (Python scalar)."""
        p = self.params
        if self.dist == "uniform":
            return float(rng.uniform(p["low"], p["high"]))
        if self.dist == "normal":
            x = float(rng.normal(p["mean"], p["std"]))
            lo, hi = p.get("low", -math.inf), p.get("high", math.inf)
            return float(min(max(x, lo), hi))
        assert self.dist == "choice" and self.values is not None
        w = p.get("weights")
        i = int(rng.choice(len(self.values), p=None if w is None else np.asarray(w) / np.sum(w)))
        return self.values[i]


@dataclass(frozen=True)
class SchemeSpec:
    """A scheme to compare: a name and its ``{target: value}`` overrides."""

    name: str
    overrides: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Case:
    """One case: its identity, inputs and the validated scenario to run."""

    case: int
    point: int
    sample: int
    scheme: str
    seed: int
    inputs: dict  # {axis name: drawn value (the factor for relative axes)}
    derived: dict  # push_impulse, push_magnitude, mismatch
    scenario: Scenario
    key: str  # hash of what determines the result

    def row_inputs(self) -> dict:
        return {"case": self.case, "point": self.point, "sample": self.sample, "scheme": self.scheme,
                "seed": self.seed, **self.inputs, **self.derived}


@dataclass
class Campaign:
    """A validated campaign (see the module docstring for the file format)."""

    source: str
    description: str
    base_path: Path
    base_dict: dict  # the base scenario's TOML, [scenario] merged in
    seed: int
    samples: int
    success_tol: float
    success_hold: float
    seed_target: str
    overrides: dict
    schemes: tuple[SchemeSpec, ...]
    axes: tuple[Axis, ...]
    summary: dict
    interface: Interface

    @property
    def name(self) -> str:
        return Path(self.source).stem

    @property
    def grid_axes(self) -> list[Axis]:
        return [a for a in self.axes if a.is_grid]

    @property
    def random_axes(self) -> list[Axis]:
        return [a for a in self.axes if not a.is_grid]

    @property
    def n_points(self) -> int:
        n = 1
        for a in self.grid_axes:
            n *= len(a.values)
        return n * self.samples

    @property
    def n_cases(self) -> int:
        return self.n_points * len(self.schemes)

    def cases(self, fmu_id: str = "") -> list[Case]:
        """Every case, in case order, each validated through :meth:`Scenario.from_dict`.

        Raises :class:`CampaignError` (file, case, its values, the scenario's message) if
        the scenario checks reject a case.
        """
        out: list[Case] = []
        grid = list(itertools.product(*[a.values for a in self.grid_axes])) or [()]
        point = 0
        for gvals in grid:
            for sample in range(self.samples):
                ss = np.random.SeedSequence([self.seed, point])
                case_seed = int(ss.generate_state(1)[0] & 0x7FFFFFFF)
                rng = np.random.default_rng(ss)
                values: dict[str, Any] = {}
                gi = iter(gvals)
                for a in self.axes:  # grid values and draws, in file order
                    values[a.name] = next(gi) if a.is_grid else a.draw(rng)
                for si, sch in enumerate(self.schemes):
                    idx = point * len(self.schemes) + si
                    out.append(self._case(idx, point, sample, sch, case_seed, values, fmu_id))
                point += 1
        return out

    def _case(self, idx: int, point: int, sample: int, sch: SchemeSpec, seed: int, values: dict, fmu_id: str) -> Case:
        d = copy.deepcopy(self.base_dict)
        label = f"{self.source}[case {idx}]"
        where = f"{sch.name}, " + ", ".join(f"{k} = {_fmt(v)}" for k, v in values.items()) if values else sch.name
        if self.seed_target:
            _apply(d, self.seed_target, seed, self.interface)
        for t, v in self.overrides.items():
            _apply(d, t, v, self.interface)
        for t, v in sch.overrides.items():
            _apply(d, t, v, self.interface)
        inputs = {}
        for a in self.axes:
            v = values[a.name]
            if not a.relative and isinstance(v, float) and math.isfinite(v) and all(self._integer_target(t) for t in a.targets):
                v = int(round(v))  # the column holds the value applied to the Integer variable(s)
            inputs[a.name] = v
            for t in a.targets:
                vv = v
                if a.relative:
                    vv = float(v) * float(_base_value(d, t, self.interface, self.source, a.name))
                _apply(d, t, vv, self.interface)
        try:
            sc = Scenario.from_dict(d, source=label, base_dir=self.base_path.parent, interface=self.interface)
        except ScenarioError as e:
            raise CampaignError(f"{self.source}: case {idx} ({where}): {e}") from None
        derived: dict[str, Any] = {}
        if sc.pulses:
            strongest = max(sc.pulses, key=lambda p: abs(p.magnitude * p.duration))
            derived["push_impulse"] = abs(strongest.magnitude * strongest.duration)
            derived["push_magnitude"] = max(abs(p.magnitude) for p in sc.pulses)
        mm = self.summary.get("mismatch") or []
        if mm:
            derived["mismatch"] = math.sqrt(sum((float(values[n]) - 1.0) ** 2 for n in mm) / len(mm))
        key = _hash({"scenario": d, "tol": self.success_tol, "hold": self.success_hold, "fmu": fmu_id})
        return Case(idx, point, sample, sch.name, seed, inputs, derived, replace(sc, system=None), key)


    def _integer_target(self, target: str) -> bool:
        kind = _target_kind(self.source, "target", target, self.interface)
        return kind[0] == "var" and kind[3] is not None and kind[3].type in ("Integer", "Enumeration")


def _fmt(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else repr(v)


def _hash(x: Any) -> str:
    return hashlib.sha256(json.dumps(x, sort_keys=True, default=str).encode()).hexdigest()[:20]


# --------------------------------------------------------------------------- targets


def _target_kind(src: str, where: str, target: str, interface: Interface) -> tuple:
    """Classify and check a target: ("sim", key) | ("push", index or None, field) | ("var", comp, var, info)."""
    if not isinstance(target, str):
        raise CampaignError(f"{src}: {where}: expected a target string, got {target!r}")
    head, _, rest = target.partition(".")
    if head == "simulation":
        if rest not in _SIM_TARGETS:
            raise CampaignError(f"{src}: {where}: unknown simulation target {target!r}; expected simulation.{{{', '.join(_SIM_TARGETS)}}}")
        return ("sim", rest)
    if head == "push":
        parts = rest.split(".")
        idx = None
        if len(parts) == 2 and parts[0].isdigit() and int(parts[0]) >= 1:
            idx, parts = int(parts[0]), parts[1:]
        if len(parts) != 1 or parts[0] not in _PULSE_FIELDS:
            raise CampaignError(f"{src}: {where}: unknown push target {target!r}; expected push.FIELD or push.N.FIELD "
                                f"with FIELD one of {', '.join(_PULSE_FIELDS)} and N >= 1")
        return ("push", idx, _PULSE_FIELDS[parts[0]])
    comp, _, var = target.partition(".")
    if var == "preset" and comp in interface and "k1" in interface[comp]:
        return ("var", comp, var, None)
    try:
        comp, var, info = _split(src, where, target, interface)
    except ScenarioError as e:
        raise CampaignError(str(e)) from None
    if info.causality not in ("parameter", "input") or info.variability == "constant":
        raise CampaignError(f"{src}: {where}: expected a parameter or input, but {target} has causality {info.causality!r}")
    return ("var", comp, var, info)


def _apply(d: dict, target: str, value: Any, interface: Interface) -> None:
    """Set ``target`` to ``value`` in the scenario dict ``d`` (targets are checked at load)."""
    kind = _target_kind("<campaign>", "target", target, interface)
    if kind[0] == "sim":
        d.setdefault("simulation", {})[kind[1]] = value
    elif kind[0] == "push":
        _, idx, fld = kind
        pulses = d.get("pulse", [])
        if idx is not None and idx > len(pulses):
            raise CampaignError(f"target {target!r}: the scenario has {len(pulses)} pulse(s)")
        for p in (pulses if idx is None else [pulses[idx - 1]]):
            p[fld] = value
    else:
        _, comp, var, info = kind
        tab = d.setdefault(comp, {})
        if var == "preset":
            for k in ("k1", "k2", "alpha1", "reading"):
                tab.pop(k, None)
        elif info is not None and info.type in ("Integer", "Enumeration") and isinstance(value, float) and math.isfinite(value):
            value = int(round(value))
        tab[var] = value


def _base_value(d: dict, target: str, interface: Interface, src: str, axis: str) -> float:
    """The value a relative axis multiplies: the scenario's, else the FMU's start value."""
    kind = _target_kind(src, f"[[axis]] {axis!r} targets", target, interface)
    v = None
    if kind[0] == "sim":
        v = d.get("simulation", {}).get(kind[1])
    elif kind[0] == "push":
        _, idx, fld = kind
        pulses = d.get("pulse", [])
        if pulses:
            v = pulses[(idx or 1) - 1].get(fld) if (idx or 1) <= len(pulses) else None
    else:
        _, comp, var, _info = kind
        v = d.get(comp, {}).get(var)
        if v is None:
            v = _default_start(comp, var)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise CampaignError(f"{src}: [[axis]] {axis!r}: relative = true needs a numeric base value of {target!r} "
                            f"(set it in the base scenario or [overrides]), got {v!r}")
    return float(v)


@functools.lru_cache(maxsize=None)
def _default_start(comp: str, var: str) -> float | None:
    """Default of ``comp.var``: Table I for the model parameters (every FMU's default), else
    the start value in the built FMU's modelDescription (None if unknown)."""
    from iwip_fmu.model.params import DEFAULT, PARAM_INFO

    if var in PARAM_INFO:
        return getattr(DEFAULT, var)
    try:
        from ..master import load_fmu

        st = load_fmu(read_ssd(SSD_PATH).resolve_source(comp), comp).variables[var].start
        return float(st) if st not in (None, "") else None
    except Exception:
        return None


# --------------------------------------------------------------------------- loading


def campaign_path(name_or_path: str | Path) -> Path:
    """A campaign file from a path or a shipped campaign's name (with or without ``.toml``)."""
    from ..scenario import shipped_path

    return shipped_path(name_or_path, CAMPAIGN_DIR, "campaign", CampaignError)


def list_campaigns() -> list[str]:
    """Names of the shipped campaigns."""
    return sorted(q.stem for q in CAMPAIGN_DIR.glob("*.toml"))


def load_campaign(path: str | Path, interface: Interface | None = None, fmu_dir: str | Path | None = None) -> Campaign:
    """Load and validate a campaign file (a path or a shipped campaign's name).

    Names are checked against ``interface`` (default: the modelDescriptions of the FMUs in
    ``fmu_dir`` or ``fmus/build`` when built, else the static interface).
    Raises :class:`CampaignError` naming the file, the key and what was expected.
    """
    from ..scenario import read_toml

    p = campaign_path(path)
    d = read_toml(p, CampaignError)
    return campaign_from_dict(d, source=str(p), base_dir=p.parent, interface=interface, fmu_dir=fmu_dir)


def _merge(base: dict, patch: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in patch.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _int(src: str, where: str, v: Any, minimum: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise CampaignError(f"{src}: {where}: expected an integer, got {type(v).__name__} {v!r}")
    if minimum is not None and v < minimum:
        raise CampaignError(f"{src}: {where}: expected an integer >= {minimum}, got {v!r}")
    return v


def _wrap(fn, *a, **k):
    try:
        return fn(*a, **k)
    except CampaignError:
        raise
    except ScenarioError as e:
        raise CampaignError(str(e)) from None


def _overrides(src: str, where: str, v: Any, interface: Interface) -> dict:
    tab = _wrap(_table, src, where, v)
    for t in tab:
        _target_kind(src, f"{where} {t!r}", t, interface)
    return dict(tab)


def _fmu_interface(system: str | Path | None, fmu_dir: str | Path | None) -> Interface:
    """The FMUs' interface if they are built, else :data:`STATIC_INTERFACE` (the master re-checks)."""
    try:
        from ..master import interface_of_fmus

        return interface_of_fmus(system, fmu_dir)
    except Exception:
        return STATIC_INTERFACE


def campaign_from_dict(d: dict, source: str = "<dict>", base_dir: str | Path | None = None,
                       interface: Interface | None = None, fmu_dir: str | Path | None = None) -> Campaign:
    """Validate a campaign given as a dict (the parsed TOML) and build it."""
    src = source
    bdir = Path(base_dir) if base_dir is not None else Path.cwd()
    _wrap(_table, src, "top level", d)
    for k in d:
        if k not in _TOP_KEYS:
            raise CampaignError(str(_unknown(src, "top level", k, _TOP_KEYS)))
    if "base" not in d:
        raise CampaignError(f"{src}: base: missing key (expected a shipped scenario name or a scenario file path)")
    base_name = _wrap(_string, src, "base", d["base"])
    cand = bdir / base_name
    try:
        base_path = cand if cand.is_file() else scenario_path(base_name)
    except ScenarioError:
        raise CampaignError(f"{src}: base: expected a shipped scenario name or a scenario file (relative to {bdir}), "
                            f"got {base_name!r}") from None
    try:
        with open(base_path, "rb") as f:
            base_dict = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise CampaignError(f"{src}: base: cannot read the scenario {base_path}: {e}") from None
    patch = _wrap(_table, src, "[scenario]", d.get("scenario", {}))
    base_dict = _merge(base_dict, patch)
    if "system" in base_dict.get("simulation", {}):  # resolve against the base scenario's folder
        base_dict["simulation"]["system"] = str((base_path.parent / base_dict["simulation"]["system"]).resolve())
    if interface is None:
        sysp = base_dict.get("simulation", {}).get("system")
        interface = _fmu_interface(sysp, fmu_dir)
    # validate the merged base as a scenario (the campaign's own keys come on top)
    try:
        Scenario.from_dict(base_dict, source=f"{src} (base {base_path.name} + [scenario])", base_dir=base_path.parent, interface=interface)
    except ScenarioError as e:
        raise CampaignError(str(e)) from None

    description = _wrap(_string, src, "description", d.get("description", ""))
    seed = _int(src, "seed", d.get("seed", 0), 0)
    success_tol = _wrap(_number, src, "success_tol", d.get("success_tol", 0.1), positive=True)
    success_hold = _wrap(_number, src, "success_hold", d.get("success_hold", 1.0), nonneg=True)
    seed_target = _wrap(_string, src, "seed_target", d.get("seed_target", "plant.seed" if "seed" in interface.get("plant", {}) else ""))
    if seed_target:
        kind = _target_kind(src, "seed_target", seed_target, interface)
        if kind[0] != "var" or kind[3] is None or kind[3].type != "Integer":
            raise CampaignError(f"{src}: seed_target: expected an Integer parameter \"component.variable\" or \"\", got {seed_target!r}")
    overrides = _overrides(src, "[overrides]", d.get("overrides", {}), interface)

    schemes = []
    raw_s = d.get("scheme", [{"name": "default"}])
    if not isinstance(raw_s, list) or not raw_s:
        raise CampaignError(f"{src}: scheme: expected a non-empty array of tables ([[scheme]] with name, overrides)")
    for i, s in enumerate(raw_s):
        w = f"[[scheme]] #{i + 1}"
        _wrap(_table, src, w, s)
        for k in s:
            if k not in _SCHEME_KEYS:
                raise CampaignError(str(_unknown(src, w, k, _SCHEME_KEYS)))
        if "name" not in s:
            raise CampaignError(f"{src}: {w}: missing key 'name' (expected name, overrides)")
        name = _wrap(_string, src, f"{w} name", s["name"])
        if name in [x.name for x in schemes]:
            raise CampaignError(f"{src}: {w} name: expected a unique scheme name, got {name!r} twice")
        schemes.append(SchemeSpec(name, _overrides(src, f"{w} overrides", s.get("overrides", {}), interface)))

    axes: list[Axis] = []
    raw_a = d.get("axis", [])
    if not isinstance(raw_a, list):
        raise CampaignError(f"{src}: axis: expected an array of tables ([[axis]])")
    for i, a in enumerate(raw_a):
        axes.append(_parse_axis(src, i, a, interface, [x.name for x in axes]))
    if any(not a.is_grid for a in axes):
        if "samples" not in d:
            raise CampaignError(f"{src}: samples: missing key (expected the number of random draws per grid point, "
                                "an integer >= 1, since an axis is random)")
    samples = _int(src, "samples", d.get("samples", 1), 1)

    summ = _wrap(_table, src, "[summary]", d.get("summary", {}))
    for k in summ:
        if k not in _SUMMARY_KEYS:
            raise CampaignError(str(_unknown(src, "[summary]", k, _SUMMARY_KEYS)))
    names = [a.name for a in axes]
    summary: dict[str, Any] = {"push": _wrap(_string, src, "[summary] push", summ.get("push", "push_impulse")),
                               "bins": _int(src, "[summary] bins", summ.get("bins", 6), 2)}
    mism = summ.get("mismatch", [])
    if not isinstance(mism, list) or any(m not in names or not next(a for a in axes if a.name == m).relative for m in mism):
        raise CampaignError(f"{src}: [summary] mismatch: expected a list of relative axis names (axes: {', '.join(names) or 'none'}), got {mism!r}")
    summary["mismatch"] = list(mism)
    columns = set(names) | {"push_impulse", "push_magnitude"} | ({"mismatch"} if mism else set())
    versus = summ.get("versus", [])
    if not isinstance(versus, list) or any(v not in columns for v in versus):
        raise CampaignError(f"{src}: [summary] versus: expected a list of columns among {', '.join(sorted(columns))}, got {versus!r}")
    summary["versus"] = list(versus)
    mp = summ.get("map")
    if mp is not None and (not isinstance(mp, list) or len(mp) != 2 or any(m not in names for m in mp)):
        raise CampaignError(f"{src}: [summary] map: expected two axis names (axes: {', '.join(names) or 'none'}), got {mp!r}")
    summary["map"] = list(mp) if mp else None

    n_pulses = len(base_dict.get("pulse", []))
    targets = [("seed_target", seed_target)] if seed_target else []
    targets += [(f"[overrides] {t!r}", t) for t in overrides]
    targets += [(f"[[scheme]] {s.name!r} overrides {t!r}", t) for s in schemes for t in s.overrides]
    targets += [(f"[[axis]] {a.name!r} targets", t) for a in axes for t in a.targets]
    for where, t in targets:
        kind = _target_kind(src, where, t, interface)
        if kind[0] == "push" and (kind[1] or 1) > n_pulses:
            raise CampaignError(f"{src}: {where}: target {t!r} expects pulse #{kind[1] or 1}, but the scenario "
                                f"(base + [scenario]) has {n_pulses} pulse(s)")
    camp = Campaign(src, description, base_path, base_dict, seed, samples, success_tol, success_hold, seed_target,
                    overrides, tuple(schemes), tuple(axes), summary, interface)
    return camp


def _parse_axis(src: str, i: int, a: Any, interface: Interface, taken: list[str]) -> Axis:
    w = f"[[axis]] #{i + 1}"
    _wrap(_table, src, w, a)
    for k in a:
        if k not in _AXIS_KEYS:
            raise CampaignError(str(_unknown(src, w, k, _AXIS_KEYS)))
    if "name" not in a:
        raise CampaignError(f"{src}: {w}: missing key 'name' (a column name; also the target unless 'targets' is given)")
    name = _wrap(_string, src, f"{w} name", a["name"])
    w = f"[[axis]] {name!r}"
    if name in taken:
        raise CampaignError(f"{src}: {w} name: expected a unique axis name, got {name!r} twice")
    if name in ID_COLUMNS + RESULT_COLUMNS + DERIVED_COLUMNS or name.startswith("metrics."):
        raise CampaignError(f"{src}: {w} name: {name!r} is a reserved column name")
    targets = a.get("targets", [name])
    if isinstance(targets, str):
        targets = [targets]
    if not isinstance(targets, list) or not targets:
        raise CampaignError(f"{src}: {w} targets: expected a non-empty list of targets, got {targets!r}")
    kinds = [_target_kind(src, f"{w} targets", t, interface) for t in targets]
    relative = a.get("relative", False)
    if not isinstance(relative, bool):
        raise CampaignError(f"{src}: {w} relative: expected true or false, got {relative!r}")
    dist = a.get("dist")
    has_values = "values" in a
    params: dict[str, Any] = {}
    values = None
    if dist is None:
        if not has_values:
            raise CampaignError(f"{src}: {w}: expected 'values' (a grid) or 'dist' ({', '.join(DISTRIBUTIONS)})")
        extra = [k for k in ("low", "high", "mean", "std", "weights") if k in a]
        if extra:
            raise CampaignError(f"{src}: {w} {extra[0]}: only for a random axis (add dist = ...)")
    else:
        dist = _wrap(_string, src, f"{w} dist", dist)
        if dist not in DISTRIBUTIONS:
            raise CampaignError(f"{src}: {w} dist: expected one of {', '.join(DISTRIBUTIONS)}, got {dist!r}")
    if dist is None or dist == "choice":
        values = a.get("values")
        if not isinstance(values, list) or not values:
            raise CampaignError(f"{src}: {w} values: expected a non-empty list, got {values!r}")
        values = tuple(values)
        if dist == "choice" and "weights" in a:
            wts = a["weights"]
            if (not isinstance(wts, list) or len(wts) != len(values)
                    or any(isinstance(x, bool) or not isinstance(x, (int, float)) or x < 0 for x in wts) or sum(wts) <= 0):
                raise CampaignError(f"{src}: {w} weights: expected {len(values)} numbers >= 0 with a positive sum, got {wts!r}")
            params["weights"] = [float(x) for x in wts]
        bad = [k for k in ("low", "high", "mean", "std") if k in a]
        if bad:
            raise CampaignError(f"{src}: {w} {bad[0]}: not a parameter of {'a grid' if dist is None else 'dist = choice'}")
    elif dist == "uniform":
        _only(src, w, a, ("low", "high"), dist)
        for k in ("low", "high"):
            if k not in a:
                raise CampaignError(f"{src}: {w}: missing key {k!r} (dist = uniform needs low, high)")
            params[k] = _wrap(_number, src, f"{w} {k}", a[k])
        if not params["low"] < params["high"]:
            raise CampaignError(f"{src}: {w} high: expected a number > low = {params['low']!r}, got {params['high']!r}")
    elif dist == "normal":
        _only(src, w, a, ("mean", "std", "low", "high"), dist)
        for k in ("mean", "std"):
            if k not in a:
                raise CampaignError(f"{src}: {w}: missing key {k!r} (dist = normal needs mean, std; low, high clip)")
        params["mean"] = _wrap(_number, src, f"{w} mean", a["mean"])
        params["std"] = _wrap(_number, src, f"{w} std", a["std"], nonneg=True)
        for k in ("low", "high"):
            if k in a:
                params[k] = _wrap(_number, src, f"{w} {k}", a[k])
        if "low" in params and "high" in params and not params["low"] < params["high"]:
            raise CampaignError(f"{src}: {w} high: expected a number > low = {params['low']!r}, got {params['high']!r}")
    if relative:
        nums = list(values) if values is not None else []
        if any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in nums):
            raise CampaignError(f"{src}: {w} values: relative = true needs numeric factors, got {list(values)!r}")
        for t, k in zip(targets, kinds):
            if k[0] == "var" and (k[3] is None or k[3].type not in ("Real", "Integer")) or k[0] == "push" and k[2] == "target" \
                    or k[0] == "sim" and k[1] == "scheme":
                raise CampaignError(f"{src}: {w} targets: relative = true needs numeric targets, got {t!r}")
    return Axis(name, tuple(targets), values, dist, params, relative)


def _only(src: str, w: str, a: dict, allowed: tuple, dist: str) -> None:
    for k in ("values", "low", "high", "mean", "std", "weights"):
        if k in a and k not in allowed:
            raise CampaignError(f"{src}: {w} {k}: not a parameter of dist = {dist} (expected {', '.join(allowed)})")


# --------------------------------------------------------------------------- FMUs to the workers


def fmu_bundle(ssd: str | Path | None = None, fmu_dir: str | Path | None = None) -> dict:
    """The system structure and the FMUs it names, as bytes: what the workers receive.

    ``{"id": content hash, "ssd": (file name, bytes), "fmus": {file name: bytes}}``. The id
    hashes the SSD and the zip entries' CRCs except modelDescription.xml (whose guid and
    date change with every build of identical sources).
    """
    s = read_ssd(ssd or SSD_PATH)
    fmus: dict[str, bytes] = {}
    h = hashlib.sha256(s.path.read_bytes())
    for c in s.components:
        p = s.resolve_source(c, fmu_dir)
        if not p.is_file():
            from ..master import FmuLoadError

            raise FmuLoadError(f"{c}: {p}: FMU not found (build the FMUs with `iwip-fmu build` or pass --fmu-dir)")
        data = p.read_bytes()
        fmus[p.name] = data
        h.update(p.name.encode())
        try:
            with zipfile.ZipFile(p) as z:
                for info in sorted(z.infolist(), key=lambda i: i.filename):
                    if info.filename != "modelDescription.xml":
                        h.update(f"{info.filename}:{info.CRC}:{info.file_size};".encode())
        except zipfile.BadZipFile:
            h.update(hashlib.sha256(data).digest())
    # the SSD refers to resources/X.fmu; in the worker's folder they resolve with fmu_dir
    return {"id": h.hexdigest()[:16], "ssd": (s.path.name, s.path.read_bytes()), "fmus": fmus}


def materialize_bundle(bundle: dict, root: str | Path | None = None) -> tuple[Path, Path]:
    """Write a bundle's files once under ``root`` (default: the temp folder); return (ssd, fmu_dir).

    One folder per bundle id; each file is written to a temporary name and hard-linked into
    place, so concurrent worker processes on one host never see a partial file and never
    replace a file another process has already loaded.
    """
    base = Path(root) if root is not None else Path(tempfile.gettempdir()) / f"iwip-sweep-{os.getuid()}"
    d = base / bundle["id"]
    d.mkdir(parents=True, exist_ok=True)
    files = dict(bundle["fmus"])
    ssd_name, ssd_bytes = bundle["ssd"]
    files[ssd_name] = ssd_bytes
    for name, data in files.items():
        p = d / name
        if p.is_file() and p.stat().st_size == len(data):
            continue
        fd, tmp = tempfile.mkstemp(dir=d, prefix=f".{name}.")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            try:
                os.link(tmp, p)
            except FileExistsError:
                pass
            except OSError:  # no hard links on this file system
                if not p.exists():
                    os.replace(tmp, p)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return d / ssd_name, d


# --------------------------------------------------------------------------- one case (runs on a worker)


def _flatten(prefix: str, x: Any, out: dict) -> None:
    if isinstance(x, dict):
        for k, v in x.items():
            _flatten(f"{prefix}.{k}", v, out)
    elif isinstance(x, (list, tuple)):
        for i, v in enumerate(x, 1):
            _flatten(f"{prefix}.{i}", v, out)
    elif isinstance(x, np.generic):
        out[prefix] = x.item()
    else:
        out[prefix] = x


def success_of(results: dict, scenario: Scenario, tol: float, hold: float) -> dict:
    """``success``, ``recovery_time`` and ``peak_abs_theta1_after_last_event`` of a completed run.

    The reference time is the end of the last event (pulse end, change time; 0 without
    events); success: |theta1| < tol from some time on (the return) to the end, and the end
    is at least ``hold`` seconds after that return.
    """
    t = np.asarray(results["time"], dtype=float)
    a = np.abs(np.asarray(results["plant.theta1"], dtype=float))
    ends = [p.start + p.duration for p in scenario.pulses] + [c.time for c in scenario.changes]
    t_ref = max(ends) if ends else float(t[0])
    idx = np.flatnonzero(t >= t_ref - 1e-12)
    if idx.size == 0:
        return {"success": False, "recovery_time": None, "peak_abs_theta1_after_last_event": None}
    after = a[idx]
    peak = float(after.max())
    outside = np.flatnonzero(~(after < tol))
    if outside.size == 0:
        t_ret = float(t[idx[0]])
    elif outside[-1] + 1 < idx.size:
        t_ret = float(t[idx[outside[-1] + 1]])
    else:
        return {"success": False, "recovery_time": None, "peak_abs_theta1_after_last_event": peak}
    ok = float(t[-1]) - t_ret >= hold - 1e-9
    return {"success": bool(ok), "recovery_time": (t_ret - t_ref) if ok else None, "peak_abs_theta1_after_last_event": peak}


def run_case(spec: dict, bundle: dict) -> dict:
    """Run one case (on a worker process or in-process); never raises for a failing case.

    ``spec``: ``{"case", "key", "scenario" (Scenario, system None), "tol", "hold"}``.
    The FMUs come from ``bundle`` (:func:`fmu_bundle`), written once per process folder and
    loaded once per process through :func:`iwip_fmu.orchestration.master.get_master`.
    """
    from ..master import get_master

    row: dict[str, Any] = {"case": spec["case"], "status": "ok", "success": False, "recovery_time": None,
                           "peak_abs_theta1_after_last_event": None, "error": None}
    t0, c0 = _time.perf_counter(), _time.thread_time()
    try:
        ssd, fmu_dir = materialize_bundle(bundle)
        master = get_master(ssd, fmu_dir)
        sc = spec["scenario"]
        res = master.run(sc, out_dir=None, progress=False, figure=False)
        row.update(success_of(res.results, sc, spec["tol"], spec["hold"]))
        m = {k: v for k, v in res.metrics.items() if k not in ("scenario", "status", "error")}
        flat: dict[str, Any] = {}
        _flatten("metrics", m, flat)
        row.update(flat)
    except Exception as e:  # a failing case is a row, never a lost case
        row.update(status="failed", success=False, error=f"{type(e).__name__}: {e}".splitlines()[0][:2000])
    row["wall_time"] = _time.perf_counter() - t0
    row["cpu_time"] = _time.thread_time() - c0
    row["_worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return row


# --------------------------------------------------------------------------- journal


def _atomic_write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _atomic_write_bytes(path: Path, writer: Callable[[Path], None]) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        writer(Path(tmp))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def journal_path(out: Path, case: int) -> Path:
    return Path(out) / "journal" / f"case-{case:06d}.json"


def read_journal(out: str | Path) -> dict[int, dict]:
    """``{case: entry}`` of the readable journal entries under ``out/journal``."""
    jd = Path(out) / "journal"
    got: dict[int, dict] = {}
    if not jd.is_dir():
        return got
    for p in jd.glob("case-*.json"):
        try:
            e = json.loads(p.read_text())
            got[int(e["row"]["case"])] = e
        except (OSError, ValueError, KeyError, TypeError):
            continue  # unreadable: the case reruns
    return got


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


# --------------------------------------------------------------------------- the campaign run


@dataclass
class SweepResult:
    """What :func:`run_campaign` returns."""

    table: Any  # pandas.DataFrame of the finished cases, in case order
    out_dir: Path
    ran: list[int]  # cases run in this call
    skipped: list[int]  # cases found finished in the journal
    missing: list[int]  # cases still without a result (interrupted, limit)
    wall_time: float = 0.0
    figures: list[Path] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return not self.missing


@contextlib.contextmanager
def _out_lock(out: Path):
    """``OUT/.sweep.lock`` while a run uses ``out`` (two coordinators would run cases twice).

    A lock left by a dead process on this host is taken over.
    """
    p = Path(out) / ".sweep.lock"
    me = f"{os.getpid()} {socket.gethostname()}"
    for _ in range(3):
        try:
            fd = os.open(p, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                pid_s, host = p.read_text().split()[:2]
                pid = int(pid_s)
            except (OSError, ValueError):
                pid, host = None, ""
            if pid is not None and (host != socket.gethostname() or _alive(pid)):
                raise CampaignError(f"{out}: another sweep (pid {pid} on {host}) is using this folder; wait for it, "
                                    f"or delete {p} if it is gone") from None
            try:
                p.unlink()
            except FileNotFoundError:
                pass
            continue
        with os.fdopen(fd, "w") as f:
            f.write(me + "\n")
        break
    else:  # pragma: no cover - lost three races in a row
        raise CampaignError(f"{out}: cannot take the lock {p}")
    try:
        yield
    finally:
        try:
            if p.read_text().strip() == me:
                p.unlink()
        except OSError:
            pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _make_client(workers: int, scheduler: str | None):
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="30s"), None
    # Dask's default queuing (about one case ahead per worker) is kept on purpose: a worker
    # that dies marks every case queued on it as suspicious (KilledWorker after
    # distributed.scheduler.allowed-failures deaths), so deep per-worker queues would let one
    # crashing case take innocent ones down with it.
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_campaign(campaign: Campaign | str | Path, out: str | Path, *, workers: int | None = None,
                 scheduler: str | None = None, client=None, ssd: str | Path | None = None,
                 fmu_dir: str | Path | None = None, limit: int | None = None, progress: bool | None = None,
                 figures: bool = True, retry_failed: bool = False,
                 on_result: Callable[[dict], None] | None = None) -> SweepResult:
    """Run a campaign's missing cases and rebuild its table, summary and figures in ``out``.

    Parameters
    ----------
    workers : int, optional
        Local Dask worker processes (default: the CPU count); 0 runs the cases serially in
        this process (same function, same FMU bundle).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``); its workers need this
        package installed. Overrides ``workers``.
    client : distributed.Client, optional
        An existing client to use (not closed).
    limit : int, optional
        Run at most this many missing cases, then stop (as an interruption would).
    retry_failed : bool
        Rerun the cases whose journal entry has status ``failed``.
    on_result : callable, optional
        Called with each finished row (after it is journaled).
    """
    t_start = _time.perf_counter()
    camp = campaign if isinstance(campaign, Campaign) else load_campaign(campaign)
    out = Path(out)
    (out / "journal").mkdir(parents=True, exist_ok=True)
    with _out_lock(out):
        ssd = ssd or camp.base_dict.get("simulation", {}).get("system")
        bundle = fmu_bundle(ssd, fmu_dir)
        cases = camp.cases(bundle["id"])
        _atomic_write(out / "campaign.json", json.dumps(_jsonable({
            "campaign": camp.source, "description": camp.description, "n_cases": len(cases), "fmu_id": bundle["id"],
            "seed": camp.seed, "samples": camp.samples, "schemes": [s.name for s in camp.schemes],
            "axes": [a.name for a in camp.axes], "success_tol": camp.success_tol, "success_hold": camp.success_hold}), indent=2) + "\n")
        journal = read_journal(out)

        def finished(c: Case) -> bool:
            e = journal.get(c.case)
            if e is None or e.get("key") != c.key:
                return False
            st = e["row"].get("status")
            return st == "ok" or (st == "failed" and not retry_failed)

        skipped = [c.case for c in cases if finished(c)]
        todo = [c for c in cases if not finished(c)]
        if limit is not None:
            todo = todo[:max(0, int(limit))]
        ran: list[int] = []
        by_id = {c.case: c for c in cases}

        def record(row: dict) -> None:
            c = by_id[row["case"]]
            worker = row.pop("_worker", None)
            full = {**c.row_inputs(), **row}
            _atomic_write(journal_path(out, c.case), json.dumps(_jsonable({"key": c.key, "worker": worker, "row": full})) + "\n")
            journal[c.case] = {"key": c.key, "row": full}
            ran.append(c.case)
            if on_result is not None:
                on_result(full)

        show = progress if progress is not None else sys.stderr.isatty()
        bar = None
        if show and todo:
            from tqdm import tqdm

            bar = tqdm(total=len(cases), initial=len(skipped), unit="case", desc=camp.name, file=sys.stderr,
                       dynamic_ncols=True, mininterval=0.5)
        specs = [{"case": c.case, "key": c.key, "scenario": c.scenario, "tol": camp.success_tol,
                  "hold": camp.success_hold} for c in todo]
        n_fail = 0
        try:
            if todo and workers == 0 and client is None and not scheduler:
                for s in specs:
                    row = run_case(s, bundle)
                    record(row)
                    n_fail += row["status"] != "ok"
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix(failed=n_fail, refresh=False)
            elif todo:
                n_fail = _run_on_dask(specs, bundle, record, bar, workers or os.cpu_count() or 1, scheduler, client)
        finally:
            if bar is not None:
                bar.close()
        missing = [c.case for c in cases if c.case not in journal or journal[c.case].get("key") != c.key
                   or journal[c.case]["row"].get("status") == "crashed"]
        table = build_table(out, cases, journal)
        figs: list[Path] = []
        write_summary(out, camp, table, missing)
        if figures and len(table):
            try:
                figs = write_figures(out, camp, table)
            except Exception as e:  # the figures are a summary; never lose the table over them
                print(f"iwip-fmu sweep: warning: figures not written: {type(e).__name__}: {e}", file=sys.stderr)
        return SweepResult(table, out, ran, skipped, missing, _time.perf_counter() - t_start, figs)


def _run_on_dask(specs: list[dict], bundle: dict, record, bar, workers: int, scheduler: str | None, client) -> int:
    from distributed import CancelledError, KilledWorker, as_completed

    own = client is None
    cluster = None
    if own:
        client, cluster = _make_client(workers, scheduler)
    n_fail = 0
    futs = []
    try:
        # one future for the whole bundle (a dict passed directly would be scattered per key)
        [bundle_f] = client.scatter([bundle], broadcast=True, hash=False)
        futs = [client.submit(run_case, s, bundle_f, key=f"iwip-case-{s['case']}-{s['key']}", pure=False) for s in specs]
        case_of = {f.key: s["case"] for f, s in zip(futs, specs)}
        for fut in as_completed(futs):
            try:
                row = fut.result()
            except KilledWorker as e:  # the case killed its worker(s): a row, rerun on resume
                row = {"case": case_of[fut.key], "status": "crashed", "success": False,
                       "error": f"KilledWorker: the worker running this case died ({e})"[:2000]}
            except CancelledError as e:
                raise CampaignError(f"the Dask cluster cancelled the remaining cases ({e}); "
                                    "the finished ones are journaled, rerun with the same --out to resume") from None
            record(row)
            n_fail += row["status"] != "ok"
            fut.release()
            if bar is not None:
                bar.update(1)
                bar.set_postfix(failed=n_fail, refresh=False)
    finally:
        try:
            client.cancel(futs)
        except Exception:
            pass
        if own:
            try:
                client.close(timeout=10)
            except Exception:
                pass
            if cluster is not None:
                try:
                    cluster.close(timeout=10)
                except Exception:
                    pass
    return n_fail


# --------------------------------------------------------------------------- table, summary, figures


def build_table(out: str | Path, cases: list[Case], journal: dict[int, dict] | None = None):
    """The results table from the journal (finished cases of ``cases``, case order);
    written as ``results.parquet`` and ``results.csv`` in ``out``."""
    import pandas as pd

    out = Path(out)
    journal = read_journal(out) if journal is None else journal
    rows = [journal[c.case]["row"] for c in cases if c.case in journal and journal[c.case].get("key") == c.key]
    first = list(ID_COLUMNS) + [k for k in (cases[0].inputs if cases else {})] + [k for k in DERIVED_COLUMNS] + list(RESULT_COLUMNS)
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    order = [c for c in first if c in cols] + sorted(c for c in cols if c not in first)
    df = pd.DataFrame(rows, columns=order)
    for c in df.columns:  # mixed Python types (e.g. choice of strings and numbers) -> strings
        if df[c].dtype == object:
            types = {type(v) for v in df[c] if v is not None and not (isinstance(v, float) and math.isnan(v))}
            if len(types) > 1 and not types <= {int, float}:
                df[c] = df[c].map(lambda v: None if v is None else str(v))
    if "success" in df:
        df["success"] = df["success"].fillna(False).astype(bool)
    _atomic_write_bytes(out / "results.parquet", lambda p: df.to_parquet(p, index=False))
    _atomic_write_bytes(out / "results.csv", lambda p: df.to_csv(p, index=False))
    return df


def _bins(s, nbins: int):
    """(labels per row, ordered (label, centre) list) for a column: its values if few, else equal bins."""
    import pandas as pd

    vals = s.dropna()
    uniq = sorted(vals.unique(), key=lambda v: (str(type(v)), v))
    numeric = pd.api.types.is_numeric_dtype(s) and not pd.api.types.is_bool_dtype(s)
    if not numeric or len(uniq) <= max(nbins, 12):
        return s, [(u, u) for u in uniq], not numeric
    lo, hi = float(vals.min()), float(vals.max())
    edges = np.linspace(lo, hi, nbins + 1)
    idx = np.clip(np.searchsorted(edges, s.to_numpy(dtype=float), side="right") - 1, 0, nbins - 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    lab = pd.Series(centres[idx], index=s.index).where(s.notna())
    return lab, [(c, c) for c in centres], False


def largest_recoverable(push, success) -> tuple[float | None, bool]:
    """(largest push below the smallest unsuccessful push among the successes, is a lower bound)."""
    push = np.asarray(push, dtype=float)
    success = np.asarray(success, dtype=bool)
    ok = np.isfinite(push)
    push, success = push[ok], success[ok]
    if push.size == 0 or not success.any():
        return None, False
    fails = push[~success]
    if fails.size == 0:
        return float(push[success].max()), True
    below = push[success & (push < fails.min())]
    return (float(below.max()) if below.size else None), False


def _pav_nonincreasing(y: np.ndarray) -> np.ndarray:
    """Least-squares non-increasing fit of ``y`` (pool adjacent violators)."""
    vals: list[float] = []
    wts: list[float] = []
    for v in y:
        vals.append(float(v))
        wts.append(1.0)
        while len(vals) > 1 and vals[-2] < vals[-1]:
            w = wts[-2] + wts[-1]
            vals[-2:] = [(vals[-2] * wts[-2] + vals[-1] * wts[-1]) / w]
            wts[-2:] = [w]
    return np.repeat(vals, np.asarray(wts, dtype=int))


def recoverable_push(push, success, level: float = 0.5) -> tuple[float | None, bool]:
    """(largest push recovered in at least ``level`` of the cases, is a lower bound).

    The success rate as a function of the push is estimated by isotonic (non-increasing)
    regression of the success flags sorted by push; the result is the largest push tried
    whose estimated rate is >= ``level`` (a lower bound when that is the largest push tried).
    """
    push = np.asarray(push, dtype=float)
    success = np.asarray(success, dtype=float)
    ok = np.isfinite(push)
    push, success = push[ok], success[ok]
    if push.size == 0:
        return None, False
    order = np.lexsort((-success, push))  # ties: successes first (the fit pools them anyway)
    x, fit = push[order], _pav_nonincreasing(success[order])
    good = np.flatnonzero(fit >= level - 1e-12)
    if good.size == 0:
        return None, False
    return float(x[good[-1]]), bool(good[-1] == x.size - 1)


def summarize(camp: Campaign, df) -> dict:
    """Per-scheme success rates, per-axis rates and the largest recoverable push per bin."""
    out: dict[str, Any] = {"n_cases": int(len(df)), "schemes": {}}
    if not len(df):
        return out
    nb = camp.summary["bins"]
    for sch in [s.name for s in camp.schemes]:
        g = df[df["scheme"] == sch]
        e: dict[str, Any] = {"n": int(len(g)), "success_rate": float(g["success"].mean()) if len(g) else None,
                             "failed": int((g["status"] != "ok").sum())}
        axes = {}
        for a in camp.axes:
            if a.name not in df:
                continue
            lab, order, _cat = _bins(df[a.name], nb)
            glab = lab[g.index]
            axes[a.name] = [{"value": _jsonable(v), "n": int((glab == v).sum()),
                             "success_rate": float(g["success"][glab == v].mean()) if (glab == v).any() else None}
                            for v, _ in order]
        e["by_axis"] = axes
        push = camp.summary["push"]
        if push in df:
            lp = {}
            for v in camp.summary["versus"]:
                if v not in df:
                    continue
                lab, order, _cat = _bins(df[v], nb)
                glab = lab[g.index]
                lp[v] = []
                for val, _ in order:
                    sel = glab == val
                    best, lower = largest_recoverable(g[push][sel], g["success"][sel])
                    p50, lower50 = recoverable_push(g[push][sel], g["success"][sel])
                    lp[v].append({"value": _jsonable(val), "n": int(sel.sum()), "largest_recoverable_push": best,
                                  "lower_bound": lower, "push_recovered_in_half": p50, "push_recovered_in_half_lower_bound": lower50})
            lp_all = largest_recoverable(g[push], g["success"])
            p50_all = recoverable_push(g[push], g["success"])
            e["largest_recoverable_push"] = {"overall": lp_all[0], "overall_lower_bound": lp_all[1],
                                             "overall_recovered_in_half": p50_all[0], "versus": lp}
        out["schemes"][sch] = e
    return out


def write_summary(out: Path, camp: Campaign, df, missing: list[int]) -> dict:
    s = summarize(camp, df)
    s = {"campaign": camp.source, "complete": not missing, "missing": len(missing), **s}
    _atomic_write(Path(out) / "summary.json", json.dumps(_jsonable(s), indent=2) + "\n")
    return s


def _label(v: Any) -> str:
    return f"{v:.3g}" if isinstance(v, (int, float, np.number)) and not isinstance(v, (bool, np.bool_)) else str(v)


def write_figures(out: str | Path, camp: Campaign, df) -> list[Path]:
    """``success_vs_axes.png``, ``largest_push.png`` (with [summary] versus), ``success_map.png``
    (with [summary] map) in ``out``; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    out = Path(out)
    nb = camp.summary["bins"]
    schemes = [s.name for s in camp.schemes]
    paths = []
    axes = [a.name for a in camp.axes if a.name in df]
    if axes:
        n = len(axes)
        ncol = min(3, n)
        nrow = math.ceil(n / ncol)
        fig, axs = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False)
        for ax, name in zip(axs.flat, axes):
            lab, order, cat = _bins(df[name], nb)
            xs = list(range(len(order))) if cat else [c for _, c in order]
            for sch in schemes:
                sel = df["scheme"] == sch
                ys = [float(df["success"][sel & (lab == v)].mean()) if (sel & (lab == v)).any() else np.nan for v, _ in order]
                ax.plot(xs, ys, "o-", label=sch)
            if cat:
                ax.set_xticks(xs, [_label(v) for v, _ in order], rotation=30)
            ax.set_xlabel(name + (" (factor)" if next(a for a in camp.axes if a.name == name).relative else ""))
            ax.set_ylabel("success rate")
            ax.set_ylim(-0.05, 1.05)
            ax.grid(alpha=0.3)
        for ax in list(axs.flat)[n:]:
            ax.axis("off")
        axs.flat[0].legend(fontsize=8)
        fig.suptitle(f"{camp.name}: success (|theta1| < {camp.success_tol:g} rad after the last event)\nvs each axis", fontsize=10)
        fig.tight_layout()
        p = out / "success_vs_axes.png"
        _atomic_write_bytes(p, lambda q: fig.savefig(q, dpi=110, format="png"))
        plt.close(fig)
        paths.append(p)
    push = camp.summary["push"]
    versus = [v for v in camp.summary["versus"] if v in df]
    if versus and push in df:
        fig, axs = plt.subplots(1, len(versus), figsize=(4.6 * len(versus), 3.8), squeeze=False)
        for ax, v in zip(axs.flat, versus):
            lab, order, cat = _bins(df[v], nb)
            xs = list(range(len(order))) if cat else [c for _, c in order]
            for sch in schemes:
                sel = df["scheme"] == sch
                ys, lows, worst = [], [], []
                for val, _ in order:
                    s2 = sel & (lab == val)
                    p50, lower = recoverable_push(df[push][s2], df["success"][s2])
                    best, _lw = largest_recoverable(df[push][s2], df["success"][s2])
                    ys.append(np.nan if p50 is None else p50)
                    worst.append(np.nan if best is None else best)
                    lows.append(lower)
                line, = ax.plot(xs, ys, "o-", label=f"{sch}: recovered in >= 50 %")
                ax.plot(xs, worst, "s--", color=line.get_color(), alpha=0.6, ms=4, label=f"{sch}: every smaller push recovered")
                lx = [x for x, lw, y in zip(xs, lows, ys) if lw and np.isfinite(y)]
                ly = [y for lw, y in zip(lows, ys) if lw and np.isfinite(y)]
                if lx:
                    ax.plot(lx, ly, "^", mfc="white", color=line.get_color())
            if cat:
                ax.set_xticks(xs, [_label(val) for val, _ in order], rotation=30)
            ax.set_xlabel(v)
            ax.set_ylabel(f"largest recoverable {push}")
            ax.grid(alpha=0.3)
        axs.flat[0].legend(fontsize=8)
        fig.suptitle(f"{camp.name}: largest recoverable push per bin\nsolid: recovered in >= 50 % of the bin's cases "
                     "(isotonic fit); dashed: every smaller push recovered; open triangles: lower bounds", fontsize=9)
        fig.tight_layout()
        p = out / "largest_push.png"
        _atomic_write_bytes(p, lambda q: fig.savefig(q, dpi=110, format="png"))
        plt.close(fig)
        paths.append(p)
    mp = camp.summary.get("map")
    if mp and all(m in df for m in mp):
        xa, ya = mp
        xv = sorted(df[xa].dropna().unique())
        yv = sorted(df[ya].dropna().unique())
        fig, axs = plt.subplots(1, len(schemes), figsize=(4.6 * len(schemes) + 1.0, 4.0), squeeze=False, layout="constrained")
        for ax, sch in zip(axs.flat, schemes):
            g = df[df["scheme"] == sch]
            z = np.full((len(yv), len(xv)), np.nan)
            for i, yy in enumerate(yv):
                for j, xx in enumerate(xv):
                    s2 = (g[xa] == xx) & (g[ya] == yy)
                    if s2.any():
                        z[i, j] = g["success"][s2].mean()
            im = ax.imshow(z, origin="lower", vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")
            ax.set_xticks(range(len(xv)), [_label(x) for x in xv], rotation=45, fontsize=7)
            ax.set_yticks(range(len(yv)), [_label(y) for y in yv], fontsize=7)
            ax.set_xlabel(xa)
            ax.set_ylabel(ya)
            ax.set_title(sch)
        fig.suptitle(f"{camp.name}: success rate (|theta1| < {camp.success_tol:g} rad after the last event)", fontsize=10)
        fig.colorbar(im, ax=list(axs.flat), label="success rate")
        p = out / "success_map.png"
        _atomic_write_bytes(p, lambda q: fig.savefig(q, dpi=110, format="png"))
        plt.close(fig)
        paths.append(p)
    return paths


# --------------------------------------------------------------------------- CLI


def add_sweep_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``iwip-fmu sweep``."""
    p.add_argument("campaign", help=f"campaign TOML file or shipped campaign name ({', '.join(list_campaigns())})")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: out/sweeps/<campaign name>/); "
                   "rerun with the same folder to resume")
    p.add_argument("--workers", type=int, default=None,
                   help="local Dask worker processes (default: the CPU count); 0 = serial, in this process")
    p.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler (e.g. tcp://host:8786)")
    p.add_argument("--fmu-dir", type=Path, default=None, help="folder of the FMUs (default: fmus/build/; built if missing)")
    p.add_argument("--ssd", type=Path, default=None, help="system structure (default: the base scenario's or the shipped one)")
    p.add_argument("--limit", type=int, default=None, help="run at most N missing cases, then stop")
    p.add_argument("--retry-failed", action="store_true", help="rerun the cases journaled as failed")
    p.add_argument("--list", action="store_true", help="print the cases (id, scheme, inputs) and exit")
    p.add_argument("--no-figures", action="store_true", help="do not write the summary figures")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")


def run_sweep(args: argparse.Namespace) -> int:
    """Run the campaign; 0 when every case has a result, 2 when some are missing."""
    from ..fmus import ensure_fmus

    camp = load_campaign(args.campaign, fmu_dir=args.fmu_dir)
    ssd = args.ssd or camp.base_dict.get("simulation", {}).get("system")
    if args.list:
        for c in camp.cases():
            print(c.case, c.scheme, json.dumps(_jsonable({**c.inputs, **c.derived})))
        return 0
    ensure_fmus(ssd, args.fmu_dir)
    out = args.out if args.out is not None else Path("out") / "sweeps" / camp.name
    if args.workers is not None and args.workers < 0:
        raise CampaignError("--workers: expected an integer >= 0")
    try:
        res = run_campaign(camp, out, workers=args.workers, scheduler=args.scheduler, ssd=ssd, fmu_dir=args.fmu_dir,
                           limit=args.limit, figures=not args.no_figures, retry_failed=args.retry_failed)
    except KeyboardInterrupt:
        done = len(read_journal(out))
        print(f"iwip-fmu sweep: interrupted; {done} of {camp.n_cases} cases journaled in {out}/journal; "
              f"rerun with --out {out} to resume", file=sys.stderr)
        raise
    df = res.table
    if not args.quiet:
        print(f"{camp.name}: {camp.n_cases} cases; ran {len(res.ran)}, skipped {len(res.skipped)} (journaled), "
              f"missing {len(res.missing)}; {res.wall_time:.1f} s")
        if len(df):
            for sch in [s.name for s in camp.schemes]:
                g = df[df["scheme"] == sch]
                if len(g):
                    print(f"  {sch}: success {g['success'].mean():.1%} of {len(g)}, failed runs {(g['status'] != 'ok').sum()}")
        print(f"results: {out}/results.parquet, results.csv, summary.json" + "".join(f", {p.name}" for p in res.figures))
    if res.missing:
        print(f"iwip-fmu sweep: {len(res.missing)} cases missing; rerun with --out {out} to resume", file=sys.stderr)
        return 2
    return 0
