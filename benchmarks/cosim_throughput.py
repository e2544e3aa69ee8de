"""Co-simulation throughput: the fmpy master against ecos and libcosim on the same FMUs and SSP.

    python benchmarks/cosim_throughput.py [--scenario paper_dostw] [--repeat 5] [--fmu-dir DIR]
                                          [--fmu-dir3 DIR] [--loaders REV]
                                          [--skip ecos,ecospy,libcosim,chost,fmi3] [--json PATH]

Everything is measured in one process run, on one set of FMU files (``fmus/build`` staged
into a temporary folder and made native-loadable for ecos, ``iwip_fmu.export.loader``) and
one SSP (the project's ``SystemStructure.ssd`` with the scenario's parameters as an SSV set,
as ``iwip-fmu crosscheck`` does). The measurements are interleaved: every repetition runs
each case once, in a rotated order, so slow phases of a shared machine hit every case alike;
the table shows the median over the repetitions. Cases:

* ``fmpy GS`` / ``fmpy Jacobi`` -- :class:`iwip_fmu.orchestration.Master` on the scenario, writing
  ``results.csv`` (12 columns, exact ``repr`` floats) into a temporary folder, the formatting
  in this process (``recorder="inline"``), the native stepper (``stepper="native"``,
  ``--stepper`` to change); time = the step loop (``RunResult.wall_time``,
  ``RunResult.cpu_time``), not loading or initialisation. ``fmpy GS (no csv)``: nothing recorded
  to disk; ``fmpy GS (csv child)``: ``recorder="process"`` (the formatting in a child
  process on the other core; its CPU time is not in the CPU column).
* ``FMU floor`` -- the FMI calls the loop needs, on the FMUs alone (uncoupled): per step and
  FMU, in the loop's order, the raw ``fmi2SetReal`` (its connected inputs, replayed from a
  recorded run) / ``fmi2DoStep`` / ``fmi2GetReal`` (its outputs), called from C
  (``iwip_replay_all`` of ``benchmarks/replay.c``, compiled here with the system C compiler over the
  master's unit struct ``iwip_fmu/native/cstep.h``, GIL held as in the loop). Also each FMU
  alone in a tight loop, split per call (set/get loops alone; doStep = rest): running one FMU
  alone is cheaper (warm caches) than the three in turn. ``FMU floor (ctypes)``: each FMU
  alone called from a Python loop through ctypes (what a pure-Python master pays at least).
* ``C host`` / ``C host (FMI 3.0)`` -- the floor's calls (same FMUs, same replayed inputs,
  same start values) made by a plain C program (``benchmarks/chost.c``, compiled here with the
  system C compiler), which dlopens the FMU binaries itself: no Python in the process
  until the FMUs' loader starts one, and the stepping thread (the program's main thread) has no
  Python thread state of its own, as in any C or C++ tool. Time = its step loop, measured in
  the program (process start, loading and initialisation excluded).
* ``fmpy GS (FMI 3.0)`` -- the fmpy master on the FMI 3.0 FMUs (``--fmu-dir3``, else built
  here), same scenario; with ``C host (FMI 3.0)`` it compares FMI 3.0 against FMI 2.0.
* ``--loaders REV``: every staged FMU gets the loaders compiled from git revision ``REV``'s
  sources instead of this tree's (the "before" of a loader change, e.g. ``3347bc8``).
* ``master overhead`` = loop - floor (time the master spends outside FMI calls: gathering
  inputs, status/NaN checks, events, the row copy and results.csv).
* ``ecos CLI`` (``--noParallel``) -- the native ``ecos simulate`` (ecospy's binary) on the
  ``.ssp``, as a subprocess, writing its CSV (default: the FMUs step in parallel, TBB threads,
  which contend for the one interpreter of the pythonfmu FMUs); per step = (full run - a 100-step run) / (n - 100), which
  removes process start, loading and initialisation. CPU from ``RUSAGE_CHILDREN``.
* ``ecospy`` -- the same engine in this process (``EcosSimulation``), pushes as a native
  scenario, native CSV writer; time = ``step(n)`` only.
* ``libcosim`` -- libcosimpy on the SSP folder, a time-series observer on the recorded
  signals, the pushes by an override manipulator between ``step(k)`` calls; time = the steps.

CPU time is reported next to wall time: the machine is shared, CPU time is what the run
itself costs.
"""

from __future__ import annotations

import argparse
import ctypes
import importlib.resources
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


# --------------------------------------------------------------------------- cases
def compile_replay(tmp: Path) -> ctypes.PyDLL:
    """``benchmarks/replay.c`` compiled into ``tmp`` (system C compiler) and loaded, GIL held."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise RuntimeError("no C compiler (cc/gcc) for benchmarks/replay.c")
    inc = importlib.resources.files("iwip_fmu.native")
    so = tmp / "replay.so"
    r = subprocess.run(
        [cc, "-O2", "-shared", "-fPIC", f"-I{inc}", "-o", str(so), str(HERE / "replay.c")],
        capture_output=True,
        text=True,
    )
    if r.returncode != 0:
        raise RuntimeError(f"compiling benchmarks/replay.c failed: {r.stderr.strip()}")
    lib = ctypes.PyDLL(str(so))
    from iwip_fmu.host.native import Unit

    lib.iwip_replay.restype = ctypes.c_long
    lib.iwip_replay.argtypes = [
        ctypes.POINTER(Unit),
        ctypes.c_void_p,
        ctypes.c_long,
        ctypes.c_double,
        ctypes.c_int,
    ]
    lib.iwip_replay_all.restype = ctypes.c_long
    lib.iwip_replay_all.argtypes = [
        ctypes.POINTER(Unit),
        ctypes.c_int,
        ctypes.POINTER(ctypes.c_void_p),
        ctypes.c_long,
        ctypes.c_double,
    ]
    return lib


class FmpyCase:
    def __init__(
        self, master, sc, out: Path | None, recorder: str = "inline", stepper: str = "native"
    ):
        self.m, self.sc, self.out, self.recorder, self.stepper = master, sc, out, recorder, stepper

    def __call__(self):
        r = self.m.run(
            self.sc, out_dir=self.out, figure=False, recorder=self.recorder, stepper=self.stepper
        )
        return r.wall_time, r.cpu_time, r.n_steps


class FloorCase:
    """The FMI calls of the loop on the FMUs alone (per FMU, replayed inputs), summed.

    ``native=True``: the calls from C (``iwip_replay`` of the master's native stepper, the
    GIL held as in the master's loop); ``native=False``: from a Python loop through ctypes
    (what a pure-Python master pays at least).
    """

    def __init__(self, master, sc, results: dict[str, np.ndarray], lib=None):
        from types import SimpleNamespace

        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        from iwip_fmu.host.fmu import open_slave
        from iwip_fmu.host.native import unit_array
        from iwip_fmu.orchestration.master import start_values

        native = lib is not None
        self.native, self.lib = native, lib
        self.sc, self.n, self.h = sc, sc.n_steps, sc.step
        self.starts = starts = start_values(master, sc)
        col = set(master.columns(sc))
        self.units = []
        for comp in master.order:
            f = master.fmus[comp]
            outs, _ = master.layout(comp, sc)
            inputs = [
                x
                for x, v in f.variables.items()
                if v.causality == "input"
                and v.type == "Real"
                and (f"{comp}.{x}" in master.sources or f"{comp}.{x}" in col)
            ]
            src = [master.sources.get(f"{comp}.{x}", f"{comp}.{x}") for x in inputs]
            s = open_slave(f.path, comp + ("_floor_c" if native else "_floor_py"))
            s.initialize(0.0, **dict(starts.get(comp, {})))
            fn = s.fmu._functions
            nin, nout = len(inputs), len(outs)
            rows = np.ascontiguousarray(np.column_stack([results[c][: self.n] for c in src]))
            big = (fmi2Real * rows.size).from_buffer(rows)
            u = SimpleNamespace(
                name=comp,
                slave=s,
                component=s.fmu.component,
                setReal=fn["fmi2SetReal"],
                doStep=fn["fmi2DoStep"],
                getReal=fn["fmi2GetReal"],
                n_in=nin,
                n_out=nout,
                in_vr=(fmi2ValueReference * nin)(*[f.variables[x].valueReference for x in inputs]),
                in_buf=(fmi2Real * nin)(),
                gather=tuple(enumerate(range(nin))),
                out_vr=(fmi2ValueReference * nout)(
                    *[f.variables[o.partition(".")[2]].valueReference for o in outs]
                ),
                out_view=(fmi2Real * nout)(),
                rows=rows,
                big=big,
                fmi_major=2,
            )
            if native:
                u.unit, u.keep = unit_array([u])
            else:
                u.views = [(fmi2Real * nin).from_buffer(big, 8 * nin * k) for k in range(self.n)]
            self.units.append(u)
        self.t = [k * self.h for k in range(self.n)]
        self.split: dict[str, dict[str, float]] = {}

    def _timed(self, u, mode: int) -> tuple[float, float]:
        n, h = self.n, self.h
        if self.native:
            w0, c0 = time.perf_counter(), time.process_time()
            r = self.lib.iwip_replay(u.unit, u.rows.ctypes.data, n, h, mode)
            w, c = time.perf_counter() - w0, time.process_time() - c0
            if r != n:
                raise RuntimeError(f"{u.name}: FMI call failed at step {r} of the replay")
            return w, c
        sr, ds, gr, c_, iv, nin, ov, nout, ob = (
            u.setReal,
            u.doStep,
            u.getReal,
            ctypes.c_void_p(u.component),
            u.in_vr,
            u.n_in,
            u.out_vr,
            u.n_out,
            u.out_view,
        )
        w0, c0 = time.perf_counter(), time.process_time()
        if mode == 7:
            for t, ib in zip(self.t, u.views):
                sr(c_, iv, nin, ib)
                ds(c_, t, h, 1)
                gr(c_, ov, nout, ob)
        elif mode == 1:
            ib = u.views[n // 2]
            for _ in range(n):
                sr(c_, iv, nin, ib)
        elif mode == 4:
            for _ in range(n):
                gr(c_, ov, nout, ob)
        return time.perf_counter() - w0, time.process_time() - c0

    def _interleaved(self) -> tuple[float, float]:
        """All FMUs in turn per step (the loop's order and cache behaviour), natively."""
        from iwip_fmu.host.native import unit_array

        if not hasattr(self, "_all"):
            self._all, self._keep = unit_array(self.units)
            self._rows = (ctypes.c_void_p * len(self.units))(
                *[u.rows.ctypes.data for u in self.units]
            )
        w0, c0 = time.perf_counter(), time.process_time()
        r = self.lib.iwip_replay_all(self._all, len(self.units), self._rows, self.n, self.h)
        w, c = time.perf_counter() - w0, time.process_time() - c0
        if r != self.n:
            raise RuntimeError(f"FMI call failed at step {r} of the interleaved replay")
        return w, c

    def _reset(self):
        for u in self.units:
            u.slave.fmu.reset()
            u.slave.initialize(0.0, **dict(self.starts.get(u.name, {})))

    def __call__(self):
        total_w = total_c = 0.0
        n = self.n
        if (
            self.native
        ):  # the floor: the loop's calls in the loop's order; then each FMU alone (split)
            total_w, total_c = self._interleaved()
            self._reset()
        for u in self.units:
            w, c = self._timed(u, 7)
            if not self.native:
                total_w += w
                total_c += c
            # set and get alone (stateless); doStep = the rest
            ws, _ = self._timed(u, 1)
            wg, _ = self._timed(u, 4)
            self.split[u.name] = {
                "set_us": 1e6 * ws / n,
                "get_us": 1e6 * wg / n,
                "step_us": 1e6 * (w - ws - wg) / n,
                "total_us": 1e6 * w / n,
            }
        self._reset()  # the next repetition replays from the start again
        if self.native:
            self.alone_us = sum(v["total_us"] for v in self.split.values())
        return total_w, total_c, n

    def close(self):
        from iwip_fmu.host.fmu import close_slave

        for u in self.units:
            close_slave(u.slave)


class EcosCliCase:
    def __init__(self, ssp_zip: Path, set_name: str, sc, actions, out: Path, parallel: bool = True):
        self.args = (ssp_zip, set_name, sc, actions, out)
        self.parallel = parallel

    def _run(self, n):
        from iwip_fmu.orchestration.studies.interop.tools import run_ecos

        ssp, set_name, sc, actions, out = self.args
        acts = [a for a in actions if a.k < n]
        c0, w0 = _children_cpu(), time.perf_counter()
        r = run_ecos(
            ssp,
            sc.step,
            n,
            out,
            acts,
            parallel=self.parallel,
            extra_args=["--parameterSet", set_name],
        )
        w, c = time.perf_counter() - w0, _children_cpu() - c0
        if r.returncode != 0 or len(r.time) != n + 1:
            raise RuntimeError(f"ecos rc={r.returncode}, {len(r.time)} rows: {r.stderr[-400:]}")
        return w, c

    def __call__(self):
        n = self.args[2].n_steps
        w_full, c_full = self._run(n)
        w_short, c_short = self._run(100)
        self.last_full = (w_full, c_full)
        return (w_full - w_short) * n / (n - 100), (c_full - c_short) * n / (n - 100), n


class EcospyCase:
    def __init__(self, folder: Path, set_name: str, sc, actions, variables, out: Path):
        self.args = (folder, set_name, sc, actions, variables, out)

    def __call__(self):
        from ecospy.EcosSimulation import EcosSimulation
        from ecospy.lib import EcosLib

        EcosLib.set_log_level("warn")
        folder, set_name, sc, actions, variables, out = self.args
        sim = EcosSimulation(step_size=sc.step, ssp_path=str(folder))
        try:
            sim.add_csv_writer(
                str(out / "ecospy.csv"), identifiers=[v.replace(".", "::", 1) for v in variables]
            )
            sim.add_scenario(
                real_actions=[
                    (a.k * sc.step, a.target.replace(".", "::", 1), float(a.value)) for a in actions
                ]
            )
            sim.init(parameter_set=set_name)
            w0, c0 = time.perf_counter(), time.process_time()
            sim.step(sc.n_steps)
            w, c = time.perf_counter() - w0, time.process_time() - c0
            sim.terminate()
        finally:
            sim.free()
        return w, c, sc.n_steps


class LibcosimCase:
    def __init__(self, folder: Path, sc, actions, variables):
        self.args = (folder, sc, actions, variables)

    def __call__(self):
        from iwip_fmu.orchestration.studies.interop.tools import run_libcosim

        folder, sc, actions, variables = self.args
        timing: dict = {}
        run_libcosim(folder, sc.step, sc.n_steps, variables, actions, timing=timing)
        return timing["wall"], timing["cpu"], sc.n_steps


def compile_chost(tmp: Path) -> Path:
    """``benchmarks/chost.c`` compiled into ``tmp`` with the system C compiler."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise RuntimeError("no C compiler (cc/gcc) for benchmarks/chost.c")
    exe = tmp / "chost"
    r = subprocess.run(
        [cc, "-O2", "-o", str(exe), str(HERE / "chost.c"), "-ldl"], capture_output=True, text=True
    )
    if r.returncode != 0:
        raise RuntimeError(f"compiling benchmarks/chost.c failed: {r.stderr[-800:]}")
    return exe


class CHostCase:
    """The floor's calls from a plain C process (``benchmarks/chost.c``), FMI 2.0 or 3.0."""

    def __init__(self, exe: Path, fmi: int, fmu_paths: dict, floor: FloorCase, master, out: Path):
        from fmpy import extract, read_model_description

        out.mkdir(parents=True, exist_ok=True)
        self.exe, self.fmi, self.n, self.h = exe, fmi, floor.n, floor.h
        self.specs, rows = [], []
        for u in floor.units:
            md = read_model_description(str(fmu_paths[u.name]))
            d = extract(str(fmu_paths[u.name]), unzipdir=str(out / u.name))
            token = md.guid if fmi == 2 else md.instantiationToken
            variables = master.fmus[u.name].variables
            starts = ",".join(
                f"{'r' if variables[k].type == 'Real' else 'i'}{variables[k].valueReference}={float(v)!r}"
                for k, v in floor.starts.get(u.name, {}).items()
                if variables[k].type in ("Real", "Integer")
            )
            ins = ",".join(str(v) for v in u.in_vr) or "-"
            outs = ",".join(str(v) for v in u.out_vr) or "-"
            self.specs.append(
                f"{d}|{md.coSimulation.modelIdentifier}|{token}|{ins}|{outs}|{starts or '-'}"
            )
            rows.append(u.rows.ravel())
        self.inputs = out / "inputs.bin"
        np.concatenate(rows).astype(np.float64).tofile(self.inputs)

    def __call__(self):
        cmd = [str(self.exe), str(self.fmi), str(self.n), repr(self.h), str(self.inputs)]
        r = subprocess.run(cmd + self.specs, capture_output=True, text=True, timeout=600)
        if r.returncode != 0 or "wall=" not in r.stdout:
            raise RuntimeError(f"chost rc={r.returncode}: {r.stderr[-600:]}")
        got = dict(kv.split("=") for kv in r.stdout.split())
        return float(got["wall"]), float(got["cpu"]), int(got["n"])


def loaders_from_revision(rev: str, tmp: Path) -> dict[int, Path]:
    """The Linux loaders (FMI 2.0, 3.0) compiled from git revision ``rev``'s sources, as that
    revision's ``iwip-fmu build`` compiled them (with the build interpreter baked in)."""
    from iwip_fmu.export.loader import c_compiler, python_runtime

    repo = HERE.parent
    src = tmp / f"loaders_{rev}"
    src.mkdir()
    listing = subprocess.run(
        ["git", "-C", str(repo), "ls-tree", "-r", "--name-only", rev, "src/iwip_fmu/native"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    for name in listing:
        if name.endswith((".c", ".h")):
            dest = src / Path(name).relative_to("src/iwip_fmu/native")
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(
                subprocess.run(
                    ["git", "-C", str(repo), "show", f"{rev}:{name}"],
                    capture_output=True,
                    check=True,
                ).stdout
            )
    rt = python_runtime()
    import pythonfmu3

    fmi3_headers = Path(pythonfmu3.__file__).parent / "pythonfmu-export" / "src" / "fmi"
    files = {
        2: ["pyhost_fmi2.c", "pyhost_core.c"]
        if (src / "pyhost_core.c").is_file()
        else ["pyhost_loader.c"],
        3: ["pyhost_fmi3.c", "pyhost_core.c"]
        if (src / "pyhost_core.c").is_file()
        else ["pyhost_loader3.c"],
    }
    out = {}
    for v, names in files.items():
        lib = tmp / f"loader{v}_{rev}.so"
        cmd = [
            c_compiler() or "cc",
            "-shared",
            "-fPIC",
            "-O2",
            "-fvisibility=hidden",
            f"-I{src}",
            f"-I{fmi3_headers}",
            f'-DIWIP_LIBPYTHON_PATH="{rt.libpython_path}"',
            f'-DIWIP_PYTHON_EXECUTABLE="{rt.executable}"',
            "-o",
            str(lib),
            *[str(src / n) for n in names],
            str(src / "pyfind_posix.c"),
            "-ldl",
            "-lpthread",
        ]
        subprocess.run(cmd, check=True, capture_output=True)
        out[v] = lib
    return out


def swap_linux_loader(fmu: Path, lib: Path) -> None:
    """Replace the (already patched) FMU's Linux loader by ``lib``, in place."""
    import zipfile

    from iwip_fmu.export.loader import fmu_loader_version, model_identifier

    with zipfile.ZipFile(fmu) as zin:
        entry = f"{fmu_loader_version(zin).folders['linux64']}/{model_identifier(zin)}.so"
        items = [(i, zin.read(i)) for i in zin.infolist()]
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zout:
        for info, data in items:
            zout.writestr(info, lib.read_bytes() if info.filename == entry else data)


# --------------------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper_dostw")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument(
        "--fmu-dir",
        type=Path,
        default=None,
        help="built FMUs (default fmus/build; built if missing)",
    )
    ap.add_argument(
        "--skip",
        default="",
        help="comma-separated cases to skip: ecos, ecos-serial, ecospy, libcosim, nocsv, child, chost, fmi3",
    )
    ap.add_argument(
        "--fmu-dir3",
        type=Path,
        default=None,
        help="built FMI 3.0 FMUs (default: built into a temporary folder)",
    )
    ap.add_argument(
        "--loaders",
        default=None,
        metavar="REV",
        help="give every FMU the Linux loaders of git revision REV (a 'before' measurement)",
    )
    ap.add_argument("--json", type=Path, default=None, help="also write the medians as JSON here")
    ap.add_argument(
        "--stepper", choices=("native", "python"), default="native", help="the master's step loop"
    )
    a = ap.parse_args(argv)
    skip = {s.strip() for s in a.skip.split(",") if s.strip()}

    from iwip_fmu.export.loader import make_all_native_loadable
    from iwip_fmu.orchestration.master import Master, start_values
    from iwip_fmu.orchestration.scenario import load_scenario
    from iwip_fmu.orchestration.studies.interop.crosscheck import (
        EXTRA_SIGNALS,
        SIGNALS,
        make_scenario_ssp,
        pack_ssp_zip,
        scenario_actions,
        stage_fmus,
    )

    tmp = Path(tempfile.mkdtemp(prefix="cosim_throughput_"))
    try:
        fmus = tmp / "fmus"
        fmus.mkdir()
        stage_fmus(a.fmu_dir, fmus)
        make_all_native_loadable(sorted(fmus.glob("*.fmu")))
        fmus3 = None
        if "fmi3" not in skip:
            fmus3 = tmp / "fmus3"
            fmus3.mkdir()
            stage_fmus(a.fmu_dir3, fmus3, fmi_version=3)
            make_all_native_loadable(sorted(fmus3.glob("*.fmu")))
        if a.loaders:
            old = loaders_from_revision(a.loaders, tmp)
            for d, v in ((fmus, 2), (fmus3, 3)):
                for f in sorted(d.glob("*.fmu")) if d else ():
                    swap_linux_loader(f, old[v])
        sc0 = load_scenario(a.scenario)
        gs, jac = replace(sc0, scheme="gauss-seidel"), replace(sc0, scheme="jacobi")
        m = Master(fmu_dir=fmus, stepper=a.stepper, recorder="inline")
        ref = m.run(gs, figure=False)  # warm-up; its rows feed the floor's replay
        m.run(jac, figure=False)
        replay = compile_replay(tmp)
        (tmp / "gs").mkdir()
        (tmp / "jac").mkdir()
        cases: dict[str, object] = {
            "fmpy GS": FmpyCase(m, gs, tmp / "gs", stepper=a.stepper),
            "fmpy Jacobi": FmpyCase(m, jac, tmp / "jac", stepper=a.stepper),
        }
        if "nocsv" not in skip:
            cases["fmpy GS (no csv)"] = FmpyCase(m, gs, None, stepper=a.stepper)
        if "child" not in skip:
            (tmp / "gs_child").mkdir()
            cases["fmpy GS (csv child)"] = FmpyCase(
                m, gs, tmp / "gs_child", recorder="process", stepper=a.stepper
            )
        floor = FloorCase(m, gs, ref.results, lib=replay)
        cases["FMU floor"] = floor
        floor_py = FloorCase(m, gs, ref.results, lib=None)
        cases["FMU floor (ctypes)"] = floor_py
        m3 = None
        if fmus3 is not None:
            m3 = Master(fmu_dir=fmus3, stepper=a.stepper, recorder="inline")
            m3.run(gs, figure=False)  # warm-up
            (tmp / "gs3").mkdir()
            cases["fmpy GS (FMI 3.0)"] = FmpyCase(m3, gs, tmp / "gs3", stepper=a.stepper)
        if "chost" not in skip:
            exe = compile_chost(tmp)
            paths2 = {c: m.fmus[c].path for c in m.order}
            cases["C host"] = CHostCase(exe, 2, paths2, floor, m, tmp / "chost2")
            if m3 is not None:
                paths3 = {c: m3.fmus[c].path for c in m3.order}
                cases["C host (FMI 3.0)"] = CHostCase(exe, 3, paths3, floor, m, tmp / "chost3")
        signals = [s for s in SIGNALS + EXTRA_SIGNALS if s in ref.results]
        actions = scenario_actions(jac)
        _, folder, set_name = make_scenario_ssp(jac, fmus, tmp, start_values(m, jac))
        tools_note = {}
        if "ecos" not in skip:
            try:
                from iwip_fmu.orchestration.studies.interop.tools import ecos_executable

                ecos_executable()
                (tmp / "ecos").mkdir()
                z = pack_ssp_zip(folder)
                cases["ecos CLI"] = EcosCliCase(z, set_name, jac, actions, tmp / "ecos")
                if "ecos-serial" not in skip:
                    cases["ecos CLI --noParallel"] = EcosCliCase(
                        z, set_name, jac, actions, tmp / "ecos", parallel=False
                    )
            except Exception as e:
                tools_note["ecos CLI"] = str(e)
        if "ecospy" not in skip:
            try:
                import ecospy  # noqa: F401

                cases["ecospy"] = EcospyCase(folder, set_name, jac, actions, signals, tmp)
            except ImportError as e:
                tools_note["ecospy"] = str(e)
        if "libcosim" not in skip:
            try:
                import libcosimpy  # noqa: F401

                cases["libcosim"] = LibcosimCase(folder, jac, actions, signals)
            except ImportError as e:
                tools_note["libcosim"] = str(e)

        names = list(cases)
        samples: dict[str, list[tuple[float, float]]] = {k: [] for k in names}
        splits, splits_py, alone = [], [], []
        n = gs.n_steps
        for rep in range(a.repeat):
            order = names[rep % len(names) :] + names[: rep % len(names)]
            for name in order:
                try:
                    w, c, nn = cases[name]()
                except Exception as e:  # a tool failing is reported, not fatal
                    tools_note[name] = f"{type(e).__name__}: {e}"
                    continue
                samples[name].append((1e6 * w / nn, 1e6 * c / nn))
            splits.append({u: dict(v) for u, v in floor.split.items()})
            if hasattr(floor, "alone_us"):
                alone.append(floor.alone_us)
            splits_py.append({u: dict(v) for u, v in floor_py.split.items()})
            print(
                f"repetition {rep + 1}/{a.repeat}: "
                + ", ".join(f"{k} {samples[k][-1][0]:.1f}" for k in names if samples[k])
                + " us/step (wall)",
                file=sys.stderr,
                flush=True,
            )
        floor.close()
        floor_py.close()
        m.close()
        if m3 is not None:
            m3.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    med = {
        k: (statistics.median(x for x, _ in v), statistics.median(y for _, y in v), len(v))
        for k, v in samples.items()
        if v
    }
    fw, fc, _ = med["FMU floor"]
    loop = med["fmpy GS"]
    rows = []
    for k, (w, c, cnt) in med.items():
        rows.append((k, w, c, 1e6 * gs.step / w, cnt))
    ow, oc = loop[0] - fw, loop[1] - fc
    print()
    print(
        f"{gs.name}: {n} steps of {gs.step * 1e3:g} ms ({gs.stop_time:g} s), 3 FMUs; median of {a.repeat} "
        f"interleaved repetitions; {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}"
    )
    print(
        f"{'case':22s} {'us/step wall':>12s} {'us/step CPU':>12s} {'RTF (wall)':>11s} {'RTF (CPU)':>10s}"
    )
    for k, w, c, rtf, cnt in rows:
        print(
            f"{k:22s} {w:12.1f} {c:12.1f} {rtf:11.1f} {1e6 * gs.step / c:10.1f}"
            + (f"   ({cnt} runs)" if cnt != a.repeat else "")
        )
    print(
        f"{'master overhead (GS)':22s} {ow:12.1f} {oc:12.1f}   = loop - floor (results.csv formatted in the loop)"
    )
    if "fmpy GS (no csv)" in med:
        nw, nc, _ = med["fmpy GS (no csv)"]
        print(
            f"{'  of which recording':22s} {loop[0] - nw:12.1f} {loop[1] - nc:12.1f}   = loop - loop without results.csv"
        )
        print(
            f"{'  of which stepping':22s} {nw - fw:12.1f} {nc - fc:12.1f}   = loop without results.csv - floor"
        )
    print()
    print("ratios (wall / CPU):")

    def ratio(x, y):
        return f"{med[x][0] / med[y][0]:.2f} / {med[x][1] / med[y][1]:.2f}"

    for tool in ("ecos CLI", "ecos CLI --noParallel", "ecospy", "libcosim"):
        if tool in med:
            print(
                f"  fmpy GS / {tool:21s} = {ratio('fmpy GS', tool)};  fmpy Jacobi / {tool:21s} = {ratio('fmpy Jacobi', tool)}"
            )
    print(
        f"  overhead / loop (GS)  = {ow / loop[0]:.2f} / {oc / loop[1]:.2f}  (results.csv formatted in the loop)"
    )
    for k in ("fmpy GS (no csv)", "fmpy GS (csv child)"):
        if k in med:  # label: "GS, no csv" / "GS, csv child"
            print(
                f"  overhead / loop (GS, {k[9:-1]}) = {(med[k][0] - fw) / med[k][0]:.2f} / {(med[k][1] - fc) / med[k][1]:.2f}"
                + ("  (the child's CPU is not counted)" if "child" in k else "")
            )
    print(f"  floor / loop (GS)     = {fw / loop[0]:.2f} / {fc / loop[1]:.2f}")
    for k in ("C host", "ecospy", "libcosim", "ecos CLI --noParallel"):
        if k in med:
            print(f"  {k} / FMU floor{' ' * (22 - len(k))}= {ratio(k, 'FMU floor')}")
    for k3, k2 in (("C host (FMI 3.0)", "C host"), ("fmpy GS (FMI 3.0)", "fmpy GS")):
        if k3 in med and k2 in med:
            print(f"  {k3} / {k2} = {ratio(k3, k2)}")

    def med_split(sp):
        return (
            {u: {k: statistics.median(s_[u][k] for s_ in sp) for k in sp[0][u]} for u in sp[0]}
            if sp
            else {}
        )

    split, split_py = med_split(splits), med_split(splits_py)
    if alone:
        print(
            f"FMU floor, each FMU alone (tight loop per FMU, summed): {statistics.median(alone):.1f} us/step wall "
            f"(the interleaved floor above: {fw:.1f})"
        )
    for label, sp in (("native", split), ("ctypes", split_py)):
        print(
            f"FMU floor ({label}) per FMU [us/step, wall]: "
            + "; ".join(
                f"{u} {v['total_us']:.1f} (setReal {v['set_us']:.1f}, doStep {v['step_us']:.1f}, getReal {v['get_us']:.1f})"
                for u, v in sp.items()
            )
        )
    for k, v in tools_note.items():
        print(f"note: {k}: {v}")
    if a.json:
        a.json.write_text(
            json.dumps(
                {
                    "scenario": gs.name,
                    "n_steps": n,
                    "loaders": a.loaders or "this tree",
                    "repeat": a.repeat,
                    "median_us_per_step": {
                        k: {"wall": w, "cpu": c} for k, (w, c, _) in med.items()
                    },
                    "overhead_us": {"wall": ow, "cpu": oc},
                    "floor_split_us": split,
                    "floor_ctypes_split_us": split_py,
                    "notes": tools_note,
                },
                indent=2,
            )
            + "\n"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
