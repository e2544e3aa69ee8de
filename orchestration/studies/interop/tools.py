"""Run an SSP in the third-party masters: ``ecos`` (native C++ CLI from ecospy) and libcosim (libcosimpy).

Both are fixed-step Jacobi masters. Timed inputs (the pushes on ``plant.d1``) are given to
each tool through its own scenario feature, never by editing the SSP:

- ecos: ``--scenarioConfig scenario.xml`` (``ecos:Scenario`` / ``ecos:action t= eps=`` /
  ``ecos:variable id="inst::var"`` / ``ecos:real value=``), applied by ``simulation::step``
  before the step that starts at ``t`` (``|t_sim - t| < eps`` or ``t < t_sim``).
- libcosim: an override manipulator (``cosim_manipulator_slave_set_real``) set before the
  step, exactly what the libcosim scenario manager does for an ``override`` event.

Results come back as ``{"inst.var": ndarray}`` on the communication grid ``t_k = k h``,
``k = 0..n`` (``k = 0`` is the value after initialisation).
"""

from __future__ import annotations

import csv
import os
import stat
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from iwip_fmu.export.loader import native_env

ECOS_NS = "http://github.com/Ecos-platform/ecos"


@dataclass(frozen=True)
class SetAction:
    """Set input ``target`` (``"inst.var"``) to ``value`` before the step starting at ``t_k = k h``."""

    k: int
    target: str
    value: float


class ToolMissing(RuntimeError):
    """A third-party tool is not installed (the message says what to install)."""


# --------------------------------------------------------------------------- ecos
def ecos_executable() -> Path:
    """Path of the ``ecos`` CLI shipped in ecospy, made executable (pip drops the run bit)."""
    try:
        import ecospy  # noqa: F401
    except ImportError as e:
        raise ToolMissing(
            "ecospy is not installed (pip install ecospy; ecos needs apt-get install libtbb12)"
        ) from e
    exe = Path(ecospy.__file__).resolve().parent / "binaries" / "ecos"
    if not exe.is_file():
        raise ToolMissing(f"ecospy has no ecos binary at {exe}")
    if not os.access(exe, os.X_OK):
        exe.chmod(exe.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    return exe


def ecos_version() -> str:
    """``ecos --version`` (e.g. ``v0.7.2``)."""
    proc = subprocess.run(
        [str(ecos_executable()), "--version"], capture_output=True, text=True, env=native_env()
    )
    return (proc.stdout or proc.stderr).strip()


def write_ecos_scenario(actions: list[SetAction], h: float, path: Path) -> Path:
    """Write the timed set-actions as an ecos scenario XML (``--scenarioConfig``)."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', f'<ecos:Scenario xmlns:ecos="{ECOS_NS}">']
    for a in sorted(actions, key=lambda a: a.k):
        inst, var = a.target.split(".", 1)
        lines.append(f'  <ecos:action t="{a.k * h!r}" eps="{h / 2!r}">')
        lines.append(
            f'    <ecos:variable id={quoteattr(inst + "::" + var)}><ecos:real value="{a.value!r}"/></ecos:variable>'
        )
        lines.append("  </ecos:action>")
    lines.append("</ecos:Scenario>")
    path.write_text("\n".join(lines) + "\n")
    return path


@dataclass
class EcosRun:
    """What an ecos CLI run left: the command, its return code and output, the CSV and its data."""

    cmd: list[str]
    returncode: int
    stdout: str
    stderr: str
    csv_path: Path
    data: dict[str, np.ndarray]
    time: np.ndarray


def read_ecos_csv(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Parse an ecos CSV (``iterations, time, inst::var[REAL], ...``) into time and ``{"inst.var": values}``.

    ecos writes reals with ``std::to_string`` (``%f``: 6 decimals), see docs/interop.md.
    """
    with open(path, newline="") as f:
        rows = list(csv.reader(f, skipinitialspace=True))
    if not rows:
        raise RuntimeError(f"{path}: empty ecos CSV")
    header = [h.strip() for h in rows[0]]
    body = np.array([[float(x) for x in r] for r in rows[1:] if r], dtype=float)
    if body.size == 0:
        body = np.zeros((0, len(header)))
    data = {}
    for j, name in enumerate(header[2:], start=2):
        name = name.split("[", 1)[0].replace("::", ".")
        data[name] = body[:, j]
    return body[:, 1], data


def run_ecos(
    ssp: str | os.PathLike,
    h: float,
    n_steps: int,
    out_dir: str | os.PathLike,
    actions: list[SetAction] = (),
    parallel: bool = True,
    timeout: float = 600.0,
    extra_args: list[str] = (),
) -> EcosRun:
    """Run the ``ecos`` CLI as a plain subprocess (no ``LD_PRELOAD``) on an ``.ssp`` or SSP folder.

    ecos steps while ``t + h < stopTime`` with ``t`` accumulated (``t += h``), so the stop
    time passed is ``(n + 1/2) h`` to get exactly ``n`` steps; ``n >= 10`` (ecos divides by
    ``n // 10`` for its progress log: SIGFPE below 10). The CSV is written by ecos into
    ``out_dir`` as ``<ssp stem>.csv``.
    """
    if n_steps < 10:
        raise ValueError("ecos needs at least 10 communication steps (it dies with SIGFPE below)")
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    ssp = Path(ssp).resolve()
    cmd = [
        str(ecos_executable()),
        "simulate",
        "--path",
        str(ssp),
        "--stepSize",
        repr(h),
        "--stopTime",
        repr((n_steps + 0.5) * h),
        "-l",
        "warn",
    ]
    if not parallel:
        cmd.append("--noParallel")
    cmd += list(extra_args)
    if actions:
        cmd += [
            "--scenarioConfig",
            str(write_ecos_scenario(list(actions), h, out_dir / "ecos_scenario.xml")),
        ]
    csv_path = out_dir / f"{ssp.stem if ssp.suffix else ssp.name}.csv"
    if csv_path.exists():
        csv_path.unlink()
    proc = subprocess.run(
        cmd, cwd=out_dir, capture_output=True, text=True, env=native_env(), timeout=timeout
    )
    if not csv_path.exists():
        return EcosRun(cmd, proc.returncode, proc.stdout, proc.stderr, csv_path, {}, np.zeros(0))
    t, data = read_ecos_csv(csv_path)
    return EcosRun(cmd, proc.returncode, proc.stdout, proc.stderr, csv_path, data, t)


# --------------------------------------------------------------------------- libcosim
def libcosim_available() -> bool:
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        return False
    return True


def libcosim_version() -> str:
    try:
        from importlib.metadata import version

        return version("libcosimpy")
    except Exception:  # pragma: no cover
        return "?"


def run_libcosim(
    ssp_dir: str | os.PathLike,
    h: float,
    n_steps: int,
    variables: list[str],
    actions: list[SetAction] = (),
    timing: dict | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Run the SSP folder (holding ``SystemStructure.ssd``) in libcosim, fixed step ``h``.

    libcosim counts time in integer nanoseconds: ``h`` must be a whole number of ns.
    Returns the grid times and ``{"inst.var": values}`` for ``k = 0..n``, read from a
    time-series observer (full double precision). ``timing``, if given, receives the wall
    and CPU seconds of the stepping alone (``"wall"``, ``"cpu"``).
    """
    if not libcosim_available():
        raise ToolMissing("libcosimpy is not installed (pip install libcosimpy)")
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    h_ns = round(h * 1e9)
    if abs(h_ns - h * 1e9) > 1e-6:
        raise ValueError(f"libcosim needs a step size in whole nanoseconds, got {h}")
    ssd = Path(ssp_dir)
    if ssd.is_dir():
        ssd = ssd / "SystemStructure.ssd"
    ex = CosimExecution.from_ssp_file(str(ssd.parent), step_size=h_ns)
    index = {info.name.decode(): info.index for info in ex.slave_infos()}
    refs: dict[str, tuple[int, int]] = {}
    for inst, idx in index.items():
        for v in ex.slave_variables(idx):
            refs[f"{inst}.{v.name.decode()}"] = (idx, v.reference)
    missing = [v for v in list(variables) + [a.target for a in actions] if v not in refs]
    if missing:
        raise KeyError(f"libcosim: no variable(s) {', '.join(missing)}")
    obs = CosimObserver.create_time_series(buffer_size=n_steps + 10)
    ex.add_observer(obs)
    for v in variables:
        obs.start_time_series(
            refs[v][0], value_reference=refs[v][1], variable_type=CosimVariableType.REAL
        )
    manip = CosimManipulator.create_override()
    ex.add_manipulator(manip)
    by_k: dict[int, list[SetAction]] = {}
    for a in actions:
        by_k.setdefault(a.k, []).append(a)
    # Step 0 initialises the execution; actions at k = 0 must be in before it. Between
    # actions the steps go in one call.
    w0, c0 = time.perf_counter(), time.process_time()
    k = 0
    for kk in sorted(x for x in by_k if x < n_steps) + [n_steps]:
        if kk > k:
            if not ex.step(kk - k):
                raise RuntimeError(f"libcosim: a step between {k} and {kk} failed")
            k = kk
        for a in by_k.get(kk, []) if kk < n_steps else ():
            idx, ref = refs[a.target]
            manip.slave_real_values(idx, [ref], [float(a.value)])
    if timing is not None:
        timing.update(wall=time.perf_counter() - w0, cpu=time.process_time() - c0)
    out = {}
    t = np.arange(n_steps + 1) * h
    for v in variables:
        idx, ref = refs[v]
        # libcosimpy trims its sample arrays by counting step numbers equal to 0, which also
        # drops one real sample when step 0 is in the window: read step n on its own.
        times, steps, vals = obs.time_series_real_samples(
            idx, ref, from_step=0, sample_count=n_steps + 1
        )
        t_last, s_last, v_last = obs.time_series_real_samples(
            idx, ref, from_step=n_steps, sample_count=1
        )
        arr = np.full(n_steps + 1, np.nan)
        for s, tn, x in zip(
            list(steps) + list(s_last), list(times) + list(t_last), list(vals) + list(v_last)
        ):
            if 0 <= s <= n_steps:
                arr[s] = x
                t[s] = tn * 1e-9
        out[v] = arr
    return t, out
