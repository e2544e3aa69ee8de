"""The co-simulation master: FMI 2.0 and 3.0 co-simulation FMUs wired by the SSP file.

The last step of a command (parse -> system -> build -> master): a :class:`Master` takes the
command's :class:`~iwip_fmu.orchestration.ssp.SystemStructure`, is the only place that loads
FMUs (:func:`system.load_fmus`, through :mod:`iwip_fmu.host`), checks the connections and
each scenario against the loaded modelDescriptions, and runs.

Sampling semantics are those of :mod:`iwip_fmu.reference` (the two agree to rounding):

* **initialisation**, per FMU in Gauss-Seidel order: ``fmi2SetupExperiment``,
  ``fmi2EnterInitializationMode``, its inputs from the upstream outputs already
  initialised (others at their start values), ``fmi2ExitInitializationMode``, read its
  outputs. For the IWIP loop: the plant gives ``y0``, the observer resets with ``y0``
  (``d_hat = 0``), the controller computes ``tau0`` from ``y0`` and ``d_hat = 0``;
* **gauss-seidel**: per step the FMUs step in the order derived from the declared output
  dependencies (:func:`system.gauss_seidel_order`: plant -> observer -> controller), each
  on the newest outputs of the FMUs before it;
* **jacobi**: every FMU steps on the outputs at ``t_k`` (all inputs gathered first);
* time is ``k * h`` from an integer step counter; events (pulses, changes) are mapped to
  steps once and applied before step ``k``'s inputs are set (:mod:`~iwip_fmu.orchestration.master.events`).

The observer's ``tau_lag`` is set from the scheme (0 Gauss-Seidel, 1 Jacobi) and the
controller's sample time ``h`` to the communication step, unless the scenario sets them
(:func:`run.start_values`).

Options (of :class:`Master` and :meth:`iwip_fmu.orchestration.master.Master.run`; ``iwip-fmu run --stepper/--recorder``),
recorded in ``metrics.json`` as ``"stepper"`` and ``"recorder"``:

* ``stepper``: ``"auto"`` | ``"native"`` | ``"python"`` (:mod:`~iwip_fmu.orchestration.master.stepping`): the compiled loop
  (``iwip_fmu/native/cstep.c``, built at install) or the generated Python step, same bits;
* ``recorder``: ``"auto"`` | ``"inline"`` | ``"process"`` | ``"none"``
  (:mod:`iwip_fmu.orchestration.results.csv`): who formats ``results.csv``, same bytes.

A ``pacer`` (:class:`iwip_fmu.orchestration.pacing.Pacer`, :func:`make_pacer`) makes the loop
wait for each step's absolute deadline; its lateness statistics go into ``metrics.json``.

Teardown: ``fmi2Terminate`` per instance after a run; healthy instances stay in the
master's pool and the next run reuses them after ``fmi2Reset`` (pythonfmu 0.7.0 compiles
the slave module on every ``fmi2Instantiate`` and never frees the class); failed ones get
``fmi2FreeInstance``. The shared libraries are never unloaded (see :mod:`iwip_fmu.host.fmu`):
a loaded FMU is cached per process. :meth:`iwip_fmu.orchestration.master.Master.close` frees the pool; at exit every live
master is closed before the libraries are finalised.
"""

from __future__ import annotations

import os
import sys
import weakref
from pathlib import Path

from iwip_fmu.host.fmu import (
    CosimError,
    FmuLoadError,
    Instance,
    Interface,
    LoadedFMU,
    before_finalize,
    free_instance,
    load_fmu,
)
from iwip_fmu.host.native import NativeUnavailable

from ..pacing import Pacer
from ..results.csv import RECORDERS
from ..results.result import RunResult
from ..scenario import Scenario, ScenarioError, load_scenario, scenario_system, static_interface
from ..ssp import SSD_PATH, SystemStructure, as_system, read_ssd
from . import system as _system
from .run import Run, start_values
from .stepping import STEPPERS, resolve_stepper
from .units import check_connector_units

__all__ = [
    "Master",
    "get_master",
    "run_scenario",
    "make_pacer",
    "start_values",
    "RunResult",
    "CosimError",
    "FmuLoadError",
    "NativeUnavailable",
    "STEPPERS",
    "RECORDERS",
    "load_fmu",
]

_LIVE_MASTERS: weakref.WeakSet[Master] = weakref.WeakSet()


def _check_option(name: str, value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")
    return value


class Master:
    """A co-simulation of the components of an SSD, reusable across many runs.

    Parameters
    ----------
    ssd : SystemStructure or path
        The command's structure (:func:`iwip_fmu.orchestration.ssp.read_ssd`), or
        ``SystemStructure.ssd``, a folder holding it or an ``.ssp``, read here (default: the
        shipped one).
    fmu_dir : path, optional
        Folder in which ``resources/X.fmu`` resolves to ``X.fmu`` (default: next to the SSD
        if present there, else ``fmus/build``).
    stepper : str
        Default step loop of :mod:`~iwip_fmu.orchestration.master.run`: ``"auto"`` (native if built, else Python with one
        warning), ``"native"`` (raises :exc:`~iwip_fmu.host.native.NativeUnavailable` now if it cannot be used)
        or ``"python"``.
    recorder : str
        Default ``results.csv`` writer of :mod:`~iwip_fmu.orchestration.master.run`: ``"auto"``, ``"inline"``,
        ``"process"`` or ``"none"``.

    Loading reads every modelDescription, checks every connection endpoint (exists,
    output -> input, Real) and derives the Gauss-Seidel order; all before any FMI call.
    :mod:`~iwip_fmu.orchestration.master.run` checks the scenario's names against the loaded modelDescriptions (a
    mismatch is one ``iwip_fmu.orchestration.ScenarioError`` naming the FMU and the variable).
    :mod:`~iwip_fmu.orchestration.master.run` reuses idle instances after ``fmi2Reset`` (the libraries stay loaded).
    """

    def __init__(
        self,
        ssd: SystemStructure | str | Path | None = None,
        fmu_dir: str | Path | None = None,
        *,
        stepper: str = "auto",
        recorder: str = "auto",
    ):
        self.stepper = _check_option("stepper", stepper, STEPPERS)
        self.recorder = _check_option("recorder", recorder, RECORDERS)
        if stepper == "native":
            resolve_stepper("native")  # fail now, before loading anything
        self.system: SystemStructure = as_system(ssd)
        self.fmu_dir = fmu_dir
        self.fmus: dict[str, LoadedFMU] = _system.load_fmus(self.system, fmu_dir)
        _system.check_connections(self.system, self.fmus)
        check_connector_units(self.system, self.fmus)  # issue 27: units too
        #: Stepping order (Gauss-Seidel; also the initialisation order).
        self.order: list[str] = _system.gauss_seidel_order(self.system, self.fmus)
        #: ``{input "comp.var": source "comp.var"}``
        self.sources: dict[str, str] = _system.connection_sources(self.system)
        #: Reuse instances across runs (fmi2Reset) instead of fmi2FreeInstance/fmi2Instantiate:
        #: pythonfmu 0.7.0 compiles the slave module anew on every fmi2Instantiate and never
        #: releases the class (~8 kB per instance), fmi2Reset only re-creates the slave object.
        self.reuse_instances = True
        #: Idle instances kept for reuse, ``{component: Instance}``.
        self.pool: dict[str, Instance] = {}
        self._ssd_mtime = os.path.getmtime(self.system.path)
        _LIVE_MASTERS.add(self)

    # ---- structure
    def interface(self) -> Interface:
        """``{component: {variable: VarInfo}}`` from the loaded modelDescriptions."""
        return {c: f.interface() for c, f in self.fmus.items()}

    def columns(self, scenario: Scenario | None = None) -> list[str]:
        """Result columns: ``time``, then per component in SSD order: its connected outputs and
        the scenario's extra variables of that component (in the SSD's connector order, other
        extras after), then its unconnected (event-driven) inputs; every name is
        ``component.variable``."""
        return _system.columns(self.system, self.fmus, scenario)

    def layout(self, comp: str, scenario: Scenario | None = None) -> tuple[list[str], list[str]]:
        """``comp``'s columns: (read variables, unconnected inputs) as qualified names."""
        return _system.layout(self.system, self.fmus, comp, scenario)

    def is_stale(self) -> bool:
        """An FMU file or the SSD changed since loading."""
        try:
            return (
                not all(f.is_current() for f in self.fmus.values())
                or os.path.getmtime(self.system.path) > self._ssd_mtime
            )
        except OSError:
            return True

    # ---- running
    def run(
        self,
        scenario: Scenario,
        out_dir: str | Path | None = None,
        progress: bool | None = False,
        chunk: int = 1000,
        figure: bool = True,
        pacer=None,
        *,
        stepper: str | None = None,
        recorder: str | None = None,
        keep_results: bool | None = None,
    ) -> RunResult:
        """Run ``scenario``; write ``results.csv``, ``metrics.json`` and ``figure.png`` to ``out_dir``.

        Parameters
        ----------
        progress : bool or None
            Show a tqdm bar on stderr (only if stderr is a terminal); None = when the run
            has at least 10 000 steps.
        chunk : int
            Rows written (and flushed) at a time.
        pacer : iwip_fmu.orchestration.pacing.Pacer, optional
            Real-time pacing: ``pacer.wait(k)`` is called at the start of every step ``k``
            (absolute deadlines from the step counter, no drift); its statistics go into
            ``metrics["pacing"]`` (``metrics.json``) and ``iwip_fmu.orchestration.master.RunResult.pacing``.
        stepper, recorder : str, optional
            This run's options (default: the master's); what ran is in
            ``iwip_fmu.orchestration.master.RunResult.stepper`` / ``iwip_fmu.orchestration.master.RunResult.recorder`` and ``metrics.json``.
        keep_results : bool or None
            True: every row in memory for ``iwip_fmu.orchestration.master.RunResult.results`` (refused before the run if
            it cannot fit); False: rows only streamed to ``results.csv``, constant memory,
            ``results`` None; None (default): kept when they fit in a quarter of the available
            memory (:mod:`~iwip_fmu.orchestration.master.run`).

        Raises
        ------
        ScenarioError
            The scenario names a variable the FMUs do not have (before any FMI call).
        CosimError
            An FMU call failed or an output is not finite; ``results.csv`` holds all rows
            before the failing step.
        NativeUnavailable
            ``stepper="native"`` and the native stepper cannot be used.
        """
        stepper = _check_option("stepper", stepper or self.stepper, STEPPERS)
        recorder = _check_option("recorder", recorder or self.recorder, RECORDERS)
        self.check_scenario(scenario)
        out = Path(out_dir) if out_dir is not None else None
        return Run(
            self, scenario, out, progress, chunk, figure, pacer, recorder, stepper, keep_results
        ).execute()

    def check_scenario(self, scenario: Scenario) -> None:
        """Check ``scenario``'s names against the loaded FMUs and that its events act on
        unconnected inputs or parameters; ``iwip_fmu.orchestration.ScenarioError`` otherwise (before any FMI call)."""
        scenario.check(self.interface(), {c: f.path for c, f in self.fmus.items()})
        for ch in scenario.changes:
            if ch.target in self.sources:
                raise ScenarioError(
                    f"{scenario.source}: [[change]] target {ch.target!r}: this input is connected "
                    f"from {self.sources[ch.target]}; only unconnected inputs and tunable parameters can be changed"
                )
        for p in scenario.pulses:
            if p.target in self.sources:
                raise ScenarioError(
                    f"{scenario.source}: [[pulse]] target {p.target!r}: this input is connected "
                    f"from {self.sources[p.target]}; pulses act on unconnected inputs"
                )

    def close(self) -> None:
        """Free the idle instances kept for reuse (the libraries stay loaded, see the module doc).

        The master stays usable: the next run instantiates anew. Called at interpreter exit
        for every master still alive.
        """
        while self.pool:
            free_instance(self.pool.popitem()[1])

    def __del__(self):
        try:
            if not sys.is_finalizing():
                self.close()
        except Exception:
            pass

    def __enter__(self) -> Master:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _close_all_masters() -> None:
    for m in list(_LIVE_MASTERS):
        try:
            m.close()
        except Exception:  # pragma: no cover
            pass


before_finalize(_close_all_masters)  # idle instances are freed while the libraries are intact

_MASTERS: dict[tuple, Master] = {}


def get_master(
    ssd: SystemStructure | str | Path | None = None, fmu_dir: str | Path | None = None
) -> Master:
    """A cached :class:`Master` for ``(ssd, fmu_dir)``; rebuilt when an FMU file or the SSD changed.

    ``ssd``: a :class:`~iwip_fmu.orchestration.ssp.SystemStructure` (keyed by what it was
    read from) or a path (None: the shipped SSD)."""
    origin = ssd.origin if isinstance(ssd, SystemStructure) else Path(ssd or SSD_PATH)
    key = (str(origin.resolve()), str(Path(fmu_dir).resolve()) if fmu_dir else None)
    m = _MASTERS.get(key)
    if m is not None and not m.is_stale():
        return m
    m = _MASTERS[key] = Master(ssd, fmu_dir)
    return m


def make_pacer(realtime, step: float):
    """``realtime`` as a pacer: None/False -> None, True -> RTF 1, a number -> that RTF, a
    :class:`iwip_fmu.orchestration.pacing.Pacer` (or any object with ``wait(k)`` and ``stats()``) as is."""
    if realtime is None or realtime is False:
        return None
    if hasattr(realtime, "wait"):
        return realtime
    return Pacer(step, rtf=1.0 if realtime is True else float(realtime))


def run_scenario(
    scenario: Scenario | str | Path,
    out_dir: str | Path | None = None,
    fmu_dir: str | Path | None = None,
    progress: bool | None = False,
    ssd: str | Path | None = None,
    realtime=None,
    *,
    stepper: str = "auto",
    recorder: str = "auto",
    keep_results: bool | None = None,
) -> RunResult:
    """Run a scenario (a ``iwip_fmu.orchestration.Scenario``, a path or a shipped scenario's name).

    The FMUs are loaded once per process (see :func:`get_master`); ``ssd`` defaults to the
    scenario's ``simulation.system`` or the shipped ``SystemStructure.ssd``. ``realtime``:
    None (as fast as possible), a target real-time factor (``1.0`` = wall clock) or a
    :class:`iwip_fmu.orchestration.pacing.Pacer` (see :func:`make_pacer`); the lateness statistics
    go into ``metrics.json`` under ``"pacing"``. ``stepper``/``recorder``/``keep_results``: see
    :meth:`iwip_fmu.orchestration.master.Master.run`.
    """
    if isinstance(scenario, Scenario):
        system = as_system(ssd or scenario.system)
    else:  # parse -> system: the SSD read once, the scenario checked against its tables
        system = read_ssd(ssd or scenario_system(scenario) or SSD_PATH)
        scenario = load_scenario(scenario, interface=static_interface(system))
    m = get_master(system, fmu_dir)
    return m.run(
        scenario,
        out_dir=out_dir,
        progress=progress,
        pacer=make_pacer(realtime, scenario.step),
        stepper=stepper,
        recorder=recorder,
        keep_results=keep_results,
    )
