"""Conformance of built FMUs (``iwip-fmu validate``): three independent judges, one line per problem.

* **fmpy** (:func:`fmpy_problems`): ``fmpy.validation.validate_fmu`` (XSD, variable and
  ModelStructure rules of FMI 2.0);
* **fmutool** (:func:`fmutool_problems`): fmu-manipulation-toolbox's ``fmutool -input X.fmu
  -check`` run as a subprocess (its FMI 2.0/3.0 XSDs and semantic checks: unique names and
  value references, causality/variability/initial combinations, start values, ModelStructure);
  every record it logs at ERROR level or above is a problem, except its final count line;
* **probes** (:func:`iwip_fmu.host.probes.probe_problems`): the FMI 2.0 state machine and
  error semantics, by misuse through fmpy (each misuse must answer fmi2Error with a message
  naming the call and the variable; the instance stays usable; a run after ``fmi2Reset``
  equals the first);
* **shaping** (:func:`fmu_shaping_problems`, on a folder holding the loop FMUs): what
  third-party masters (ecos, libcosim, containers) need to reproduce the fmpy master bit for
  bit.

``HardwareGateway`` needs a bench to leave Initialization Mode: :func:`validate_fmus` starts
the virtual bench (``iwip-fmu bench``, a subprocess on 127.0.0.1) with a fresh key file for
its probes.

A judge that is not installed (fmutool without fmu-manipulation-toolbox) judges nothing: it is
reported once by :func:`missing_checkers` ("skipped: ..."), never as a problem of an FMU;
``iwip-fmu validate --strict`` makes it an error (for CI).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Any

from iwip_fmu.fmi_names import fmi_version_of
from iwip_fmu.gateway.benchproc import BenchProcess
from iwip_fmu.gateway.protocol import write_key
from iwip_fmu.host.fmu import close_slave, open_slave
from iwip_fmu.host.probes import probe_problems

from .builder import DEFAULT_OUT

#: the judges, in the order they run (``iwip-fmu validate --checks``)
CHECKS = ("fmpy", "fmutool", "probes", "shaping")
#: the judges that apply, per FMI version (the probes and the shaping check drive FMI 2.0 calls;
#: the FMI 3.0 error semantics are checked by the FMI 3.0 misuse tests, tests/test_fmi3_errors.py)
CHECKS_BY_VERSION = {"2.0": CHECKS, "3.0": ("fmpy", "fmutool")}
#: a communication step as libcosim passes it (its time is integer ns; 4.001 s -> 4.002 s)
JITTERED_STEP = 0.0009999999999994458

_FMUTOOL_RECORD = re.compile(r"^(ERROR|CRITICAL|FATAL)\s*\|\s?(.*)$")
_FMUTOOL_COUNT = re.compile(r"^-check: \d+ error\(s\) found\.$")


class ToolMissing(RuntimeError):
    """A conformance tool is not installed."""


def fmpy_problems(fmu: str | os.PathLike) -> list[str]:
    """``fmpy.validation.validate_fmu(fmu)``: one line per problem."""
    from fmpy.validation import validate_fmu

    return [str(p) for p in validate_fmu(str(fmu))]


def fmutool_command() -> list[str]:
    """How ``fmutool`` is run: the console script's module under this interpreter."""
    try:
        import fmu_manipulation_toolbox  # noqa: F401
    except ImportError as e:
        raise ToolMissing(
            "fmu-manipulation-toolbox is not installed (pip install fmu-manipulation-toolbox)"
        ) from e
    return [sys.executable, "-m", "fmu_manipulation_toolbox.cli.fmutool"]


def missing_checkers(checks: tuple[str, ...] = CHECKS) -> dict[str, str]:
    """The judges of ``checks`` that cannot run on this machine: name -> why and what to install."""
    missing = {}
    if "fmutool" in checks:
        try:
            fmutool_command()
        except ToolMissing as e:
            missing["fmutool"] = str(e)
    return missing


def skipped_checks(fmu_dir: str | os.PathLike, checks: tuple[str, ...] = CHECKS) -> dict[str, str]:
    """The judges of ``checks`` that do not apply to some FMUs of ``fmu_dir``: name -> why."""
    fmi3 = sorted(f.name for f in Path(fmu_dir).glob("*.fmu") if fmi_version_of(f) == "3.0")
    if not fmi3:
        return {}
    return {
        c: f"drives FMI 2.0 calls; not run on the FMI 3.0 FMUs {', '.join(fmi3)}"
        for c in checks
        if c not in CHECKS_BY_VERSION["3.0"]
    }


def fmutool_problems(fmu: str | os.PathLike, timeout: float = 120.0) -> list[str]:
    """``fmutool -input fmu -check``: its ERROR records (one line each); a non-zero exit without any is one."""
    cmd = fmutool_command() + ["-input", str(fmu), "-check"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    problems = []
    for line in (proc.stdout + "\n" + proc.stderr).splitlines():
        m = _FMUTOOL_RECORD.match(line.strip())
        if m and not _FMUTOOL_COUNT.match(m[2].strip()):
            problems.append(m[2].strip())
    if proc.returncode != 0 and not problems:
        problems.append(
            f"fmutool -check exited with {proc.returncode}: {(proc.stderr or proc.stdout).strip()[-300:]}"
        )
    return problems


def fmu_shaping_problems(fmu_dir: str | os.PathLike) -> list[str]:
    """What keeps third-party masters from reproducing the fmpy master bit for bit (loop FMUs in ``fmu_dir``).

    1. Initialisation: ecos and libcosim set parameters and read outputs *in*
       Initialization Mode (ecos applies its parameter set after
       ``fmi2EnterInitializationMode`` and then iterates get/transfer/set; every FMU
       leaves Initialization Mode afterwards). The plant's outputs must therefore be
       valid there (initial unknowns, FMI 2.0 section 3.2.3), i.e. follow ``theta1_0``.
    2. Step size: libcosim counts time in integer nanoseconds and passes
       ``communicationStepSize`` as a difference of doubles (0.001 s comes as
       0.0009999999999994458, 0.001000000000000334, ...). The sliding-mode loop
       amplifies such last-bit differences to O(1e-5 .. 1e-1) in 30 s, so an FMU must
       advance by its nominal step whatever the last bits of the step it is given.
    3. Observer start: in those rounds the observer's ``tau`` input already holds the
       controller's provisional first sample (the fmpy master initialises the observer
       before the controller, so it sees 0 there). The observer must start the same
       whatever that value (the torque before the start time is 0).

    Returns one line per problem found, each starting with the model name (empty when all hold).
    """

    problems: list[str] = []
    plant = Path(fmu_dir) / "IWIPPlant.fmu"
    s = open_slave(plant, "xc_init_probe")
    try:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set(theta1_0=0.05)
        got = s.get("theta1")[0]
        s.fmu.exitInitializationMode()
        if got != 0.05:
            problems.append(
                f"IWIPPlant: theta1 read in Initialization Mode after setting theta1_0 = 0.05 is {got!r} "
                "(ecos/libcosim initialise the controller from it; the fmpy master reads it after "
                "fmi2ExitInitializationMode)"
            )
    finally:
        close_slave(s)
    for model, params, inputs in (
        ("IWIPPlant", {"theta1_0": 0.05}, {"tau": 0.3}),
        ("DisturbanceObserver", {}, {"theta1": 0.05, "dtheta1": 0.1, "tau": 0.3}),
    ):
        outs = []
        for i, h in enumerate((1e-3, JITTERED_STEP)):
            s = open_slave(Path(fmu_dir) / f"{model}.fmu", f"xc_step_probe{i}")
            try:
                s.initialize(**params)
                s.set(**inputs)
                s.do_step(0.0, h)
                names = [
                    v.name for v in s.model_description.modelVariables if v.causality == "output"
                ]
                outs.append(s.get(*names))
            finally:
                close_slave(s)
        if outs[0] != outs[1]:
            problems.append(
                f"{model}: a step of {JITTERED_STEP!r} s (libcosim's 1 ms at t = 4.001 s) gives other "
                f"outputs than 0.001 s: {outs[1]} vs {outs[0]}"
            )
    outs = []
    for i, tau0 in enumerate((0.0, 0.4)):
        s = open_slave(Path(fmu_dir) / "DisturbanceObserver.fmu", f"xc_obs_probe{i}")
        try:
            s.initialize(tau_lag=1, theta1=0.05, dtheta1=0.1, tau=tau0)
            s.set(tau=0.4)
            s.do_step(0.0, 1e-3)
            outs.append(s.get("d1_hat", "d2_hat"))
        finally:
            close_slave(s)
    if outs[0] != outs[1]:
        problems.append(
            f"DisturbanceObserver: its first estimate depends on the tau input in Initialization Mode "
            f"({outs[1]} with 0.4 vs {outs[0]} with 0): ecos/libcosim pass the controller's provisional "
            "first sample there, the fmpy master 0"
        )
    return problems


def _first_line(e: BaseException) -> str:
    return (str(e).strip().splitlines() or [""])[0]


def _needs_bench(fmu: Path) -> bool:
    from fmpy import read_model_description

    try:
        md = read_model_description(str(fmu))
    except Exception:  # unreadable: the fmpy check reports it as this FMU's problem
        return False
    return {"key_file", "port", "host"} <= {
        v.name for v in md.modelVariables if v.causality == "parameter"
    }


def validate_fmu(
    fmu: str | os.PathLike,
    checks: tuple[str, ...] = CHECKS,
    start_values: dict[str, Any] | None = None,
) -> list[str]:
    """The problems of one FMU, each line prefixed with its judge (``"fmpy: "``, ``"fmutool: "``, ``"probe "``).

    ``start_values`` are set in Initialization Mode before the probes use step mode. A judge
    that is not installed judges nothing here (:func:`missing_checkers` says so once).
    """
    out: list[str] = []
    if "fmpy" in checks:
        out += [f"fmpy: {p}" for p in fmpy_problems(fmu)]
    if "fmutool" in checks and "fmutool" not in missing_checkers(("fmutool",)):
        out += [f"fmutool: {p}" for p in fmutool_problems(fmu)]
    if "probes" in checks:
        try:
            out += [f"probe {p}" for p in probe_problems(fmu, start_values)]
        except (
            Exception
        ) as e:  # e.g. a modelDescription fmpy cannot read: a problem of this FMU, not a crash
            out.append(f"probe: not run: {type(e).__name__}: {_first_line(e)}")
    return out


def validate_fmus(
    fmu_dir: str | os.PathLike = DEFAULT_OUT, checks: tuple[str, ...] = CHECKS
) -> dict[str, list[str]]:
    """:func:`validate_fmu` of every ``*.fmu`` in ``fmu_dir``: file name -> problems.

    A gateway FMU (parameters ``host``, ``port``, ``key_file``) is probed against the virtual
    bench, started here on 127.0.0.1 with a fresh key. With ``"shaping"`` in ``checks`` and
    the loop FMUs in the folder, :func:`fmu_shaping_problems` adds its lines to the FMU they name.
    """
    fmu_dir = Path(fmu_dir)
    if not fmu_dir.is_dir():
        raise FileNotFoundError(f"no such folder: {fmu_dir}")
    results: dict[str, list[str]] = {}
    for f in sorted(fmu_dir.glob("*.fmu")):
        if not zipfile.is_zipfile(f):
            results[f.name] = [f"not a readable FMU: {f} is not a zip archive"]
            continue
        applies = CHECKS_BY_VERSION.get(fmi_version_of(f), CHECKS)
        own = tuple(c for c in checks if c in applies)
        if "probes" in own and _needs_bench(f):
            results[f.name] = _validate_with_bench(f, own)
        else:
            results[f.name] = validate_fmu(f, own)
    loop = [fmu_dir / f"{m}.fmu" for m in ("IWIPPlant", "DisturbanceObserver")]
    if "shaping" in checks and all(
        zipfile.is_zipfile(p) and fmi_version_of(p) == "2.0" for p in loop
    ):
        try:
            lines = fmu_shaping_problems(fmu_dir)
        except Exception as e:  # an unreadable loop FMU: said once, on the plant
            lines = [f"IWIPPlant: not run: {type(e).__name__}: {_first_line(e)}"]
        for line in lines:
            results.setdefault(line.split(":", 1)[0] + ".fmu", []).append(f"shaping: {line}")
    return results


def _validate_with_bench(fmu: Path, checks: tuple[str, ...]) -> list[str]:

    with tempfile.TemporaryDirectory(prefix="iwip_validate_") as tmp:
        key = write_key(Path(tmp) / "bench.key")
        try:
            bench = BenchProcess(key)
        except Exception as e:  # the probes need it: say why they could not run
            return validate_fmu(fmu, tuple(c for c in checks if c != "probes")) + [
                f"probe: the virtual bench did not start ({type(e).__name__}: {e}); the probes need it"
            ]
        try:
            return validate_fmu(
                fmu, checks, {"key_file": str(key), "port": bench.port, "host": bench.host}
            )
        finally:
            bench.stop()
