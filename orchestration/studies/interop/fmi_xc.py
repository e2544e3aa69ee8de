"""FMI Cross-Check files for each FMU: ``<Model>_ref.csv``, ``<Model>_ref.opt``, ``<Model>_in.csv``.

Layout and formats follow the FMI Cross-Check rules (modelica/fmi-cross-check,
FMI-CROSS-CHECK-RULES.md, v4.1, section 9.1.4 and appendix B)::

    DIR/fmus/2.0/cs/linux64/iwip-fmu/<version>/<Model>/
        <Model>.fmu        the FMU the reference was computed with (native-loadable)
        <Model>_in.csv     the FMU's inputs (every input of its modelDescription)
        <Model>_ref.csv    the reference solution: time + the FMU's outputs (<= 10)
        <Model>_ref.opt    StartTime, StopTime, StepSize, RelTol (+ OutputIntervalLength)
        ReadMe.md          how the files were made

CSV rules: comma separator, quoted variable names in the first line, ``time`` first and
increasing, numbers as C floating-point literals, at most 1 MB.

How the files are made (:func:`core_references`, NOT from the FMUs): the reference core
(:func:`iwip_fmu.reference.simulate`) runs the closed loop (Jacobi, every component at the
FMU defaults of :mod:`iwip_fmu.model.variables`, one 0.5 N.m push on ``plant.d1`` at
0.1 s, :data:`XC_STOP` s at 1 ms); each FMU's inputs in that run, sampled at the
communication points, become its ``_in.csv``; its ``_ref.csv`` is the core component
(``Plant``, ``STWController``, ``DisturbanceObserver`` of :mod:`iwip_fmu.model`) alone, fed
those inputs with the sampling an FMI importer gives a CS FMU (``fmpy.simulate_fmu``): the
inputs at ``t_k`` set before ``fmi2DoStep(t_k, h)``, the outputs read after it (row 0:
after initialisation). A CS FMU reads its inputs at each communication point, so the linear
interpolation of the ``_in.csv`` is only evaluated at its own samples.

``tests/data/xc/`` ships these files (``scripts/make_xc_reference.py`` writes them); the
test runs every FMU with fmpy from them (:func:`check_against_reference`).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from iwip_fmu import __version__
from iwip_fmu.export.loader import make_all_native_loadable
from iwip_fmu.host.libraries import keep_loaded, shared_unzip_dir
from iwip_fmu.model.controller import READINGS, ControllerConfig, STWController, STWGains
from iwip_fmu.model.events import Pulse
from iwip_fmu.model.observer import DisturbanceObserver, ObserverConfig
from iwip_fmu.model.params import IWIPParams
from iwip_fmu.model.plant import Plant, PlantConfig
from iwip_fmu.model.variables import MODEL_NAMES, PLANT_OPTIONS, SPECS, X0_NAMES
from iwip_fmu.reference import LoopConfig, simulate

from .crosscheck import stage_fmus

#: the closed loop whose signals drive the FMUs: 0.4 s at 1 ms (401 rows), one push
XC_STOP = 0.4
XC_STEP = 1e-3
XC_PUSH = {"target": "plant.d1", "start": 0.1, "duration": 0.05, "magnitude": 0.5}
#: the FMUs with a reference (HardwareGateway needs a bench: none)
XC_MODELS = ("IWIPPlant", "STWController", "DisturbanceObserver")
REL_TOL = 1e-4
MAX_BYTES = 1_000_000
TOOL_NAME = "iwip-fmu"


def _fmt(x: float) -> str:
    r = repr(float(x))
    return r if r not in ("nan", "inf", "-inf") else {"nan": "NaN", "inf": "Inf", "-inf": "-Inf"}[r]


def write_xc_csv(path: Path, columns: dict[str, np.ndarray]) -> Path:
    """Write a CSV by the cross-check rules (first column ``time``); raises if over 1 MB."""
    names = list(columns)
    if names[0] != "time":
        raise ValueError("the first column must be time")
    n = len(columns["time"])
    lines = [",".join(f'"{c}"' for c in names)]
    cols = [np.asarray(columns[c], float) for c in names]
    for i in range(n):
        lines.append(",".join(_fmt(c[i]) for c in cols))
    text = "\n".join(lines) + "\n"
    if len(text.encode()) > MAX_BYTES:
        raise ValueError(
            f"{path.name}: {len(text)} bytes, the cross-check rules allow at most 1 MB"
        )
    path.write_text(text)
    return path


def read_xc_csv(path: Path) -> dict[str, np.ndarray]:
    """Read a cross-check CSV back into ``{name: values}``."""
    import csv

    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    names = rows[0]
    data = np.array([[float(x) for x in r] for r in rows[1:]], float)
    return {n: data[:, i] for i, n in enumerate(names)}


def _defaults(model: str) -> dict:

    return {v.name: v.start for v in SPECS[model].variables if v.causality == "parameter"}


def core_configs():
    """``(PlantConfig, x0, ControllerConfig, ObserverConfig)`` at the FMUs' default start values."""

    pl, ct, ob = (
        _defaults("IWIPPlant"),
        _defaults("STWController"),
        _defaults("DisturbanceObserver"),
    )
    plant = PlantConfig(
        params=IWIPParams(**{n: pl[n] for n in MODEL_NAMES}), **{n: pl[n] for n in PLANT_OPTIONS}
    )
    x0 = tuple(float(pl[n]) for n in X0_NAMES)
    ctrl = ControllerConfig(
        STWGains(ct["k1"], ct["k2"], ct["alpha1"], READINGS[ct["reading"]]),
        IWIPParams(**{n: ct[n] for n in MODEL_NAMES}),
        bool(ct["use_observer"]),
        ct["tau_max"],
    )
    obs = ObserverConfig(ob["phi"], IWIPParams(**{n: ob[n] for n in MODEL_NAMES}), ob["tau_lag"])
    return plant, x0, ctrl, obs


def core_loop() -> dict[str, np.ndarray]:
    """The closed loop of the reference core that drives the FMUs (see the module docstring)."""

    plant, x0, ctrl, obs = core_configs()
    cfg = LoopConfig(
        plant=plant,
        controller=ctrl,
        observer=obs,
        x0=x0,
        stop_time=XC_STOP,
        step=XC_STEP,
        scheme="jacobi",
        pulses=(Pulse(**XC_PUSH),),
    )
    return simulate(cfg)


def core_references() -> dict[str, tuple[dict[str, np.ndarray], dict[str, np.ndarray]]]:
    """``{model: (inputs, outputs)}``: each FMU's inputs and the core component alone on them.

    Both dicts start with ``"time"``; ``inputs`` in the modelDescription's input order,
    ``outputs`` in its output order (:mod:`iwip_fmu.model.variables`). The closed loop's
    columns have the FMU inputs' names (``tau``, ``d1``, ``theta1``, ``d1_hat``, ...).
    """

    plant_cfg, x0, ctrl_cfg, obs_cfg = core_configs()
    loop = core_loop()
    n, h = len(loop["time"]) - 1, XC_STEP
    t = np.arange(n + 1) * h
    # an input the loop has no column for (the controller's tau_m, read only with anti_windup) stays at its start
    ins = {
        m: {
            "time": t,
            **{
                v.name: loop[v.name] if v.name in loop else np.full(n + 1, float(v.start))
                for v in SPECS[m].variables
                if v.causality == "input"
            },
        }
        for m in XC_MODELS
    }

    rows: dict[str, list[tuple[float, ...]]] = {}
    p = Plant(plant_cfg, x0)
    u = ins["IWIPPlant"]
    motor = "tau_m" in SPECS["IWIPPlant"].names(
        "output"
    )  # measurement, then the actuator's (tau_m, i_m)
    r = [tuple(p.measurement()) + (tuple(p.motor_output()) if motor else ())]
    for k in range(n):
        y = tuple(p.step(u["tau"][k], u["d1"][k], u["d2"][k], h))
        r.append(y + (tuple(p.motor_output()) if motor else ()))
    rows["IWIPPlant"] = r
    c = STWController(ctrl_cfg)
    u = ins["STWController"]
    r = []
    for k in [0] + list(
        range(n)
    ):  # the first sample at fmi2ExitInitializationMode, then one per fmi2DoStep(t_k)
        tau = c.step(
            u["theta1"][k], u["dtheta1"][k], u["dtheta2"][k], u["d1_hat"][k], u["d2_hat"][k], h
        )
        r.append((tau, c.sigma, c.theta1d))
    rows["STWController"] = r
    o = DisturbanceObserver(obs_cfg)
    u = ins["DisturbanceObserver"]
    o.reset(u["dtheta1"][0], u["dtheta2"][0])
    rows["DisturbanceObserver"] = [(0.0, 0.0)] + [
        o.step(u["theta1"][k], u["dtheta1"][k], u["dtheta2"][k], u["tau"][k], h) for k in range(n)
    ]
    out = {}
    for m in XC_MODELS:
        arr = np.array(rows[m], float)
        out[m] = (
            ins[m],
            {"time": t, **{nm: arr[:, j] for j, nm in enumerate(SPECS[m].names("output"))}},
        )
    return out


def ref_opt_text(stop: float = XC_STOP, h: float = XC_STEP) -> str:
    """The ``_ref.opt`` of the references (cross-check rules appendix B)."""
    return (
        f"StartTime, 0.0\nStopTime, {stop!r}\nStepSize, {h!r}\nRelTol, {REL_TOL!r}\n"
        f"OutputIntervalLength, {h!r}\n"
    )


def write_reference_files(dest: str | os.PathLike) -> list[Path]:
    """``dest/<Model>/<Model>_in.csv, _ref.csv, _ref.opt`` for :data:`XC_MODELS`, from the core."""
    written = []
    for model, (inputs, outputs) in core_references().items():
        folder = Path(dest) / model
        folder.mkdir(parents=True, exist_ok=True)
        written.append(write_xc_csv(folder / f"{model}_in.csv", inputs))
        written.append(write_xc_csv(folder / f"{model}_ref.csv", outputs))
        opt = folder / f"{model}_ref.opt"
        opt.write_text(ref_opt_text())
        written.append(opt)
    return written


def simulate_alone(
    fmu: Path, inputs: dict[str, np.ndarray] | None, stop: float, h: float, outputs: list[str]
):
    """``fmpy.simulate_fmu`` of one FMU from its inputs (default start values): ``{name: values}``.

    The FMU is extracted once per process and its library kept loaded
    (:mod:`iwip_fmu.host.libraries`): ``simulate_fmu`` on the ``.fmu`` itself would unload each
    pythonfmu library after its run, and three such unloads corrupt the heap at exit.
    """
    from fmpy import platform, read_model_description, sharedLibraryExtension, simulate_fmu

    sig = None
    if inputs:
        names = list(inputs)
        dtype = [("time", np.float64)] + [(n, np.float64) for n in names if n != "time"]
        sig = np.zeros(len(inputs["time"]), dtype=dtype)
        for n in inputs:
            sig[n] = inputs[n]
    unzip = shared_unzip_dir(fmu)
    ident = read_model_description(str(fmu)).coSimulation.modelIdentifier
    keep_loaded(os.path.join(unzip, "binaries", platform, ident + sharedLibraryExtension))
    r = simulate_fmu(
        unzip,
        start_time=0.0,
        stop_time=stop,
        step_size=h,
        output_interval=h,
        input=sig,
        output=outputs,
        validate=False,
    )
    return {n: np.asarray(r[n], float) for n in r.dtype.names}


def write_cross_check_files(
    dest: str | os.PathLike, fmu_dir: str | os.PathLike | None = None
) -> list[Path]:
    """Write the cross-check folders of :data:`XC_MODELS` under ``dest``; returns the files written.

    Each folder gets the FMU (native-loadable), the core's reference files
    (:func:`write_reference_files`) and a ReadMe; the inputs are at every FMU's defaults,
    since ``_ref.opt`` cannot carry start values.
    """

    dest = Path(dest).resolve()
    work = dest / "_work"
    fmus = work / "fmus"
    fmus.mkdir(parents=True, exist_ok=True)
    stage_fmus(Path(fmu_dir) if fmu_dir else None, fmus)
    make_all_native_loadable(sorted(fmus.glob("*.fmu")))
    root = dest / "fmus" / "2.0" / "cs" / "linux64" / TOOL_NAME / __version__
    written: list[Path] = write_reference_files(root)
    for model in XC_MODELS:
        folder = root / model
        shutil.copyfile(fmus / f"{model}.fmu", folder / f"{model}.fmu")
        written.append(folder / f"{model}.fmu")
        readme = folder / "ReadMe.md"
        readme.write_text(
            f"# {model}\n\nFMI 2.0 co-simulation FMU exported by {TOOL_NAME} {__version__} (pythonfmu 0.7.0) for linux64.\n\n"
            "The binary embeds CPython: the importing machine needs the Python the FMU was built with "
            "(same minor version, shared libpython) with numpy; see docs/interop.md.\n\n"
            f"`{model}_in.csv`: the FMU's inputs in a closed-loop run of the reference core (Jacobi, "
            "all components at the FMU defaults, a 0.5 N.m push on the pendulum at 0.1 s).\n"
            f"`{model}_ref.csv`: the reference core's {model} component alone on those inputs, default start values, "
            f"fixed step {XC_STEP!r} s (inputs read at each communication point); not the FMU's own output.\n"
        )
        written.append(readme)
    shutil.rmtree(work, ignore_errors=True)
    return written


def check_against_reference(fmu: str | os.PathLike, ref_dir: str | os.PathLike) -> dict[str, float]:
    """Run ``fmu`` with fmpy from ``ref_dir/<Model>_in.csv`` and ``_ref.opt``; max ``|result - ref|`` per output.

    Also the key ``"fmpy.validate_result"``: fmpy's cross-check judgement
    (``fmpy.util.validate_result``, the largest fraction of samples outside its tube; 0 = pass).
    """
    from fmpy.util import validate_result

    ref_dir = Path(ref_dir)
    model = ref_dir.name
    opt = dict(
        line.split(",", 1)
        for line in (ref_dir / f"{model}_ref.opt").read_text().splitlines()
        if "," in line
    )
    stop, h = float(opt["StopTime"]), float(opt["StepSize"])
    ref = read_xc_csv(ref_dir / f"{model}_ref.csv")
    in_path = ref_dir / f"{model}_in.csv"
    inputs = read_xc_csv(in_path) if in_path.exists() else None
    outs = [c for c in ref if c != "time"]
    got = simulate_alone(Path(fmu), inputs, stop, h, outs)
    diffs = {
        o: float(np.max(np.abs(got[o] - ref[o]))) if len(got[o]) == len(ref[o]) else float("inf")
        for o in outs
    }
    as_struct = [
        np.array(
            list(zip(*(d[c] for c in ["time"] + outs))), dtype=[(c, float) for c in ["time"] + outs]
        )
        for d in (got, ref)
    ]
    diffs["fmpy.validate_result"] = float(
        validate_result(as_struct[0], as_struct[1], stop_time=stop)
    )
    return diffs
