"""Co-simulation throughput: the fmpy master against ecos and libcosim on the same FMUs and SSP.

    python benchmarks/cosim_throughput.py [--scenario paper_dostw] [--repeat 5] [--fmu-dir DIR]
                                          [--skip ecos,ecospy,libcosim] [--json PATH]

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
        help="comma-separated cases to skip: ecos, ecos-serial, ecospy, libcosim, nocsv, child",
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
