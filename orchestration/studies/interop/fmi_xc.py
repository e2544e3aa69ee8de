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

How the files are made: the FMUs are run in closed loop by the fmpy master (Jacobi) on a
short scenario with every FMU at its default start values plus one push on ``plant.d1``
(:data:`XC_SCENARIO`); each FMU's inputs in that run, sampled at the communication
points, become its ``_in.csv``; its ``_ref.csv`` is what ``fmpy.simulate_fmu`` computes
for that FMU alone from that ``_in.csv`` at its default start values, i.e. exactly what an
importer is asked to reproduce. A CS FMU reads its inputs at each communication point, so
the linear interpolation of the ``_in.csv`` is only ever evaluated at its own samples.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path
from xml.etree import ElementTree

import numpy as np

#: the closed loop whose signals drive the FMUs: FMU defaults, one push, 5 s at 1 ms
XC_SCENARIO = {
    "description": "FMI Cross-Check inputs: every FMU at its default start values, a 0.5 N.m push on plant.d1 at 1 s",
    "simulation": {"stop_time": 5.0, "step": 1e-3, "scheme": "jacobi"},
    "pulse": [{"target": "plant.d1", "start": 1.0, "duration": 0.05, "magnitude": 0.5}],
}
REL_TOL = 1e-4
MAX_BYTES = 1_000_000
TOOL_NAME = "iwip-fmu"


def _model_io(fmu: Path) -> tuple[str, list[str], list[str]]:
    import zipfile

    with zipfile.ZipFile(fmu) as zf:
        root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    svs = root.find("ModelVariables")
    ins = [sv.get("name") for sv in svs if sv.get("causality") == "input"]
    outs = [sv.get("name") for sv in svs if sv.get("causality") == "output"]
    return root.get("modelName"), ins, outs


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
        raise ValueError(f"{path.name}: {len(text)} bytes, the cross-check rules allow at most 1 MB")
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


def reference_signals(fmu_dir: Path, out: Path):
    """Run :data:`XC_SCENARIO` in the fmpy master; returns (scenario, results, input sources)."""
    from iwip_fmu.orchestration.master import get_master, run_scenario
    from iwip_fmu.orchestration.scenario import Scenario

    sc = Scenario.from_dict(XC_SCENARIO, source="fmi-cross-check")
    res = run_scenario(sc, out_dir=out, fmu_dir=fmu_dir)
    m = get_master(None, fmu_dir)
    return sc, res.results, dict(m.sources)


def simulate_alone(fmu: Path, inputs: dict[str, np.ndarray] | None, stop: float, h: float, outputs: list[str]):
    """``fmpy.simulate_fmu`` of one FMU from its inputs (default start values): ``{name: values}``."""
    from fmpy import simulate_fmu

    sig = None
    if inputs:
        names = list(inputs)
        dtype = [("time", np.float64)] + [(n, np.float64) for n in names if n != "time"]
        sig = np.zeros(len(inputs["time"]), dtype=dtype)
        for n in inputs:
            sig[n] = inputs[n]
    r = simulate_fmu(str(fmu), start_time=0.0, stop_time=stop, step_size=h, output_interval=h,
                     input=sig, output=outputs, validate=False)
    return {n: np.asarray(r[n], float) for n in r.dtype.names}


def write_cross_check_files(dest: str | os.PathLike, fmu_dir: str | os.PathLike | None = None,
                            scenario: str | None = None) -> list[Path]:
    """Write the cross-check folders of the three FMUs under ``dest``; returns the files written.

    ``scenario`` is accepted for the CLI's sake and ignored: the cross-check inputs come
    from :data:`XC_SCENARIO` (FMU defaults), since ``_ref.opt`` cannot carry start values.
    """
    from iwip_fmu import __version__

    from .crosscheck import _stage_fmus
    from iwip_fmu.build.loader import make_all_native_loadable

    dest = Path(dest).resolve()
    work = dest / "_work"
    fmus = work / "fmus"
    fmus.mkdir(parents=True, exist_ok=True)
    _stage_fmus(Path(fmu_dir) if fmu_dir else None, fmus)
    make_all_native_loadable(sorted(fmus.glob("*.fmu")))
    sc, res, sources = reference_signals(fmus, work / "loop")
    n, h = sc.n_steps, sc.step
    t = np.arange(n + 1) * h
    written: list[Path] = []
    for fmu in sorted(fmus.glob("*.fmu")):
        model, ins, outs = _model_io(fmu)
        comp = next(c for c in ("plant", "controller", "observer") if _component_model(c, fmus) == model)
        folder = dest / "fmus" / "2.0" / "cs" / "linux64" / TOOL_NAME / __version__ / model
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(fmu, folder / f"{model}.fmu")
        written.append(folder / f"{model}.fmu")
        inputs = None
        if ins:
            inputs = {"time": t}
            for i in ins:
                src = sources.get(f"{comp}.{i}", f"{comp}.{i}")
                inputs[i] = np.asarray(res[src], float) if src in res else np.zeros(n + 1)
            written.append(write_xc_csv(folder / f"{model}_in.csv", inputs))
        ref = simulate_alone(fmu, inputs, n * h, h, outs[:10])
        written.append(write_xc_csv(folder / f"{model}_ref.csv", {"time": ref["time"], **{o: ref[o] for o in outs[:10]}}))
        opt = folder / f"{model}_ref.opt"
        opt.write_text(f"StartTime, 0.0\nStopTime, {n * h!r}\nStepSize, {h!r}\nRelTol, {REL_TOL!r}\n"
                       f"OutputIntervalLength, {h!r}\n")
        written.append(opt)
        readme = folder / "ReadMe.md"
        readme.write_text(
            f"# {model}\n\nFMI 2.0 co-simulation FMU exported by {TOOL_NAME} {__version__} (pythonfmu 0.7.0) for linux64.\n\n"
            "The binary embeds CPython: the importing machine needs the Python the FMU was built with "
            "(same minor version, shared libpython) with numpy; see docs/interop.md.\n\n"
            f"`{model}_in.csv`: the FMU's inputs in a closed-loop run of the three IWIP FMUs (fmpy master, Jacobi, "
            "all FMUs at default start values, a 0.5 N.m push on the pendulum at 1 s).\n"
            f"`{model}_ref.csv`: `fmpy.simulate_fmu` of this FMU alone, default start values, fixed step "
            f"{h!r} s, inputs from `{model}_in.csv` (read at each communication point).\n")
        written.append(readme)
    shutil.rmtree(work, ignore_errors=True)
    return written


def _component_model(comp: str, fmus: Path) -> str:
    from iwip_fmu.orchestration.ssp import SSD_PATH, read_ssd

    src = read_ssd(SSD_PATH).components[comp].source
    return _model_io(fmus / Path(src).name)[0]


def check_cross_check_folder(folder: Path) -> dict[str, float]:
    """Re-run a cross-check folder as an importer would; max |result - ref| per output."""
    opt = dict(line.split(",", 1) for line in (folder / f"{folder.name}_ref.opt").read_text().splitlines() if "," in line)
    stop, h = float(opt["StopTime"]), float(opt["StepSize"])
    fmu = folder / f"{folder.name}.fmu"
    ref = read_xc_csv(folder / f"{folder.name}_ref.csv")
    in_path = folder / f"{folder.name}_in.csv"
    inputs = read_xc_csv(in_path) if in_path.exists() else None
    outs = [c for c in ref if c != "time"]
    got = simulate_alone(fmu, inputs, stop, h, outs)
    return {o: float(np.max(np.abs(got[o] - ref[o]))) for o in outs}
