"""A fourth third-party host: fmu-manipulation-toolbox's ``fmucontainer`` (native C container FMU), run by fmpy.

:func:`build_toolbox_container` gives the project's SSP (``IWIP.ssp`` as packed by
:func:`iwip_fmu.orchestration.ssp.pack_ssp`: ``SystemStructure.ssd`` + ``resources/*.fmu``) to
the toolbox's own SSP reader (``fmu_manipulation_toolbox.assembly.Assembly``, what
``fmucontainer -container IWIP.ssp:<step>`` runs) and then adds, through the same assembly
API that its JSON ``"start"``/``"input"``/``"output"`` keywords feed:

- the scenario's **start values** (its SSP reader handles only ``System``, ``Component`` and
  ``Connection``: ``ssd:ParameterBindings`` are ignored, so they are passed as container
  start values, ``add_start_value(fmu, port, value)``);
- the plant's unconnected disturbance inputs as container inputs ``d1``, ``d2`` (the SSP
  reader exposes no unconnected input), which carry the pushes;
- the compared signals as container outputs ``<component>_<variable>``.

The container is the toolbox's fixed-step master (``resources/linux64/container.so``; default
*parallel* = Jacobi scheduling: every embedded FMU steps on the values at ``t_k``) around the
three unchanged FMUs. :func:`run_toolbox_container` runs it with ``fmpy.simulate_fmu`` at the
container's step, pushes as its ``d1`` input.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from iwip_fmu.orchestration.ssp import SSD_PATH, read_ssd

from .tools import SetAction, ToolMissing

#: container input -> the plant input it drives (unconnected in the SSD)
CONTAINER_INPUTS = {"d1": ("plant", "d1"), "d2": ("plant", "d2")}


def toolbox_version() -> str:
    """Installed fmu-manipulation-toolbox version (raises :exc:`~iwip_fmu.orchestration.studies.interop.tools.ToolMissing` if none)."""
    try:
        from importlib.metadata import version

        import fmu_manipulation_toolbox  # noqa: F401
    except ImportError as e:
        raise ToolMissing(
            "fmu-manipulation-toolbox is not installed (pip install fmu-manipulation-toolbox)"
        ) from e
    return version("fmu_manipulation_toolbox")


def _start_text(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(float(v)) if isinstance(v, float) else str(v)


def output_name(signal: str) -> str:
    """Container output name of ``"component.variable"`` (dots are not allowed in its port names)."""
    return signal.replace(".", "_")


def build_toolbox_container(
    ssp: str | os.PathLike,
    out: str | os.PathLike,
    step: float,
    start_values: dict[str, dict[str, Any]],
    signals: list[str],
) -> Path:
    """Build ``out`` (an FMI 2.0 CS container FMU) from the SSP archive ``ssp`` with fmucontainer.

    ``start_values``: ``{component: {variable: value}}``; ``signals``: ``"component.variable"``
    outputs to expose. The build works in a copy of ``ssp`` beside ``out`` (the toolbox
    writes its extraction folder and the FMU next to the description).
    """
    toolbox_version()
    from fmu_manipulation_toolbox.assembly import Assembly

    out = Path(out).resolve()
    work = out.parent / (out.stem + ".build")
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    shutil.copyfile(ssp, work / "IWIP.ssp")
    assembly = Assembly("IWIP.ssp", default_step_size=step, fmu_directory=work)
    root = assembly.root
    # the toolbox names an embedded FMU by its path in the extraction folder ("IWIP.dir/IWIPPlant.fmu")
    by_file = {Path(n).name: n for n in root.fmu_names_list}
    comps = {
        name: by_file[Path(c.source).name] for name, c in read_ssd(SSD_PATH).components.items()
    }
    for comp, values in start_values.items():
        for var, v in values.items():
            root.add_start_value(comps[comp], var, _start_text(v))
    for name, (comp, var) in CONTAINER_INPUTS.items():
        root.add_input(name, comps[comp], var)
    for s in signals:
        comp, var = s.split(".", 1)
        root.add_output(comps[comp], var, output_name(s))
    assembly.make_fmu()
    built = work / "IWIP.fmu"
    shutil.copyfile(built, out)
    return out


#: The child process that runs the container: a native container that loads the Python FMUs
#: through their loader does not share a process safely with FMUs the host already loaded
#: (a segfault in fmi2Instantiate was seen in the full test run), so it gets its own.
_CHILD = r"""
import sys
import numpy as np
from fmpy import simulate_fmu
fmu, stop, h, inputs, outputs, result = sys.argv[1:7]
sig = np.load(inputs)
r = simulate_fmu(fmu, start_time=0.0, stop_time=float(stop), step_size=float(h), output_interval=float(h),
                 input=sig, output=outputs.split(","), validate=False)
np.save(result, r)
"""


def run_toolbox_container(
    fmu: str | os.PathLike,
    n_steps: int,
    h: float,
    actions: list[SetAction],
    signals: list[str],
    timeout: float = 900.0,
) -> dict[str, np.ndarray]:
    """``fmpy.simulate_fmu`` of the container in a child process, fixed step ``h``;
    ``{"component.variable": values}`` for ``k = 0..n``.

    The pushes (set-actions on ``plant.d1``/``plant.d2``) become the container's ``d1``/``d2``
    input, held from step ``k`` on (fmpy applies an input at each communication point).
    Raises ``RuntimeError`` naming the exit status if the child fails.
    """
    sig = np.zeros(
        n_steps + 1, dtype=[("time", np.float64)] + [(n, np.float64) for n in CONTAINER_INPUTS]
    )
    sig["time"] = np.arange(n_steps + 1) * h
    for a in sorted(actions, key=lambda a: a.k):
        name = next((n for n, (c, v) in CONTAINER_INPUTS.items() if f"{c}.{v}" == a.target), None)
        if name is None:
            raise ValueError(f"the container has no input for {a.target}")
        sig[name][a.k :] = a.value
    with tempfile.TemporaryDirectory(prefix="iwip_fmucontainer_") as tmp:
        inputs, result = Path(tmp) / "inputs.npy", Path(tmp) / "result.npy"
        np.save(inputs, sig)
        r = subprocess.run(
            [
                sys.executable,
                "-c",
                _CHILD,
                str(fmu),
                repr(n_steps * h),
                repr(h),
                str(inputs),
                ",".join(output_name(s) for s in signals),
                str(result),
            ],
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        if r.returncode != 0 or not result.is_file():
            tail = (r.stderr or r.stdout).strip().splitlines()[-3:]
            raise RuntimeError(
                f"fmpy run of the fmucontainer FMU failed (exit status {r.returncode}): {' | '.join(tail)}"
            )
        out = np.load(result)
    return {s: np.asarray(out[output_name(s)], float) for s in signals}
