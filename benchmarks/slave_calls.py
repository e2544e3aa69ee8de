"""Per-call cost of the Python slaves (issue 22 item 3), without any host or C in between.

    python benchmarks/slave_calls.py DIR [DIR ...] [--steps 20000] [--rounds 5]

For each folder of built FMI 2.0 FMUs (plant, observer, controller), the slave classes are
imported from the FMUs' own ``resources/`` (their vendored core) and driven like the master
drives them, Gauss-Seidel, at 1 ms: per step ``set_real``, ``do_step``, ``get_real`` on each
of the three (9 calls). Printed: CPU microseconds per loop step and, split by call kind, per
call (the model's arithmetic is inside ``do_step``). Rounds interleave the folders (one
folder after the other, ``--rounds`` times) so machine load hits all alike; best and median
of the rounds are shown. Use it to compare the slaves of two builds (e.g. an FMU folder built
from another commit).
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import sys
import tempfile
import time
import zipfile
from pathlib import Path

LOOP = ("IWIPPlant", "DisturbanceObserver", "STWController")


def load(fmu: Path, tmp: Path):
    """An initialised in-process instance of the slave class packed in ``fmu``."""
    dest = tmp / fmu.stem
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(dest)
    res = dest / "resources"
    module = (res / "slavemodule.txt").read_text().strip()
    sys.path.insert(0, str(res))
    mod = importlib.import_module(module)
    cls = getattr(mod, fmu.stem)
    inst = cls(instance_name=f"bench-{fmu.stem}", resources=str(res))
    vr = {v.name: v.value_reference for v in inst.vars.values()}
    inst.setup_experiment(0.0)
    inst.enter_initialization_mode()
    inst.exit_initialization_mode()
    return inst, vr


def wire(folder: Path, tmp: Path):
    (p, pv), (o, ov), (c, cv) = (load(folder / f"{n}.fmu", tmp / folder.name) for n in LOOP)
    return {
        "p": p,
        "o": o,
        "c": c,
        "p_in": [pv["tau"], pv["d1"], pv["d2"]],
        "p_out": [pv[k] for k in ("theta1", "dtheta1", "theta2", "dtheta2")],
        "o_in": [ov[k] for k in ("theta1", "dtheta1", "dtheta2", "tau")],
        "o_out": [ov["d1_hat"], ov["d2_hat"]],
        "c_in": [cv[k] for k in ("theta1", "dtheta1", "dtheta2", "d1_hat", "d2_hat")],
        "c_out": [cv["tau"], cv["sigma"], cv["theta1d"]],
        "t": 0.0,
    }


def run(w: dict, n: int, h: float = 1e-3) -> dict[str, float]:
    """``n`` loop steps; CPU seconds by call kind."""
    p, o, c = w["p"], w["o"], w["c"]
    p_in, p_out, o_in, o_out = w["p_in"], w["p_out"], w["o_in"], w["o_out"]
    c_in, c_out = w["c_in"], w["c_out"]
    clock = time.process_time
    t = w["t"]
    cost = {"set_real": 0.0, "do_step": 0.0, "get_real": 0.0}
    tau = c.get_real(c_out)[0]
    for _ in range(n):
        t0 = clock()
        p.set_real(p_in, [tau, 0.0, 0.0])
        t1 = clock()
        p.do_step(t, h)
        t2 = clock()
        y = p.get_real(p_out)
        t3 = clock()
        o.set_real(o_in, [y[0], y[1], y[3], tau])
        t4 = clock()
        o.do_step(t, h)
        t5 = clock()
        d = o.get_real(o_out)
        t6 = clock()
        c.set_real(c_in, [y[0], y[1], y[3], d[0], d[1]])
        t7 = clock()
        c.do_step(t, h)
        t8 = clock()
        tau = c.get_real(c_out)[0]
        t9 = clock()
        cost["set_real"] += (t1 - t0) + (t4 - t3) + (t7 - t6)
        cost["do_step"] += (t2 - t1) + (t5 - t4) + (t8 - t7)
        cost["get_real"] += (t3 - t2) + (t6 - t5) + (t9 - t8)
        t += h
    w["t"] = t
    return cost


def loop_cpu(w: dict, n: int, h: float = 1e-3) -> float:
    """CPU microseconds per loop step of ``n`` steps without the per-call clocks."""
    p, o, c = w["p"], w["o"], w["c"]
    p_in, p_out, o_in, o_out = w["p_in"], w["p_out"], w["o_in"], w["o_out"]
    c_in, c_out = w["c_in"], w["c_out"]
    t = w["t"]
    tau = c.get_real(c_out)[0]
    c0 = time.process_time()
    for _ in range(n):
        p.set_real(p_in, [tau, 0.0, 0.0])
        p.do_step(t, h)
        y = p.get_real(p_out)
        o.set_real(o_in, [y[0], y[1], y[3], tau])
        o.do_step(t, h)
        d = o.get_real(o_out)
        c.set_real(c_in, [y[0], y[1], y[3], d[0], d[1]])
        c.do_step(t, h)
        tau = c.get_real(c_out)[0]
        t += h
    w["t"] = t
    return 1e6 * (time.process_time() - c0) / n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="iwip_slave_calls_") as tmp:
        wired = {d: wire(d, Path(tmp)) for d in a.dirs}
        loops = {d: [] for d in a.dirs}
        calls = {d: {k: [] for k in ("set_real", "do_step", "get_real")} for d in a.dirs}
        for w in wired.values():
            loop_cpu(w, 1000)  # warm up
        for _ in range(a.rounds):
            for d, w in wired.items():
                loops[d].append(loop_cpu(w, a.steps))
                for k, v in run(w, a.steps // 4).items():
                    calls[d][k].append(1e6 * v / (3 * (a.steps // 4)))
        for d in a.dirs:
            lp = loops[d]
            per = ", ".join(
                f"{k} {min(v):.2f}/{statistics.median(v):.2f}" for k, v in calls[d].items()
            )
            print(
                f"{d}: {min(lp):.1f} us CPU per loop step (best of {a.rounds}; median "
                f"{statistics.median(lp):.1f}); per call best/median us: {per}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
