"""The LQR baseline: a linear state-feedback controller FMU written in plain C (issue 27).

``LQRController.fmu`` is the project's controller that is not ours in kind: no Python
inside, compiled by this module from ``iwip_fmu/native/lqr/*.c`` against the standard FMI
headers that fmpy ships (``fmpy/c-code``), with its own modelDescription (units, bounds,
ModelStructure) written here from ``VARIABLES``; FMI 2.0 and FMI 3.0 from the same model
(``lqr_model.c``). It is a drop-in for the STWController: the same input names and units
(``theta1``, ``dtheta1``, ``dtheta2``, ``d1_hat``, ``d2_hat``, ``tau_m``) and the output
``tau`` [N.m], so an SSD connects it by name (``orchestration/SystemStructure_lqr.ssd``).

The law (docs/lqr.md)::

    tau_lin = k_theta1 theta1 + k_dtheta1 dtheta1 + k_dtheta2 dtheta2     (= -K x)
    tau     = clamp(tau_lin, -tau_max, tau_max)                           (tau_max = 0: none)

Gains (:func:`lqr_gains`): the continuous-time LQR of the plant (12) linearised at the upright
(:func:`linearised_plant`, state ``x = (theta1, dtheta1, dtheta2)``; ``theta2`` does not enter
the dynamics) with Table I and Bryson's rule (:data:`BRYSON`): ``Q = diag(1/0.05^2, 1/0.5^2,
1/50^2)`` (0.05 rad the paper's initial tilt, 0.5 rad/s, 50 rad/s of wheel rate),
``R = 1/0.5^2`` (0.5 N.m, the push's magnitude), ``K = R^-1 B^T P`` with ``P`` from
``scipy.linalg.solve_continuous_are``. :data:`DEFAULT_GAINS` (the C defaults) are those gains
rounded to 6 significant digits. The controller is sampled (1 ms); :func:`discrete_spectral_radius`
checks the sampled loop (zero-order hold) stays stable at the communication steps used.

``d1_hat``, ``d2_hat`` and ``tau_m`` are accepted for the drop-in and unused by the law: the
baseline is a plain LQR (no disturbance compensation, no anti-windup).
"""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, indent, tostring

import numpy as np

from ..errors import IwipError
from ..model.params import DEFAULT, IWIPParams

MODEL_NAME = "LQRController"
#: guid (FMI 2.0) / instantiationToken (FMI 3.0); the C sources check it at instantiation
TOKEN = "{5b0f7a52-27c4-4b1e-9a2f-1c9e0d27a0b1}"
#: the C sources (package data)
SOURCE_DIR = Path(__file__).resolve().parent.parent / "native" / "lqr"
SOURCES = {"2": ("lqr_model.c", "lqr_fmi2.c"), "3": ("lqr_model.c", "lqr_fmi3.c")}
#: Bryson's rule: the largest acceptable theta1 [rad], dtheta1 [rad/s], dtheta2 [rad/s], tau [N.m]
BRYSON = (0.05, 0.5, 50.0, 0.5)
#: the C defaults: :func:`lqr_gains` () rounded to 6 significant digits [N.m/rad, N.m.s/rad, N.m.s/rad]
DEFAULT_GAINS = (23.4242, 3.14768, 0.01)

UNITS = {
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
}


@dataclass(frozen=True)
class Var:
    """One variable of the LQR FMU (value reference = its index in ``VARIABLES``)."""

    name: str
    causality: str
    unit: str
    start: float | None
    description: str
    min: float | None = None


VARIABLES: tuple[Var, ...] = (
    Var("theta1", "input", "rad", 0.0, "measured pendulum angle"),
    Var("dtheta1", "input", "rad/s", 0.0, "measured pendulum rate"),
    Var("dtheta2", "input", "rad/s", 0.0, "measured wheel rate relative to the body"),
    Var("d1_hat", "input", "N.m", 0.0, "estimated disturbance on the body (unused by the law)"),
    Var("d2_hat", "input", "N.m", 0.0, "estimated disturbance on the wheel (unused by the law)"),
    Var("tau_m", "input", "N.m", 0.0, "delivered motor torque (unused by the law)"),
    Var("tau", "output", "N.m", None, "torque command: tau_lin clamped at tau_max, held"),
    Var("tau_lin", "output", "N.m", None, "the linear law -K x before the tau_max clamp"),
    Var("k_theta1", "parameter", "N.m/rad", DEFAULT_GAINS[0], "gain on theta1 (-K[0])"),
    Var("k_dtheta1", "parameter", "N.m.s/rad", DEFAULT_GAINS[1], "gain on dtheta1 (-K[1])"),
    Var("k_dtheta2", "parameter", "N.m.s/rad", DEFAULT_GAINS[2], "gain on dtheta2 (-K[2])"),
    Var("tau_max", "parameter", "N.m", 0.0, "output torque limit; 0 = none", 0.0),
)
INPUTS = tuple(i for i, v in enumerate(VARIABLES) if v.causality == "input")
OUTPUTS = tuple(i for i, v in enumerate(VARIABLES) if v.causality == "output")
#: the inputs the law reads (theta1, dtheta1, dtheta2): the outputs' dependencies
LAW_INPUTS = (0, 1, 2)


def linearised_plant(p: IWIPParams = DEFAULT):
    """``(A, B)`` of (12) linearised at the upright, ``x = (theta1, dtheta1, dtheta2)``, ``u = tau``.

    From (12) with ``d = 0``: ``I θ̈1 = m0 g sin θ1 − τ`` and ``θ̈2 = τ/i2 − θ̈1``, so with
    ``sin θ1 ≈ θ1``: ``θ̈1 = (m0 g/I) θ1 − τ/I``, ``θ̈2 = −(m0 g/I) θ1 + (1/I + 1/i2) τ``.
    """
    inertia = p.m * p.l**2 + p.M * p.L**2 + p.i1
    a = (p.m * p.l + p.M * p.L) * p.g / inertia
    A = np.array([[0.0, 1.0, 0.0], [a, 0.0, 0.0], [-a, 0.0, 0.0]])
    B = np.array([[0.0], [-1.0 / inertia], [1.0 / inertia + 1.0 / p.i2]])
    return A, B


def lqr_gains(p: IWIPParams = DEFAULT, bryson: tuple[float, ...] = BRYSON) -> tuple[float, ...]:
    """``(k_theta1, k_dtheta1, k_dtheta2) = -K``, ``K = R^-1 B^T P``, ``P`` the stabilising
    solution of the continuous algebraic Riccati equation (``scipy.linalg.solve_continuous_are``)
    with ``Q = diag(1/x_max^2)``, ``R = 1/tau_max^2`` from ``bryson``."""
    from scipy.linalg import solve_continuous_are

    A, B = linearised_plant(p)
    Q = np.diag([1.0 / x**2 for x in bryson[:3]])
    R = np.array([[1.0 / bryson[3] ** 2]])
    P = solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P).ravel()
    return tuple(float(-k) for k in K)


def closed_loop_poles(gains=DEFAULT_GAINS, p: IWIPParams = DEFAULT):
    """Eigenvalues of ``A - B K`` with ``K = -gains`` [1/s]."""
    A, B = linearised_plant(p)
    return np.linalg.eigvals(A + B @ np.array(gains)[None, :])


def discrete_spectral_radius(h: float, gains=DEFAULT_GAINS, p: IWIPParams = DEFAULT) -> float:
    """Spectral radius of the loop sampled at ``h`` with a zero-order hold (< 1: stable)."""
    from scipy.linalg import expm

    A, B = linearised_plant(p)
    E = expm(np.block([[A, B], [np.zeros((1, 4))]]) * h)
    Ad, Bd = E[:3, :3], E[:3, 3:]
    return float(max(abs(np.linalg.eigvals(Ad + Bd @ np.array(gains)[None, :]))))


def _fmt(x: float) -> str:
    return repr(float(x))


def model_description(fmi_version: str = "2") -> bytes:
    """The modelDescription.xml of ``LQRController`` for FMI ``"2"`` or ``"3"``."""
    if fmi_version not in ("2", "3"):
        raise IwipError(f"fmi_version must be '2' or '3', got {fmi_version!r}")
    v3 = fmi_version == "3"
    root = Element(
        "fmiModelDescription",
        fmiVersion="3.0" if v3 else "2.0",
        modelName=MODEL_NAME,
        description="Linear state-feedback (LQR) baseline for the IWIP, plain C (issue 27)",
        generationTool="iwip-fmu (iwip_fmu.export.lqr)",
        variableNamingConvention="flat",
    )
    root.set("instantiationToken" if v3 else "guid", TOKEN)
    if not v3:
        root.set("numberOfEventIndicators", "0")
    cs = SubElement(root, "CoSimulation", modelIdentifier=MODEL_NAME)
    cs.set("needsExecutionTool", "false")
    cs.set("canHandleVariableCommunicationStepSize", "true")
    cs.set("canBeInstantiatedOnlyOncePerProcess", "false")
    if v3:
        for k in ("canGetAndSetFMUState", "canSerializeFMUState", "providesDirectionalDerivatives"):
            cs.set(k, "false")
        cs.set("hasEventMode", "false")
        cs.set("providesIntermediateUpdate", "false")
    else:
        cs.set("canNotUseMemoryManagementFunctions", "true")
        for k in ("canGetAndSetFMUstate", "canSerializeFMUstate", "providesDirectionalDerivative"):
            cs.set(k, "false")
        cs.set("canInterpolateInputs", "false")
        cs.set("maxOutputDerivativeOrder", "0")
    ud = SubElement(root, "UnitDefinitions")
    for name, exps in UNITS.items():
        SubElement(
            SubElement(ud, "Unit", name=name), "BaseUnit", {k: str(e) for k, e in exps.items()}
        )
    lc = SubElement(root, "LogCategories")
    SubElement(lc, "Category", name="logStatusError", description="fmi2Error/fmi3Error messages")
    SubElement(lc, "Category", name="logAll", description="all messages")
    SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="30.0", stepSize="0.001")
    mv = SubElement(root, "ModelVariables")
    for vr, v in enumerate(VARIABLES):
        attrs = {"name": v.name, "valueReference": str(vr), "description": v.description}
        attrs["causality"] = v.causality
        attrs["variability"] = "fixed" if v.causality == "parameter" else "continuous"
        real = {"unit": v.unit}
        if v.causality == "output":
            attrs["initial"] = "calculated"
        else:
            real["start"] = _fmt(v.start)
        if v.min is not None:
            real["min"] = _fmt(v.min)
        if v3:
            SubElement(mv, "Float64", {**attrs, **real})
        else:
            SubElement(SubElement(mv, "ScalarVariable", attrs), "Real", real)
    if v3:  # FMI 3.0 wants one independent variable; read-only in the C sources
        SubElement(
            mv,
            "Float64",
            name="time",
            valueReference=str(len(VARIABLES)),
            causality="independent",
            variability="continuous",
            description="simulation time",
            unit="s",
        )
        SubElement(SubElement(ud, "Unit", name="s"), "BaseUnit", s="1")
    ms = SubElement(root, "ModelStructure")
    params = [i for i, v in enumerate(VARIABLES) if v.causality == "parameter"]
    if v3:
        for o in OUTPUTS:
            SubElement(ms, "Output", valueReference=str(o), dependencies=_refs(LAW_INPUTS, 0))
        for o in OUTPUTS:
            deps = _refs(sorted(set(LAW_INPUTS) | set(params)), 0)
            SubElement(ms, "InitialUnknown", valueReference=str(o), dependencies=deps)
    else:
        outs = SubElement(ms, "Outputs")
        for o in OUTPUTS:
            SubElement(outs, "Unknown", index=str(o + 1), dependencies=_refs(LAW_INPUTS, 1))
        iu = SubElement(ms, "InitialUnknowns")
        for o in OUTPUTS:
            deps = _refs(sorted(set(LAW_INPUTS) | set(params)), 1)
            SubElement(iu, "Unknown", index=str(o + 1), dependencies=deps)
    indent(root, "  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="utf-8") + b"\n"


def _refs(idx, base: int) -> str:
    return " ".join(str(i + base) for i in idx)


def fmi_headers() -> Path:
    """The folder of the standard FMI headers (``fmpy/c-code``)."""
    import fmpy

    d = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (d / "fmi2Functions.h").is_file():
        raise IwipError(f"the FMI headers are not in {d} (fmpy's c-code folder)")
    return d


def binary_dir(fmi_version: str) -> str:
    """``binaries/<platform>`` of this machine (Linux only)."""
    machine = platform.machine().lower()
    if platform.system() != "Linux" or machine not in ("x86_64", "amd64", "aarch64"):
        raise IwipError(
            f"the LQR FMU is built for Linux x86_64/aarch64 only, not {platform.system()} {machine}"
        )
    if fmi_version == "3":
        return "x86_64-linux" if machine in ("x86_64", "amd64") else "aarch64-linux"
    if machine == "aarch64":
        raise IwipError("FMI 2.0 names no aarch64 Linux platform; build --fmi-version 3")
    return "linux64"


def compile_library(
    out: Path, fmi_version: str = "2", cflags: tuple[str, ...] = (), cc: str | None = None
) -> Path:
    """Compile the FMI ``fmi_version`` shared library of the LQR FMU to ``out``.

    ``cflags`` are added (e.g. ``("-fsanitize=address,undefined", "-g")`` for a sanitizer
    build); ``cc`` defaults to ``$CC``, else ``cc``/``gcc`` on PATH.
    """
    compiler = cc or os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not compiler:
        raise IwipError("no C compiler found (cc or gcc on PATH) to build LQRController.fmu")
    cmd = [
        compiler,
        "-std=c99",
        "-O2",
        "-fPIC",
        "-shared",
        "-fvisibility=hidden",
        "-Wall",
        "-Wextra",
        f"-I{fmi_headers()}",
        *cflags,
        *(str(SOURCE_DIR / s) for s in SOURCES[fmi_version]),
        "-o",
        str(out),
        "-lm",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise IwipError(f"compiling LQRController failed: {proc.stderr.strip()[-600:]}")
    return out


def build_lqr(
    out_dir: str | Path, fmi_version: str = "2", cflags: tuple[str, ...] = (), name: str = ""
) -> Path:
    """Build ``<out_dir>/LQRController.fmu`` (or ``name``) for FMI ``"2"`` or ``"3"``.

    The zip is written next to its target and renamed over it: no half-written FMU is left.
    """
    if fmi_version not in SOURCES:
        raise IwipError(f"fmi_version must be '2' or '3', got {fmi_version!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / (name or f"{MODEL_NAME}.fmu")
    plat = binary_dir(fmi_version)
    with tempfile.TemporaryDirectory(prefix="iwip_lqr_") as tmp:
        lib = compile_library(Path(tmp) / f"{MODEL_NAME}.so", fmi_version, cflags)
        fd, part = tempfile.mkstemp(dir=out_dir, prefix=".lqr_", suffix=".part")
        os.close(fd)
        try:
            with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("modelDescription.xml", model_description(fmi_version))
                z.write(lib, f"binaries/{plat}/{MODEL_NAME}.so")
                for src in sorted(SOURCE_DIR.iterdir()):
                    if src.suffix in (".c", ".h", ".inc"):
                        z.write(src, f"documentation/sources/{src.name}")
            os.replace(part, target)
        finally:
            if os.path.exists(part):
                os.unlink(part)
    return target
