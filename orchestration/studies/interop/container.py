"""The closed loop as one FMU: the three FMUs in fmpy's container FMU (``fmpy.container_fmu``).

:func:`build_closed_loop` packs the FMUs named by the project's SSD into one FMI 2.0
co-simulation FMU whose connections are the SSD's; the container (fmpy 0.3.32's Rust
``container_fmu`` binary, ``resources/container.json``) steps its components with a fixed
step and exchanges the connected values between steps. The container exposes:

- inputs ``d1``, ``d2`` (the plant's unconnected disturbance inputs),
- outputs ``theta1, dtheta1, theta2, dtheta2`` (plant), ``tau, sigma, theta1d`` (controller),
  ``d1_hat, d2_hat`` (observer),
- parameters ``<component>.<name>`` for the components' parameters, with the start values
  given (by default the scenario's start values and the master's Jacobi values).

``fmpy.simulate_fmu(closed_loop.fmu, step_size=h, output_interval=h, input=...)`` runs it.
``iwip-fmu build --closed-loop [SCENARIO]`` writes it next to the FMUs (:data:`CLOSED_LOOP_NAME`);
with ``--fmi-version 3`` it is an FMI 3.0 container (``binaries/x86_64-linux``, independent
variable ``time`` at value reference 0) of the FMI 3.0 FMUs: the same Rust binary exports the
``fmi3*`` functions and loads each component by its ``fmiMajorVersion`` (docs/fmi3.md).

The container exchanges the connected values inside Initialization Mode only (not after
``fmi2ExitInitializationMode``); the FMUs' outputs are valid there (plant: initial
measurement, controller: provisional first sample, observer: 0) and the observer starts
with the torque before the start time = 0, so the container computes the master's Jacobi
loop bit for bit (:func:`compare_closed_loop`, docs/interop.md).
"""

from __future__ import annotations

import json
import re
import tempfile
import uuid
import zipfile
from pathlib import Path
from typing import Any

from iwip_fmu.model.variables import CONTROLLER, OBSERVER, PLANT
from iwip_fmu.orchestration.master import run_scenario
from iwip_fmu.orchestration.scenario import load_scenario
from iwip_fmu.orchestration.ssp import SSD_PATH, read_ssd

from .crosscheck import SIGNALS, scenario_actions, scenario_start_values

#: container variable -> (component, variable), outputs
OUTPUTS = {
    name: (comp, name)
    for comp, spec in (("plant", PLANT), ("controller", CONTROLLER), ("observer", OBSERVER))
    for name in spec.names("output")
}
INPUTS = {"d1": ("plant", "d1"), "d2": ("plant", "d2")}
#: file name of the container FMU written by ``iwip-fmu build --closed-loop``
CLOSED_LOOP_NAME = "IWIPClosedLoop.fmu"


def _fmt_start(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v) if isinstance(v, float) else str(v)


def build_closed_loop(
    fmu_dir: str | Path,
    out: str | Path,
    step: float = 1e-3,
    start_values: dict[str, dict[str, Any]] | None = None,
    parallel: bool = False,
    fmi_version: str = "2",
) -> Path:
    """Write the container FMU ``out`` from the FMUs in ``fmu_dir`` wired as the project's SSD.

    ``start_values``: ``{component: {parameter: value}}`` baked in as the container
    parameters' start values (every other parameter keeps its FMU's start value).
    ``fmi_version``: ``"2"`` (FMI 2.0 container of the FMI 2.0 FMUs) or ``"3"`` (FMI 3.0
    container, ``binaries/x86_64-linux``, of the FMI 3.0 FMUs of ``iwip-fmu build --fmi-version 3``;
    the container's value reference 0 is the independent variable ``time``).
    """
    if fmi_version not in ("2", "3"):
        raise ValueError(f"fmi_version must be '2' or '3', not {fmi_version!r}")
    from fmpy import read_model_description
    from fmpy.container_fmu import Configuration
    from fmpy.container_fmu.cli import create_container_fmu
    from fmpy.container_fmu.config import Component, Connection
    from fmpy.model_description import (
        CoSimulation,
        DefaultExperiment,
        ModelDescription,
        ModelVariable,
    )

    ssd = read_ssd(SSD_PATH)
    start_values = start_values or {}
    comps: dict[str, Component] = {}
    mvars: dict[str, dict[str, Any]] = {}
    for name, c in ssd.components.items():
        path = Path(fmu_dir) / Path(c.source).name
        md = read_model_description(str(path))
        if str(md.fmiMajorVersion) != fmi_version:
            raise ValueError(
                f"{path}: an FMI {fmi_version} closed loop needs FMI {fmi_version} FMUs, "
                f"this one is FMI {md.fmiVersion}"
            )
        comps[name] = Component(name=name, filename=path, modelDescription=md)
        mvars[name] = {v.name: v for v in md.modelVariables}

    variables: list[ModelVariable] = []
    mappings: dict[ModelVariable, list] = {}
    if (
        fmi_version == "3"
    ):  # FMI 3.0 requires the independent variable; its binary reserves vr 0 for it
        variables.append(
            ModelVariable(
                name="time",
                type="Float64",
                causality="independent",
                variability="continuous",
                description="Simulation time",
            )
        )

    def add(
        name: str, causality: str, variability: str, comp: str, var: str, start=None, initial=None
    ):
        src = mvars[comp][var]
        v = ModelVariable(
            name=name,
            type=src.type,
            causality=causality,
            variability=variability,
            initial=initial,
            description=src.description,
            unit=src.unit,
        )
        v.valueReference = len(variables)  # create_container_fmu renumbers them 0..n-1 anyway
        if start is not None:
            v.start = start
        variables.append(v)
        mappings[v] = [(comps[comp], src)]

    for name, (comp, var) in INPUTS.items():
        add(name, "input", "continuous", comp, var, start=mvars[comp][var].start or "0.0")
    for name, (comp, var) in OUTPUTS.items():
        add(name, "output", "continuous", comp, var)
    for comp in ssd.components:
        for var, src in mvars[comp].items():
            if src.causality != "parameter":
                continue
            value = start_values.get(comp, {}).get(var)
            start = _fmt_start(value) if value is not None else src.start
            add(f"{comp}.{var}", "parameter", src.variability or "fixed", comp, var, start=start)

    connections = [
        Connection(
            startElement=comps[c.start_element],
            startConnectors=[mvars[c.start_element][c.start_connector]],
            endElement=comps[c.end_element],
            endConnectors=[mvars[c.end_element][c.end_connector]],
        )
        for c in ssd.connections
    ]
    md = ModelDescription(
        fmiVersion=f"{fmi_version}.0",
        modelName="IWIPClosedLoop",
        instantiationToken="{" + str(uuid.uuid4()) + "}",
        description="IWIP plant, STW controller and disturbance observer in one container FMU",
        generationTool="iwip-fmu (fmpy.container_fmu)",
    )
    md.coSimulation = CoSimulation(modelIdentifier="container_fmu")
    md.coSimulation.fixedInternalStepSize = step
    md.defaultExperiment = DefaultExperiment(startTime="0", stopTime="30", stepSize=repr(step))
    md.modelVariables = variables
    units = {}  # the components' UnitDefinitions (their variables' unit attributes refer to them)
    for c in comps.values():
        for u in c.modelDescription.unitDefinitions:
            units.setdefault(u.name, u)
    md.unitDefinitions = [units[n] for n in sorted(units)]
    from fmpy.model_description import Unknown

    md.outputs = [
        Unknown(index=i + 1, variable=v) for i, v in enumerate(variables) if v.causality == "output"
    ]
    md.initialUnknowns = [
        Unknown(index=i + 1, variable=v) for i, v in enumerate(variables) if v.causality == "output"
    ]
    config = Configuration(
        parallelDoStep=parallel,
        modelDescription=md,
        components=list(comps.values()),
        connections=connections,
        variableMappings=mappings,
    )
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="iwip_container_") as tmp:
        unzipdir = Path(tmp) / "fmu"
        unzipdir.mkdir()
        create_container_fmu(config, unzipdir, Path(tmp) / "as_created.fmu")
        # fmpy 0.3.32 writes the connections' types as FMI 2 names ("Real"), which its own
        # container binary rejects ("unknown variant `Real`, expected one of `Float64`, ...")
        cfg_path = unzipdir / "resources" / "container.json"
        cfg = json.loads(cfg_path.read_text())
        for c in cfg["connections"]:
            c["variableType"] = _TYPES.get(c["variableType"], c["variableType"])
        cfg_path.write_text(json.dumps(cfg, indent=4))
        # its binary maps value reference r to variables[r - 1] (r = 0 is reserved, as FMI 3's
        # time), while create_container_fmu numbers them from 0: shift the modelDescription's
        # (FMI 3.0: ``time`` is variables[0], so the numbering is already right)
        md_path = unzipdir / "modelDescription.xml"
        if fmi_version == "2":
            md_path.write_text(
                re.sub(
                    r'valueReference="(\d+)"',
                    lambda m: f'valueReference="{int(m[1]) + 1}"',
                    md_path.read_text(),
                )
            )
        # and its archive step zips the folder it writes into (a stray Container.zip entry)
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
            for f in sorted(unzipdir.rglob("*")):
                if f.is_file() and f.name != "Container.zip":
                    zf.write(f, f.relative_to(unzipdir).as_posix())
    return out


_TYPES = {"Real": "Float64", "Integer": "Int32"}


def closed_loop_start_values(
    scenario: str | None, fmu_dir: str | Path
) -> tuple[dict[str, dict[str, Any]], float]:
    """``(start_values, step)`` for :func:`build_closed_loop`.

    With a scenario (name or path): the fmpy master's start values of its Jacobi run
    (scenario tables, ``h`` = its step, observer ``tau_lag = 1``) and its step. Without:
    only the Jacobi coupling value (observer ``tau_lag = 1``; every ``h`` keeps its 1 ms
    default) and 1 ms.
    """
    if not scenario:
        return {"observer": {"tau_lag": 1}}, 1e-3
    from dataclasses import replace

    sc = replace(load_scenario(scenario), scheme="jacobi")
    return scenario_start_values(sc, Path(fmu_dir)), sc.step


def compare_closed_loop(
    fmu_dir: str | Path,
    out: str | Path,
    scenario: str = "paper_dostw",
    fmu: str | Path | None = None,
    fmi_version: str = "2",
) -> dict[str, float]:
    """The scenario (Jacobi) in the fmpy master and as one container FMU in ``fmpy.simulate_fmu``.

    The container (``fmu``, else built into ``out`` from ``fmu_dir``) gets the master's
    start values (scenario + Jacobi ``tau_lag``) as its parameters' start values and the
    pushes as its ``d1`` input. Returns the max ``|container - master|`` per compared signal.
    ``fmi_version``: of the container built (``fmu_dir`` then holds FMUs of that version,
    which the master runs as well).
    """
    from dataclasses import replace

    import numpy as np
    from fmpy import simulate_fmu

    out = Path(out)
    sc = replace(load_scenario(scenario), scheme="jacobi")
    ref = run_scenario(sc, out_dir=out / "fmpy", fmu_dir=fmu_dir).results
    if fmu is None:
        fmu = build_closed_loop(
            fmu_dir,
            out / CLOSED_LOOP_NAME,
            sc.step,
            scenario_start_values(sc, Path(fmu_dir)),
            fmi_version=fmi_version,
        )
    n, h = sc.n_steps, sc.step
    d1 = np.zeros(n + 1)
    for a in scenario_actions(sc):
        if a.target == "plant.d1":
            d1[a.k :] = a.value
    sig = np.zeros(n + 1, dtype=[("time", np.float64), ("d1", np.float64), ("d2", np.float64)])
    sig["time"] = np.arange(n + 1) * h
    sig["d1"] = d1
    names = {s: s.split(".", 1)[1] for s in SIGNALS}
    r = simulate_fmu(
        str(fmu),
        start_time=0.0,
        stop_time=n * h,
        step_size=h,
        output_interval=h,
        input=sig,
        output=list(names.values()),
        validate=False,
    )
    return {s: float(np.max(np.abs(np.asarray(r[v]) - ref[s]))) for s, v in names.items()}
