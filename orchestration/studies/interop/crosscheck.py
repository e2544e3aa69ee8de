"""``iwip-fmu crosscheck``: the paper scenario in the fmpy master (Jacobi), ecos, libcosim and fmucontainer.

One set of FMU files (built, then made native-loadable by :mod:`iwip_fmu.export.loader`) and one SSP
(:func:`iwip_fmu.orchestration.ssp.pack_ssp`: ``SystemStructure.ssd`` + ``resources/*.fmu``) go to
every master. What the scenario adds to the SSP is carried by standard means only:

- the start values (scenario tables, the controller preset, the master's ``h`` and the
  Jacobi ``tau_lag = 1``) as one SSP parameter set, ``ssd:ParameterBindings`` with inline
  ``ssv:ParameterSet name="<scenario>"`` on each component (the wiring is not touched).
  libcosim applies it on load; ecos applies it with ``--parameterSet <scenario>``;
- the pushes on ``plant.d1`` as each tool's timed actions: an ecos ``--scenarioConfig``
  XML, a libcosim override manipulator set before the step.

fmu-manipulation-toolbox's ``fmucontainer`` (:mod:`~iwip_fmu.orchestration.studies.interop.fmutoolbox`) reads the same ``IWIP.ssp``
but ignores parameter bindings: it gets the start values as container start values and
the pushes as a container input; fmpy runs the container.

The step is the scenario's, or ``step`` (``iwip-fmu crosscheck --step``): the master, ecos,
libcosim and the container all run at it (``h`` = that step on every component).

Per signal the max absolute difference to the fmpy master is printed; the exit code is the
number of (tool, signal) pairs over the tolerance. ecos's CLI writes its CSV with
``std::to_string`` (6 decimals), so its CLI run is judged with that rounding taken into
account (its CSV is compared with the fmpy values printed the same way), and the ecos engine is also read at full precision
in-process through ecospy (the same libecos).  See docs/interop.md.

``fmi_version=3`` (``iwip-fmu crosscheck --fmi-version 3``): the same scenario, SSP 1.0 file
(``ssc:Real`` connectors, one parameter set) and pushes, with the FMU files replaced by their
FMI 3.0 variants (same names), in the master, ecos and ecospy. libcosim (libcosimpy 0.0.6)
has no FMI 3.0 importer (libcosim issue #741) and crashes in ``add_local_slave`` on the NULL
it then gets, so :func:`libcosim_guard` reports :data:`LIBCOSIM_UNSUPPORTED` from the
modelDescriptions before any libcosim call; fmu-manipulation-toolbox's container is not run
on FMI 3.0 FMUs (not verified).
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from iwip_fmu.errors import IwipError
from iwip_fmu.export.builder import build_fmus
from iwip_fmu.export.loader import make_all_native_loadable
from iwip_fmu.export.validate import fmu_shaping_problems
from iwip_fmu.fmi_names import fmi_version_of
from iwip_fmu.model.events import pulse_table, pulse_value
from iwip_fmu.orchestration.figure import plot_results
from iwip_fmu.orchestration.master import get_master, start_values
from iwip_fmu.orchestration.scenario import load_scenario
from iwip_fmu.orchestration.ssp import DEFAULT_FMU_DIR, SSD_PATH, pack_ssp, read_ssd

from .fmutoolbox import build_toolbox_container, run_toolbox_container, toolbox_version
from .tools import (
    SetAction,
    ToolMissing,
    ecos_executable,
    ecos_version,
    libcosim_available,
    libcosim_version,
    run_ecos,
    run_libcosim,
)

#: signals compared, with the target tolerance
SIGNALS = (
    "plant.theta1",
    "plant.dtheta1",
    "plant.dtheta2",
    "controller.tau",
    "observer.d1_hat",
    "observer.d2_hat",
)
#: also reported (not counted)
EXTRA_SIGNALS = ("plant.theta2", "controller.sigma")
TOL = 1e-9
DEFAULT_SCENARIO = "paper_dostw"
TOOLS = ("ecos", "ecospy", "libcosim", "fmucontainer")
#: the tools of the cross-check per FMI version (FMI 3.0: libcosim is reported, never called)
TOOLS_BY_VERSION = {2: TOOLS, 3: ("ecos", "ecospy", "libcosim")}
#: what is reported for libcosim on FMI 3.0 FMUs
LIBCOSIM_UNSUPPORTED = "FMI 3.0 not supported by libcosim"

SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"

#: How every host is timed (the fmpy master and each third-party host alike).
TIMING = (
    "wall clock of loading the FMUs and stepping them, recording the compared signals "
    "(no SSP packing, FMU or container build, figure)"
)


# --------------------------------------------------------------------------- inputs of the run
def scenario_start_values(sc, fmu_dir: Path) -> dict[str, dict[str, Any]]:
    """``{component: {variable: value}}``: what the fmpy master sets before initialisation.

    The master's own values first (``h`` = step on every component that has it, observer ``tau_lag`` = 0 for
    Gauss-Seidel / 1 for Jacobi), then the scenario's tables (preset expanded).
    """

    m = get_master(sc.system, fmu_dir)
    return start_values(m, sc)


def scenario_actions(sc) -> list[SetAction]:
    """The scenario's pulses as set-actions ``(k, target, value)`` at each breakpoint.

    Same arithmetic as the master: ``k = round(t / h)``, value = the input's start value (0)
    plus the sum of the pulses active during step ``k``.
    """

    if sc.changes:
        raise ValueError(f"{sc.source}: [[change]] events are not mapped to third-party tools")
    table = pulse_table(list(sc.pulses), sc.step)
    ks = sorted({r[1] for r in table} | {r[2] for r in table})
    targets = sorted({r[0] for r in table})
    return [
        SetAction(k, tgt, 0.0 + pulse_value(table, tgt, k))
        for k in ks
        if k <= sc.n_steps
        for tgt in targets
    ]


def _ssv_value(v: Any) -> str:
    if isinstance(v, bool):
        return f'<ssv:Boolean value="{"true" if v else "false"}"/>'
    if isinstance(v, int):
        return f'<ssv:Integer value="{v}"/>'
    if isinstance(v, float):
        return f'<ssv:Real value="{v!r}"/>'
    return f"<ssv:String value={quoteattr(str(v))}/>"


def add_parameter_set(ssd_text: str, name: str, values: dict[str, dict[str, Any]]) -> str:
    """The SSD text with an inline ``ssv:ParameterSet name=<name>`` bound to each component.

    Only ``ssd:ParameterBindings`` elements are inserted (after each component's
    ``ssd:Connectors``); components, connectors and connections stay as they are.
    """
    out = ssd_text
    for comp, vals in values.items():
        if not vals:
            continue
        params = "\n".join(
            f"                  <ssv:Parameter name={quoteattr(k)}>{_ssv_value(v)}</ssv:Parameter>"
            for k, v in vals.items()
        )
        block = (
            "        <ssd:ParameterBindings>\n"
            "          <ssd:ParameterBinding>\n"
            "            <ssd:ParameterValues>\n"
            f'              <ssv:ParameterSet xmlns:ssv="{SSV_NS}" version="1.0" name={quoteattr(name)}>\n'
            "                <ssv:Parameters>\n"
            f"{params}\n"
            "                </ssv:Parameters>\n"
            "              </ssv:ParameterSet>\n"
            "            </ssd:ParameterValues>\n"
            "          </ssd:ParameterBinding>\n"
            "        </ssd:ParameterBindings>\n"
        )
        start = out.find(f'<ssd:Component name="{comp}"')
        if start < 0:
            raise ValueError(f"SSD has no component {comp!r}")
        end = out.find("</ssd:Connectors>", start)
        if end < 0 or end > out.find("</ssd:Component>", start):
            raise ValueError(f"SSD component {comp!r} has no ssd:Connectors")
        end += len("</ssd:Connectors>")
        nl = out.find("\n", end) + 1
        out = out[:nl] + block + out[nl:]
    return out


def make_scenario_ssp(
    sc, fmu_dir: Path, out_dir: Path, values: dict[str, dict[str, Any]]
) -> tuple[Path, Path, str]:
    """Pack the project's SSP and its scenario variant; returns (plain .ssp, scenario .ssp folder, set name).

    The plain one is :func:`iwip_fmu.orchestration.ssp.pack_ssp` unchanged; the scenario one is the
    same SSD plus the parameter set (see :func:`add_parameter_set`), as a folder and a zip.
    """
    import zipfile

    ssd = Path(sc.system) if sc.system else SSD_PATH
    if ssd.is_dir():
        ssd = ssd / "SystemStructure.ssd"
    plain = pack_ssp(fmu_dir, out_dir / "IWIP.ssp", ssd)
    name = sc.name + ("_jacobi" if sc.scheme == "jacobi" else "")
    folder = out_dir / f"IWIP_{name}"
    if folder.exists():
        shutil.rmtree(folder)
    with zipfile.ZipFile(plain) as zf:
        zf.extractall(folder)
    ssd_file = folder / "SystemStructure.ssd"
    ssd_file.write_text(add_parameter_set(ssd_file.read_text(), name, values))
    return plain, folder, name


# --------------------------------------------------------------------------- the runs
@dataclass
class ToolResult:
    tool: str
    version: str
    ok: bool
    data: dict[str, np.ndarray] = field(default_factory=dict)
    wall: float = 0.0
    note: str = ""
    cmd: list[str] = field(default_factory=list)


def pack_ssp_zip(folder: Path) -> Path:
    import zipfile

    z = folder.with_suffix(".ssp")
    with zipfile.ZipFile(z, "w", zipfile.ZIP_DEFLATED) as zf:
        for f in sorted(folder.rglob("*")):
            if f.is_file():
                zf.write(f, f.relative_to(folder).as_posix())
    return z


def run_ecos_cli(
    ssp_folder: Path, set_name: str, sc, actions: list[SetAction], out: Path, parallel: bool = True
) -> ToolResult:
    """ecos CLI as a plain subprocess on the scenario ``.ssp`` (zip), no LD_PRELOAD."""

    try:
        ecos_executable()
    except ToolMissing as e:
        return ToolResult("ecos", "-", False, note=str(e))
    ssp = pack_ssp_zip(ssp_folder)
    t0 = time.perf_counter()
    r = run_ecos(
        ssp,
        sc.step,
        sc.n_steps,
        out,
        actions,
        parallel=parallel,
        extra_args=["--parameterSet", set_name],
    )
    wall = time.perf_counter() - t0
    ok = r.returncode == 0 and len(r.time) == sc.n_steps + 1
    note = "" if ok else f"rc={r.returncode}, {len(r.time)} rows; stderr: {r.stderr.strip()[-400:]}"
    return ToolResult("ecos", ecos_version(), ok, r.data, wall, note, r.cmd)


def run_ecospy(
    ssp_folder: Path, set_name: str, sc, actions: list[SetAction], variables: list[str]
) -> ToolResult:
    """The ecos engine in-process through ecospy's C API, read at full precision after each step."""
    try:
        from ecospy.EcosSimulation import EcosSimulation, SimulationListener
    except ImportError as e:
        return ToolResult("ecospy", "-", False, note=f"ecospy not installed: {e}")
    from importlib.metadata import version

    n, h = sc.n_steps, sc.step
    ids = {v: v.replace(".", "::", 1) for v in variables}
    data = {v: np.full(n + 1, np.nan) for v in variables}

    by_k: dict[int, list[SetAction]] = {}
    for a in actions:
        by_k.setdefault(a.k, []).append(a)

    class Rec(SimulationListener):
        # ecospy's own scenario API has no eps (ecos fires a timed action when
        # |t_sim - t| < eps or t < t_sim, t_sim accumulated): set the inputs before
        # the step instead, by step index, as the master does.
        def pre(self, info):
            for a in by_k.get(int(info.iterations), ()):
                sim.set_real(a.target.replace(".", "::", 1), float(a.value))

        def post(self, info):
            k = int(info.iterations)
            if 0 <= k <= n:
                for v, i in ids.items():
                    data[v][k] = sim.get_real(i)

    t0 = time.perf_counter()
    sim = EcosSimulation(step_size=h, ssp_path=str(ssp_folder))
    try:
        sim.init(parameter_set=set_name)
        for v, i in ids.items():
            data[v][0] = sim.get_real(i)
        sim.add_listener("iwip_recorder", Rec())
        sim.step(n)
        sim.terminate()
    finally:
        sim.free()
    wall = time.perf_counter() - t0
    ok = all(np.isfinite(a).all() for a in data.values())
    return ToolResult("ecospy", version("ecospy"), ok, data, wall, "" if ok else "missing samples")


def run_libcosim_tool(
    ssp_folder: Path, sc, actions: list[SetAction], variables: list[str]
) -> ToolResult:

    if not libcosim_available():
        return ToolResult("libcosim", "-", False, note="libcosimpy not installed")
    t0 = time.perf_counter()
    _, data = run_libcosim(ssp_folder, sc.step, sc.n_steps, variables, actions)
    wall = time.perf_counter() - t0
    ok = all(np.isfinite(a).all() for a in data.values())
    return ToolResult(
        "libcosim", libcosim_version(), ok, data, wall, "" if ok else "missing samples"
    )


def run_fmucontainer_tool(
    plain_ssp: Path,
    sc,
    values: dict[str, dict[str, Any]],
    actions: list[SetAction],
    variables: list[str],
    out: Path,
) -> ToolResult:
    """fmu-manipulation-toolbox's container FMU built from the plain ``IWIP.ssp``, run by fmpy (:mod:`~iwip_fmu.orchestration.studies.interop.fmutoolbox`)."""

    try:
        version = toolbox_version()
    except ToolMissing as e:
        return ToolResult("fmucontainer", "-", False, note=str(e))
    fmu = build_toolbox_container(
        plain_ssp, out / "IWIPToolboxContainer.fmu", sc.step, values, variables
    )
    t0 = time.perf_counter()  # timed as every host: load + steps (not the container's build)
    try:
        data = run_toolbox_container(fmu, sc.n_steps, sc.step, actions, variables)
    except RuntimeError as e:
        return ToolResult("fmucontainer", version, False, note=str(e), cmd=[str(fmu)])
    wall = time.perf_counter() - t0
    ok = all(len(a) == sc.n_steps + 1 and np.isfinite(a).all() for a in data.values())
    return ToolResult(
        "fmucontainer", version, ok, data, wall, "" if ok else "missing samples", [str(fmu)]
    )


# --------------------------------------------------------------------------- comparison
def printed_like_ecos(x: np.ndarray) -> np.ndarray:
    """``x`` as ecos's CSV prints it (``std::to_string(double)`` = ``%f``) and read back."""
    return np.array([float(f"{v:f}") for v in np.asarray(x, float)])


def compare(
    ref: dict[str, np.ndarray], other: dict[str, np.ndarray], signals, printed: bool = False
) -> dict[str, dict[str, Any]]:
    """Per signal: max ``|other - ref|`` over all samples and where.

    ``printed``: ``other`` was read from an ecos CSV (6 decimals); then ``max_abs`` is
    against ``ref`` printed the same way (0 when the values are identical up to the
    printing) and ``max_abs_raw`` against ``ref`` itself (at most 5e-7 more).
    """
    out = {}
    for s in signals:
        a, b = np.asarray(ref[s], float), np.asarray(other.get(s, []), float)
        if b.shape != a.shape:
            out[s] = {"max_abs": float("inf"), "note": f"{b.size} samples, expected {a.size}"}
            continue
        raw = np.abs(b - a)
        d = np.abs(b - printed_like_ecos(a)) if printed else raw
        k = int(np.argmax(d))
        out[s] = {"max_abs": float(d[k]), "at_k": k, "max_ref": float(np.max(np.abs(a)))}
        if printed:
            out[s]["max_abs_raw"] = float(np.max(raw))
    return out


@dataclass
class CrosscheckReport:
    scenario: str
    n_steps: int
    step: float
    fmpy_wall: float
    tools: dict[str, ToolResult]
    diffs: dict[str, dict[str, dict[str, Any]]]
    tol: float
    failures: int
    fmu_problems: list[str] = field(default_factory=list)

    def fastest_peer(self) -> ToolResult | None:
        """The third-party host that ran fastest (on :data:`TIMING`), or None if none ran."""
        ran = [r for r in self.tools.values() if r.ok and r.wall > 0.0]
        return min(ran, key=lambda r: r.wall) if ran else None

    def as_dict(self) -> dict:
        return {
            "scenario": self.scenario,
            "n_steps": self.n_steps,
            "step": self.step,
            "tolerance": self.tol,
            "fmpy_wall_s": self.fmpy_wall,
            "failures": self.failures,
            "tools": {
                k: {
                    "version": t.version,
                    "ok": t.ok,
                    "wall_s": t.wall,
                    "note": t.note,
                    "cmd": t.cmd,
                }
                for k, t in self.tools.items()
            },
            "max_abs_diff": self.diffs,
            "fmu_problems": self.fmu_problems,
            "timing": TIMING,
            "fastest_peer": None if (p := self.fastest_peer()) is None else p.tool,
            "master_speedup": None if p is None else p.wall / max(self.fmpy_wall, 1e-12),
        }


def crosscheck(
    scenario: str = DEFAULT_SCENARIO,
    out: Path | None = None,
    fmu_dir: Path | None = None,
    tools: tuple[str, ...] | None = None,
    tol: float = TOL,
    parallel: bool = True,
    step: float | None = None,
    fmi_version: int = 2,
) -> CrosscheckReport:
    """Run the scenario (Jacobi) in the fmpy master and the third-party tools and compare.

    ``step``: the communication step of every run (default: the scenario's); the scenario's
    stop time and pulse times stay, so they must be multiples of it. ``fmi_version``: 2 or 3,
    the FMUs' version (``tools`` default :data:`TOOLS_BY_VERSION` of it).
    """
    if fmi_version not in TOOLS_BY_VERSION:
        raise IwipError(f"--fmi-version must be 2 or 3, got {fmi_version!r}")
    known = TOOLS_BY_VERSION[fmi_version]
    tools = known if tools is None else tools
    v3 = fmi_version == 3
    out = Path(out or ("out/crosscheck-fmi3" if v3 else "out/crosscheck")).resolve()
    out.mkdir(parents=True, exist_ok=True)
    fmus = out / "fmus"
    fmus.mkdir(exist_ok=True)
    if v3:
        unknown = [t for t in tools if t not in known]
        if unknown:
            raise IwipError(
                f"--fmi-version 3: unknown tool(s) {', '.join(unknown)}; known: {', '.join(known)}"
            )
    files = stage_fmus(fmu_dir, fmus, fmi_version)
    if not v3:
        make_all_native_loadable(sorted(fmus.glob("*.fmu")))

    sc = replace(load_scenario(scenario), scheme="jacobi")
    if step is not None:
        sc = _at_step(sc, step)
    unknown = [t for t in tools if t not in known]
    if unknown:
        raise IwipError(f"unknown tool(s) {', '.join(unknown)}; known: {', '.join(known)}")
    ref_dir = out / ("master" if v3 else "fmpy")
    t0 = time.perf_counter()  # TIMING: load + steps + recording, as every host below
    ref = get_master(sc.system, fmus).run(sc, out_dir=ref_dir, figure=False)
    fmpy_wall = time.perf_counter() - t0
    plot_results(ref.results, ref_dir / "figure.png", title=sc.description or sc.name)
    ref_data = ref.results
    signals = [s for s in SIGNALS + EXTRA_SIGNALS if s in ref_data]
    values = scenario_start_values(sc, fmus)
    actions = scenario_actions(sc)
    plain, folder, set_name = make_scenario_ssp(sc, fmus, out, values)
    if not v3:
        (out / "ecos_scenario_actions.json").write_text(
            json.dumps([a.__dict__ for a in actions], indent=1)
        )

    results: dict[str, ToolResult] = {}
    for tool in tools:
        if tool == "ecos":
            results[tool] = run_ecos_cli(
                folder, set_name, sc, actions, out / "ecos", parallel=parallel
            )
        elif tool == "ecospy":
            results[tool] = run_ecospy(folder, set_name, sc, actions, signals)
        elif tool == "libcosim" and v3:
            note = libcosim_guard(files)
            results[tool] = ToolResult("libcosim", "-", False, note=note or "not run")
        elif tool == "libcosim":
            results[tool] = run_libcosim_tool(folder, sc, actions, signals)
        else:
            results[tool] = run_fmucontainer_tool(
                plain, sc, values, actions, signals, out / "fmucontainer"
            )
    diffs = {
        t: compare(ref_data, r.data, signals, printed=(t == "ecos"))
        for t, r in results.items()
        if r.ok
    }
    failures = 0
    for t, r in results.items():
        if v3 and t == "libcosim" and not r.ok:
            continue  # reported, not counted: no FMI 3.0 in libcosim
        if not r.ok:
            failures += len(SIGNALS)
            continue
        failures += sum(1 for s in SIGNALS if s in diffs[t] and not diffs[t][s]["max_abs"] <= tol)
    problems = fmu_shaping_problems(fmus) if failures and not v3 else []
    name = f"{sc.name} (FMI 3.0)" if v3 else sc.name
    rep = CrosscheckReport(
        name, sc.n_steps, sc.step, fmpy_wall, results, diffs, tol, failures, problems
    )
    (out / "crosscheck.json").write_text(json.dumps(rep.as_dict(), indent=2) + "\n")
    return rep


def _at_step(sc, step: float):
    """The scenario at communication step ``step`` (stop time and pulse times must be multiples of it)."""
    if not (step > 0.0 and np.isfinite(step)):
        raise IwipError(f"--step must be a positive number of seconds, got {step!r}")
    for what, t in (
        [("stop_time", sc.stop_time)]
        + [(f"pulse at {p.start!r} s", p.start) for p in sc.pulses]
        + [(f"pulse end at {p.start + p.duration!r} s", p.start + p.duration) for p in sc.pulses]
    ):
        if abs(t / step - round(t / step)) > 1e-9:
            raise IwipError(f"{sc.source}: {what} is not a multiple of the step {step!r} s")
    return replace(sc, step=step)


def stage_fmus(fmu_dir: Path | None, dest: Path, fmi_version: int = 2) -> list[Path]:
    """The SSD's FMUs copied into ``dest``; returns their paths.

    FMI 2.0: from ``fmu_dir`` (default ``fmus/build``, built there if missing). FMI 3.0: from
    ``fmu_dir``, else built into ``dest``; every file must be FMI 3.0.
    """
    names = [Path(c.source).name for c in read_ssd(SSD_PATH).components.values()]
    if fmi_version == 3 and fmu_dir is None:
        print(f"iwip-fmu crosscheck: building the FMI 3.0 FMUs into {dest} ...", file=sys.stderr)
        build_fmus(dest, [n[:-4] for n in names], fmi_version=3)
        src = dest
    else:
        src = Path(fmu_dir) if fmu_dir else DEFAULT_FMU_DIR
        missing = [n for n in names if not (src / n).is_file()]
        if missing and (fmu_dir is not None or fmi_version == 3):
            if fmi_version == 3:
                raise IwipError(f"{src}: missing {', '.join(missing)}")
            raise FileNotFoundError(f"{src}: missing {', '.join(missing)}")
        if missing:
            print(f"iwip-fmu crosscheck: building the FMUs into {src} ...", file=sys.stderr)
            build_fmus(src)
        for n in names:
            shutil.copyfile(src / n, dest / n)
    out = [dest / n for n in names]
    wrong = [p.name for p in out if not fmi_version_of(p).startswith("3.")]
    if fmi_version == 3 and wrong:
        raise IwipError(
            f"--fmi-version 3: {', '.join(wrong)} in {fmu_dir} are not FMI 3.0 FMUs "
            "(iwip-fmu build --fmi-version 3)"
        )
    return out


def libcosim_guard(fmus: list[Path]) -> str | None:
    """:data:`LIBCOSIM_UNSUPPORTED` (naming the FMUs) if any of ``fmus`` is FMI 3.0, else None.

    Reads only the modelDescriptions: libcosimpy 0.0.6 segfaults on an FMI 3.0 FMU.
    """
    three = [p.name for p in fmus if fmi_version_of(p).startswith("3.")]
    if three:
        return f"{LIBCOSIM_UNSUPPORTED} ({', '.join(three)}: libcosim issue #741; not called)"
    return None


def format_report(rep: CrosscheckReport) -> str:
    lines = [
        f"scenario {rep.scenario} (Jacobi), {rep.n_steps} steps of {rep.step} s; fmpy master {rep.fmpy_wall:.1f} s"
    ]
    for t, r in rep.tools.items():
        lines.append(
            f"{t} {r.version}: " + (f"ran in {r.wall:.1f} s" if r.ok else f"FAILED: {r.note}")
        )
    peer = rep.fastest_peer()
    if peer is not None:
        lines.append(
            f"fastest third-party host: {peer.tool} {peer.wall:.2f} s, fmpy master "
            f"{rep.fmpy_wall:.2f} s: the master {peer.wall / max(rep.fmpy_wall, 1e-12):.2f}x as fast "
            f"(timed as: {TIMING})"
        )
    tools = [t for t in rep.tools if t in rep.diffs]
    if tools:
        head = f"{'signal':<20}" + "".join(f"{t:>14}" for t in tools)
        lines += ["", "max |tool - fmpy master|:", head]
        for s in SIGNALS + EXTRA_SIGNALS:
            if not all(s in rep.diffs[t] for t in tools):
                continue
            row = f"{s:<20}"
            for t in tools:
                d = rep.diffs[t][s]["max_abs"]
                flag = "" if s not in SIGNALS else (" " if d <= rep.tol else "!")
                row += f"{d:>13.3e}{flag}"
            lines.append(row)
        if "ecos" in tools:
            raw = max(
                rep.diffs["ecos"][s].get("max_abs_raw", 0.0)
                for s in SIGNALS
                if s in rep.diffs["ecos"]
            )
            lines.append(
                f"ecos: its CSV prints 6 decimals (std::to_string); compared with the fmpy values printed the "
                f"same way (max raw difference {raw:.3e})"
            )
        lines.append(f"tolerance {rep.tol:g}; '!' = over; {rep.failures} signal(s) over")
    if rep.fmu_problems:
        lines += ["", "FMU properties the match needs (docs/interop.md):"] + [
            f"  - {p}" for p in rep.fmu_problems
        ]
    return "\n".join(lines)
