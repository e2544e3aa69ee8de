"""The campaign model (axes, variants, cases) and the campaign file's parsing and validation.

The file format is specified in docs/campaigns.md. A campaign expands a base scenario into
cases: the grid points (product of the grid axes) times ``samples`` random draws, each run
once per controller *variant* (``[[variant]]``, also spelled ``[[scheme]]`` as in the
shipped files). Every case is validated through ``iwip_fmu.orchestration.Scenario.from_dict``.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ... import checks
from ...scenario import (
    Interface,
    Scenario,
    ScenarioError,
    read_toml,
    scenario_path,
    shipped_path,
    static_interface,
)
from ...ssp import SystemStructure, as_system
from .targets import CampaignError, apply_target, base_value, is_integer_target, target_kind

#: Folder of the shipped campaigns.
CAMPAIGN_DIR = Path(__file__).resolve().parents[2] / "campaigns"

DISTRIBUTIONS = ("uniform", "normal", "choice")
#: ``variant`` is the name of the controller-variant tables; ``scheme`` the older spelling.
VARIANT_KEYS = ("variant", "scheme")
_TOP_KEYS = (
    (
        "description",
        "base",
        "seed",
        "samples",
        "success_tol",
        "success_hold",
        "seed_target",
        "scenario",
        "overrides",
    )
    + VARIANT_KEYS
    + ("axis", "summary")
)
_AXIS_KEYS = (
    "name",
    "targets",
    "values",
    "dist",
    "low",
    "high",
    "mean",
    "std",
    "weights",
    "relative",
)
_VARIANT_KEYS = ("name", "overrides")
_SUMMARY_KEYS = ("push", "versus", "mismatch", "map", "bins")
#: Columns every row has before the axes (axis names must not collide with them). The
#: ``scheme`` column holds the case's variant name (kept under that name for existing readers).
ID_COLUMNS = ("case", "point", "sample", "scheme", "seed")
RESULT_COLUMNS = (
    "status",
    "success",
    "recovery_time",
    "peak_abs_theta1_after_last_event",
    "error",
    "wall_time",
    "cpu_time",
)
#: push_impulse: ``|magnitude x duration|`` of the strongest pulse [N.m.s]; push_magnitude: largest
#: ``|magnitude|`` [N.m]; mismatch: RMS of (factor - 1) over the [summary] mismatch axes.
DERIVED_COLUMNS = ("push_impulse", "push_magnitude", "mismatch")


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
class Variant:
    """A controller variant to compare (e.g. STW, DO-STW): a name and its ``{target: value}`` overrides."""

    name: str
    overrides: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Case:
    """One case: its identity, inputs and the validated scenario to run."""

    case: int
    point: int
    sample: int
    variant: str
    seed: int
    inputs: dict  # {axis name: drawn value (the factor for relative axes)}
    derived: dict  # push_impulse, push_magnitude, mismatch
    scenario: Scenario
    key: str  # hash of what determines the result

    @property
    def scheme(self) -> str:
        """The variant's name (the table's ``scheme`` column)."""
        return self.variant

    def row_inputs(self) -> dict:
        return {
            "case": self.case,
            "point": self.point,
            "sample": self.sample,
            "scheme": self.variant,
            "seed": self.seed,
            **self.inputs,
            **self.derived,
        }


@dataclass
class Campaign:
    """A validated campaign (file format: docs/campaigns.md)."""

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
    variants: tuple[Variant, ...]
    axes: tuple[Axis, ...]
    summary: dict
    interface: Interface
    #: The system structure the names were checked against (read once while loading; the
    #: sweep builds, bundles and runs this one).
    structure: SystemStructure | None = None

    @property
    def name(self) -> str:
        return Path(self.source).stem

    @property
    def system(self) -> str | None:
        """The base scenario's system structure (None: the shipped one)."""
        return self.base_dict.get("simulation", {}).get("system")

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
        return self.n_points * len(self.variants)

    def cases(self, fmu_id: str = "") -> list[Case]:
        """Every case, in case order (``case = point * n_variants + variant_index``), each
        validated through ``iwip_fmu.orchestration.Scenario.from_dict``.

        A point's random values and the case seed come from ``SeedSequence([seed, point])``:
        all variants of a point see the same draws and noise. Raises ``iwip_fmu.orchestration.studies.sweep.CampaignError``
        (file, case, its values, the scenario's message) if the scenario checks reject a case.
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
                for vi, var in enumerate(self.variants):
                    idx = point * len(self.variants) + vi
                    out.append(self._case(idx, point, sample, var, case_seed, values, fmu_id))
                point += 1
        return out

    def _case(
        self, idx: int, point: int, sample: int, var: Variant, seed: int, values: dict, fmu_id: str
    ) -> Case:
        d = copy.deepcopy(self.base_dict)
        label = f"{self.source}[case {idx}]"
        where = (
            f"{var.name}, " + ", ".join(f"{k} = {_fmt(v)}" for k, v in values.items())
            if values
            else var.name
        )
        if self.seed_target:
            apply_target(d, self.seed_target, seed, self.interface)
        for t, v in self.overrides.items():
            apply_target(d, t, v, self.interface)
        for t, v in var.overrides.items():
            apply_target(d, t, v, self.interface)
        inputs = {}
        for a in self.axes:
            v = values[a.name]
            if (
                not a.relative
                and isinstance(v, float)
                and math.isfinite(v)
                and all(is_integer_target(self.source, t, self.interface) for t in a.targets)
            ):
                v = int(round(v))  # the column holds the value applied to the Integer variable(s)
            inputs[a.name] = v
            for t in a.targets:
                vv = v
                if a.relative:
                    vv = float(v) * base_value(d, t, self.interface, self.source, a.name)
                apply_target(d, t, vv, self.interface)
        try:
            sc = Scenario.from_dict(
                d, source=label, base_dir=self.base_path.parent, interface=self.interface
            )
        except ScenarioError as e:
            raise CampaignError(f"{self.source}: case {idx} ({where}): {e}") from None
        derived: dict[str, Any] = {}
        if sc.pulses:
            strongest = max(sc.pulses, key=lambda p: abs(p.magnitude * p.duration))
            derived["push_impulse"] = abs(strongest.magnitude * strongest.duration)
            derived["push_magnitude"] = max(abs(p.magnitude) for p in sc.pulses)
        mm = self.summary.get("mismatch") or []
        if mm:
            derived["mismatch"] = math.sqrt(
                sum((float(values[n]) - 1.0) ** 2 for n in mm) / len(mm)
            )
        key = _hash(
            {"scenario": d, "tol": self.success_tol, "hold": self.success_hold, "fmu": fmu_id}
        )
        return Case(
            idx, point, sample, var.name, seed, inputs, derived, replace(sc, system=None), key
        )


def _fmt(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else repr(v)


def _hash(x: Any) -> str:
    return hashlib.sha256(json.dumps(x, sort_keys=True, default=str).encode()).hexdigest()[:20]


# --------------------------------------------------------------------------- loading


def campaign_path(name_or_path: str | Path) -> Path:
    """A campaign file from a path or a shipped campaign's name (with or without ``.toml``)."""
    return shipped_path(name_or_path, CAMPAIGN_DIR, "campaign", CampaignError)


def list_campaigns() -> list[str]:
    """Names of the shipped campaigns."""
    return sorted(q.stem for q in CAMPAIGN_DIR.glob("*.toml"))


def load_campaign(
    path: str | Path,
    interface: Interface | None = None,
    system: SystemStructure | str | Path | None = None,
) -> Campaign:
    """Load and validate a campaign file (a path or a shipped campaign's name).

    ``system``: the structure to run on (default: the base scenario's, else the shipped one;
    read once, kept as :attr:`iwip_fmu.orchestration.studies.sweep.campaign.Campaign.structure`). Names are checked against ``interface``
    (default: :func:`iwip_fmu.orchestration.scenario.static_interface` of that structure:
    the declaration tables, no FMU is read). Raises ``iwip_fmu.orchestration.studies.sweep.CampaignError`` naming the file,
    the key and what was expected.
    """
    p = campaign_path(path)
    d = read_toml(p, CampaignError)
    return campaign_from_dict(
        d, source=str(p), base_dir=p.parent, interface=interface, system=system
    )


def _merge(base: dict, patch: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in patch.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _overrides(src: str, where: str, v: Any, interface: Interface) -> dict:
    tab = checks.table(src, where, v, error=CampaignError)
    for t in tab:
        target_kind(src, f"{where} {t!r}", t, interface)
    return dict(tab)


def _base(src: str, bdir: Path, d: dict) -> tuple[Path, dict]:
    """(base scenario path, its TOML with the campaign's [scenario] merged in)."""
    if "base" not in d:
        raise CampaignError(
            f"{src}: base: missing key (expected a shipped scenario name or a scenario file path)"
        )
    base_name = checks.string(src, "base", d["base"], error=CampaignError)
    cand = bdir / base_name
    try:
        base_path = cand if cand.is_file() else scenario_path(base_name)
    except ScenarioError:
        raise CampaignError(
            f"{src}: base: expected a shipped scenario name or a scenario file (relative to {bdir}), "
            f"got {base_name!r}"
        ) from None
    try:
        base_dict = read_toml(base_path, ScenarioError)
    except ScenarioError as e:
        raise CampaignError(f"{src}: base: {e}") from None
    patch = checks.table(src, "[scenario]", d.get("scenario", {}), error=CampaignError)
    base_dict = _merge(base_dict, patch)
    if "system" in base_dict.get("simulation", {}):  # resolve against the base scenario's folder
        base_dict["simulation"]["system"] = str(
            (base_path.parent / base_dict["simulation"]["system"]).resolve()
        )
    return base_path, base_dict


def _variants(src: str, d: dict, interface: Interface) -> list[Variant]:
    if all(k in d for k in VARIANT_KEYS):
        raise CampaignError(
            f"{src}: scheme: [[scheme]] is the older name of [[variant]]; use one of them, not both"
        )
    key = "scheme" if "scheme" in d else "variant"
    raw = d.get(key, [{"name": "default"}])
    if not isinstance(raw, list) or not raw:
        raise CampaignError(
            f"{src}: {key}: expected a non-empty array of tables ([[{key}]] with name, overrides)"
        )
    out: list[Variant] = []
    for i, s in enumerate(raw):
        w = f"[[{key}]] #{i + 1}"
        checks.table(src, w, s, error=CampaignError)
        for k in s:
            if k not in _VARIANT_KEYS:
                raise checks.unknown(src, w, k, _VARIANT_KEYS, error=CampaignError)
        if "name" not in s:
            raise CampaignError(f"{src}: {w}: missing key 'name' (expected name, overrides)")
        name = checks.string(src, f"{w} name", s["name"], error=CampaignError)
        if name in [x.name for x in out]:
            raise CampaignError(
                f"{src}: {w} name: expected a unique {key} name, got {name!r} twice"
            )
        out.append(
            Variant(name, _overrides(src, f"{w} overrides", s.get("overrides", {}), interface))
        )
    return out


def _summary(src: str, d: dict, axes: list[Axis]) -> dict:
    summ = checks.table(src, "[summary]", d.get("summary", {}), error=CampaignError)
    for k in summ:
        if k not in _SUMMARY_KEYS:
            raise checks.unknown(src, "[summary]", k, _SUMMARY_KEYS, error=CampaignError)
    names = [a.name for a in axes]
    summary: dict[str, Any] = {
        "push": checks.string(
            src, "[summary] push", summ.get("push", "push_impulse"), error=CampaignError
        ),
        "bins": checks.integer(src, "[summary] bins", summ.get("bins", 6), 2, error=CampaignError),
    }
    mism = summ.get("mismatch", [])
    if not isinstance(mism, list) or any(
        m not in names or not next(a for a in axes if a.name == m).relative for m in mism
    ):
        raise CampaignError(
            f"{src}: [summary] mismatch: expected a list of relative axis names (axes: {', '.join(names) or 'none'}), got {mism!r}"
        )
    summary["mismatch"] = list(mism)
    columns = set(names) | {"push_impulse", "push_magnitude"} | ({"mismatch"} if mism else set())
    versus = summ.get("versus", [])
    if not isinstance(versus, list) or any(v not in columns for v in versus):
        raise CampaignError(
            f"{src}: [summary] versus: expected a list of columns among {', '.join(sorted(columns))}, got {versus!r}"
        )
    summary["versus"] = list(versus)
    mp = summ.get("map")
    if mp is not None and (
        not isinstance(mp, list) or len(mp) != 2 or any(m not in names for m in mp)
    ):
        raise CampaignError(
            f"{src}: [summary] map: expected two axis names (axes: {', '.join(names) or 'none'}), got {mp!r}"
        )
    summary["map"] = list(mp) if mp else None
    return summary


def campaign_from_dict(
    d: dict,
    source: str = "<dict>",
    base_dir: str | Path | None = None,
    interface: Interface | None = None,
    system: SystemStructure | str | Path | None = None,
) -> Campaign:
    """Validate a campaign given as a dict (the parsed TOML) and build it
    (``interface``, ``system``: see :func:`load_campaign`).

    Raises ``iwip_fmu.orchestration.studies.sweep.CampaignError`` naming ``source``, the key and what was expected.
    """
    src = source
    bdir = Path(base_dir) if base_dir is not None else Path.cwd()
    checks.table(src, "top level", d, error=CampaignError)
    for k in d:
        if k not in _TOP_KEYS:
            raise checks.unknown(src, "top level", k, _TOP_KEYS, error=CampaignError)
    base_path, base_dict = _base(src, bdir, d)
    sim = base_dict.get("simulation")
    named = sim.get("system") if isinstance(sim, dict) else None
    if not (isinstance(named, str) and Path(named).exists()):
        named = None  # absent, or invalid and named by the check of the base below
    structure = as_system(system if system is not None else named)
    if interface is None:
        interface = static_interface(structure)
    # validate the merged base as a scenario (the campaign's own keys come on top)
    try:
        Scenario.from_dict(
            base_dict,
            source=f"{src} (base {base_path.name} + [scenario])",
            base_dir=base_path.parent,
            interface=interface,
        )
    except ScenarioError as e:
        raise CampaignError(str(e)) from None

    def num(key: str, default: float, **kw) -> float:
        return checks.number(src, key, d.get(key, default), error=CampaignError, **kw)

    description = checks.string(src, "description", d.get("description", ""), error=CampaignError)
    seed = checks.integer(src, "seed", d.get("seed", 0), 0, error=CampaignError)
    success_tol = num("success_tol", 0.1, positive=True)
    success_hold = num("success_hold", 1.0, nonneg=True)
    seed_target = checks.string(
        src,
        "seed_target",
        d.get("seed_target", "plant.seed" if "seed" in (interface.get("plant") or {}) else ""),
        error=CampaignError,
    )
    if seed_target:
        kind = target_kind(src, "seed_target", seed_target, interface)
        info = kind[3] if kind[0] == "var" else None
        if (
            kind[0] != "var"
            or (info is None and kind[2] == "preset")
            or (info is not None and info.type != "Integer")
        ):
            raise CampaignError(
                f'{src}: seed_target: expected an Integer parameter "component.variable" or "", got {seed_target!r}'
            )
    overrides = _overrides(src, "[overrides]", d.get("overrides", {}), interface)
    variants = _variants(src, d, interface)

    axes: list[Axis] = []
    raw_a = d.get("axis", [])
    if not isinstance(raw_a, list):
        raise CampaignError(f"{src}: axis: expected an array of tables ([[axis]])")
    for i, a in enumerate(raw_a):
        axes.append(_parse_axis(src, i, a, interface, [x.name for x in axes]))
    if any(not a.is_grid for a in axes) and "samples" not in d:
        raise CampaignError(
            f"{src}: samples: missing key (expected the number of random draws per grid point, "
            "an integer >= 1, since an axis is random)"
        )
    samples = checks.integer(src, "samples", d.get("samples", 1), 1, error=CampaignError)
    summary = _summary(src, d, axes)

    vkey = "scheme" if "scheme" in d else "variant"
    n_pulses = len(base_dict.get("pulse", []))
    targets = [("seed_target", seed_target)] if seed_target else []
    targets += [(f"[overrides] {t!r}", t) for t in overrides]
    targets += [
        (f"[[{vkey}]] {s.name!r} overrides {t!r}", t) for s in variants for t in s.overrides
    ]
    targets += [(f"[[axis]] {a.name!r} targets", t) for a in axes for t in a.targets]
    for where, t in targets:
        kind = target_kind(src, where, t, interface)
        if kind[0] == "push" and (kind[1] or 1) > n_pulses:
            raise CampaignError(
                f"{src}: {where}: target {t!r} expects pulse #{kind[1] or 1}, but the scenario "
                f"(base + [scenario]) has {n_pulses} pulse(s)"
            )
    return Campaign(
        src,
        description,
        base_path,
        base_dict,
        seed,
        samples,
        success_tol,
        success_hold,
        seed_target,
        overrides,
        tuple(variants),
        tuple(axes),
        summary,
        interface,
        structure,
    )


def _parse_axis(src: str, i: int, a: Any, interface: Interface, taken: list[str]) -> Axis:
    w = f"[[axis]] #{i + 1}"
    checks.table(src, w, a, error=CampaignError)
    for k in a:
        if k not in _AXIS_KEYS:
            raise checks.unknown(src, w, k, _AXIS_KEYS, error=CampaignError)
    if "name" not in a:
        raise CampaignError(
            f"{src}: {w}: missing key 'name' (a column name; also the target unless 'targets' is given)"
        )
    name = checks.string(src, f"{w} name", a["name"], error=CampaignError)
    w = f"[[axis]] {name!r}"
    if name in taken:
        raise CampaignError(f"{src}: {w} name: expected a unique axis name, got {name!r} twice")
    if name in ID_COLUMNS + RESULT_COLUMNS + DERIVED_COLUMNS or name.startswith("metrics."):
        raise CampaignError(f"{src}: {w} name: {name!r} is a reserved column name")
    targets = a.get("targets", [name])
    if isinstance(targets, str):
        targets = [targets]
    if not isinstance(targets, list) or not targets:
        raise CampaignError(
            f"{src}: {w} targets: expected a non-empty list of targets, got {targets!r}"
        )
    kinds = [target_kind(src, f"{w} targets", t, interface) for t in targets]
    relative = a.get("relative", False)
    if not isinstance(relative, bool):
        raise CampaignError(f"{src}: {w} relative: expected true or false, got {relative!r}")
    values, dist, params = _distribution(src, w, a)
    if relative:
        nums = list(values) if values is not None else []
        if any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in nums):
            raise CampaignError(
                f"{src}: {w} values: relative = true needs numeric factors, got {list(values)!r}"
            )
        for t, k in zip(targets, kinds):
            if (
                k[0] == "var"
                and (
                    (k[3] is None and k[2] == "preset")
                    or (k[3] is not None and k[3].type not in ("Real", "Integer"))
                )
                or k[0] == "push"
                and k[2] == "target"
                or k[0] == "sim"
                and k[1] == "scheme"
            ):
                raise CampaignError(
                    f"{src}: {w} targets: relative = true needs numeric targets, got {t!r}"
                )
    return Axis(name, tuple(targets), values, dist, params, relative)


def _distribution(src: str, w: str, a: dict) -> tuple[tuple | None, str | None, dict]:
    """(values, dist, params) of an axis table: a grid, or dist = uniform ``| normal |`` choice."""

    def num(k: str, **kw) -> float:
        return checks.number(src, f"{w} {k}", a[k], error=CampaignError, **kw)

    dist = a.get("dist")
    params: dict[str, Any] = {}
    values = None
    if dist is None:
        if "values" not in a:
            raise CampaignError(
                f"{src}: {w}: expected 'values' (a grid) or 'dist' ({', '.join(DISTRIBUTIONS)})"
            )
        extra = [k for k in ("low", "high", "mean", "std", "weights") if k in a]
        if extra:
            raise CampaignError(f"{src}: {w} {extra[0]}: only for a random axis (add dist = ...)")
    else:
        dist = checks.string(src, f"{w} dist", dist, error=CampaignError)
        if dist not in DISTRIBUTIONS:
            raise CampaignError(
                f"{src}: {w} dist: expected one of {', '.join(DISTRIBUTIONS)}, got {dist!r}"
            )
    if dist is None or dist == "choice":
        values = a.get("values")
        if not isinstance(values, list) or not values:
            raise CampaignError(f"{src}: {w} values: expected a non-empty list, got {values!r}")
        values = tuple(values)
        if dist == "choice" and "weights" in a:
            wts = a["weights"]
            if (
                not isinstance(wts, list)
                or len(wts) != len(values)
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) or x < 0 for x in wts)
                or sum(wts) <= 0
            ):
                raise CampaignError(
                    f"{src}: {w} weights: expected {len(values)} numbers >= 0 with a positive sum, got {wts!r}"
                )
            params["weights"] = [float(x) for x in wts]
        bad = [k for k in ("low", "high", "mean", "std") if k in a]
        if bad:
            raise CampaignError(
                f"{src}: {w} {bad[0]}: not a parameter of {'a grid' if dist is None else 'dist = choice'}"
            )
    elif dist == "uniform":
        _only(src, w, a, ("low", "high"), dist)
        for k in ("low", "high"):
            if k not in a:
                raise CampaignError(
                    f"{src}: {w}: missing key {k!r} (dist = uniform needs low, high)"
                )
            params[k] = num(k)
        if not params["low"] < params["high"]:
            raise CampaignError(
                f"{src}: {w} high: expected a number > low = {params['low']!r}, got {params['high']!r}"
            )
    elif dist == "normal":
        _only(src, w, a, ("mean", "std", "low", "high"), dist)
        for k in ("mean", "std"):
            if k not in a:
                raise CampaignError(
                    f"{src}: {w}: missing key {k!r} (dist = normal needs mean, std; low, high clip)"
                )
        params["mean"] = num("mean")
        params["std"] = num("std", nonneg=True)
        for k in ("low", "high"):
            if k in a:
                params[k] = num(k)
        if "low" in params and "high" in params and not params["low"] < params["high"]:
            raise CampaignError(
                f"{src}: {w} high: expected a number > low = {params['low']!r}, got {params['high']!r}"
            )
    return values, dist, params


def _only(src: str, w: str, a: dict, allowed: tuple, dist: str) -> None:
    for k in ("values", "low", "high", "mean", "std", "weights"):
        if k in a and k not in allowed:
            raise CampaignError(
                f"{src}: {w} {k}: not a parameter of dist = {dist} (expected {', '.join(allowed)})"
            )
