"""Real-time pacing benchmark: the closed loop at 1 kHz against the virtual bench in real-time mode.

The bench (``iwip-fmu bench``, a subprocess on 127.0.0.1) runs the plant on its own 1 kHz
clock; this process paces the loop with :class:`iwip_fmu.orchestration.pacing.Pacer` (absolute
deadlines ``t0 + k h / rtf``) and each step sends the torque through the HardwareGateway FMU
(``--via fmu``, default) or the bare :class:`GatewayClient` (``--via client``), then runs the
core observer and STW controller on the returned measurement (Gauss-Seidel order).

Prints the pacer's lateness statistics (mean, p99, max, missed deadlines, % met), the
gateway's view (stale replies, data age) and the bench's counts (late ticks, watchdog).

``--via master``: the paper scenario (``--scenario``, default ``paper_dostw``) through the
fmpy master itself (:class:`iwip_fmu.orchestration.Master` with ``pacer=Pacer(h, rtf)``), the plant
swapped for the HardwareGateway FMU in a copy of the SSD (the one ``source`` attribute, as in
``tests/test_gateway_master.py``), the observer and controller FMUs, ``results.csv`` written
as the run goes; the bench in real-time mode. ``--duration`` shortens the scenario.

    python benchmarks/realtime_pacing.py                 # 30 s, 1 kHz, via the FMU
    python benchmarks/realtime_pacing.py --duration 5 --via client
    python benchmarks/realtime_pacing.py --via master    # the paper scenario in the master
    python benchmarks/realtime_pacing.py --via client --bench both   # Python bench, then the C bench
"""

from __future__ import annotations

import argparse
import gc
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "src"), str(ROOT)]

from iwip_fmu.gateway import protocol as P  # noqa: E402
from iwip_fmu.gateway.benchproc import BenchProcess  # noqa: E402
from iwip_fmu.gateway.client import GatewayClient  # noqa: E402
from iwip_fmu.model.controller import PRESETS, ControllerConfig, STWController  # noqa: E402
from iwip_fmu.model.observer import DisturbanceObserver, ObserverConfig  # noqa: E402
from iwip_fmu.orchestration.pacing import Pacer, set_realtime_priority  # noqa: E402


class ClientPlant:
    def __init__(self, port, key_file, x0, stale_after):
        self.c = GatewayClient(
            "127.0.0.1",
            port,
            P.load_key(key_file),
            mode=P.Mode.REALTIME,
            step_timeout=1.0,
            stale_after=stale_after,
            config={"theta1_0": x0[0]},
        )
        ack = self.c.connect()
        self.y0 = ack.y0

    def step(self, t, h, tau):
        m = self.c.step(t, h, tau)
        return (m.theta1, m.dtheta1, m.theta2, m.dtheta2), m.status, m.data_age

    def close(self):
        counters = dict(self.c.counters)
        self.c.close()
        return counters


class FmuPlant:
    def __init__(self, port, key_file, x0, stale_after):
        from iwip_fmu.export.builder import build_fmu
        from iwip_fmu.host.fmu import open_slave

        self.tmp = tempfile.TemporaryDirectory(prefix="rt_bench_")
        fmu = build_fmu(
            "HardwareGateway", ROOT / "fmus" / "hardware_gateway.py", Path(self.tmp.name)
        )
        self.s = open_slave(fmu, "plant")
        f, vr = self.s.fmu, self.s.vr
        f.setString([vr["key_file"]], [str(key_file)])
        self.s.initialize(
            0.0, port=port, mode=1, theta1_0=x0[0], step_timeout=1.0, stale_after=stale_after
        )
        self.vr_out = [vr[n] for n in ("theta1", "dtheta1", "theta2", "dtheta2", "data_age")]
        self.vr_tau, self.vr_status = [vr["tau"]], [vr["status"]]
        self.f = f
        self.y0 = tuple(f.getReal(self.vr_out[:4]))

    def step(self, t, h, tau):
        f = self.f
        f.setReal(self.vr_tau, [tau])
        f.doStep(t, h)
        *y, age = f.getReal(self.vr_out)
        return tuple(y), f.getInteger(self.vr_status)[0], age

    def close(self):
        from iwip_fmu.host.fmu import close_slave

        close_slave(self.s)
        self.tmp.cleanup()
        return {}


def run_master(args, key_file: Path, tmp: Path, bench_cls=BenchProcess) -> int:
    """The scenario through the fmpy master, plant = HardwareGateway + the bench in real-time mode."""
    import dataclasses

    from iwip_fmu.export.builder import build_fmu, build_fmus
    from iwip_fmu.orchestration.master import Master
    from iwip_fmu.orchestration.pacing import Pacer
    from iwip_fmu.orchestration.scenario import load_scenario

    d = tmp / "fmus"
    built = build_fmus(d)
    if "HardwareGateway" not in built:
        build_fmu("HardwareGateway", ROOT / "fmus" / "hardware_gateway.py", d)
    ssd = ROOT / "orchestration" / "SystemStructure.ssd"
    old = 'name="plant" type="application/x-fmu-sharedlibrary" source="resources/IWIPPlant.fmu"'
    text = ssd.read_text()
    if text.count(old) != 1:
        raise SystemExit(f"{ssd}: cannot find the plant component to swap")
    (d / "gateway.ssd").write_text(
        text.replace(old, old.replace("IWIPPlant.fmu", "HardwareGateway.fmu"))
    )
    sc = load_scenario(args.scenario)
    h = sc.step
    if args.duration < sc.stop_time:
        n = round(args.duration / h)
        sc = dataclasses.replace(
            sc, stop_time=n * h, pulses=tuple(p for p in sc.pulses if p.start <= n * h)
        )
    if abs(h - args.step) > 1e-12:
        print(f"note: the scenario's step {h} s is used (not --step)", file=sys.stderr)
    m = Master(d / "gateway.ssd", d)
    bench_args = ["--mode", "realtime", "--period", str(h * 1e3 / args.rtf)]
    if args.rt_priority > 0:
        bench_args += ["--rt-priority", str(args.rt_priority)]
    with bench_cls(key_file, *bench_args) as bench:
        sv = {c: dict(v) for c, v in sc.start_values.items()}
        sv.setdefault("plant", {}).update(
            key_file=str(key_file),
            port=bench.port,
            mode=1,
            step_timeout=1.0,
            stale_after=args.stale_after * 1e-3,
        )
        run_sc = dataclasses.replace(sc, start_values=sv)
        fifo = set_realtime_priority(args.rt_priority)
        pacer = Pacer(h, rtf=args.rtf)
        gc.collect()
        gc.freeze()
        gc.disable()
        t0 = time.perf_counter()
        try:
            res = m.run(run_sc, out_dir=tmp / "out", figure=False, pacer=pacer)
        finally:
            gc.enable()
        wall = time.perf_counter() - t0
        counts = bench.stop()
    m.close()
    st = pacer.stats()
    n = res.n_steps
    half = sum(1 for x in pacer.lateness if x <= 0.5 * h / args.rtf) / max(1, len(pacer.lateness))
    th = res.results["plant.theta1"]
    out = {
        "via": "master",
        "scenario": sc.name,
        "sched_fifo": fifo,
        "steps": n,
        "step_s": h,
        "rtf": args.rtf,
        "wall_s": wall,
        "loop_s": res.wall_time,
        "loop_cpu_s": res.cpu_time,
        "pacing": st.as_dict(),
        "met_within_half_step": half,
        "final_theta1": float(th[-1]),
        "bench": {
            k: counts.get(k, 0)
            for k in (
                "rt.ticks",
                "rt.late_ticks",
                "safety.watchdog_trips",
                "accepted.COMMAND",
                "rejected",
            )
        },
    }
    print(
        f"real-time loop via the master ({sc.name}, HardwareGateway + bench, observer and controller FMUs): "
        f"{n} steps of {h * 1e3:g} ms at RTF {args.rtf:g} in {res.wall_time:.3f} s wall "
        f"(CPU {res.cpu_time:.3f} s; SCHED_FIFO {'on' if fifo else 'off'})"
    )
    print(f"pacing: {st}")
    print(f"deadlines met within half a step ({0.5e6 * h / args.rtf:.0f} us): {100.0 * half:.2f} %")
    print(f"metrics.json pacing: {res.metrics.get('pacing')}")
    print(f"bench: {out['bench']}")
    print(
        f"final theta1 = {th[-1]:.3e} rad ({'upright' if res.metrics.get('upright') else 'NOT upright'})"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--duration", type=float, default=30.0, help="simulated (= wall at RTF 1) time [s]"
    )
    ap.add_argument(
        "--step", type=float, default=1e-3, help="communication step [s] (1 ms = 1 kHz)"
    )
    ap.add_argument("--rtf", type=float, default=1.0, help="target real-time factor")
    ap.add_argument("--via", choices=("fmu", "client", "master"), default="fmu")
    ap.add_argument("--scenario", default="paper_dostw", help="scenario of --via master")
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=10,
        help="SCHED_FIFO priority for the loop and the bench (best effort; 0 = normal scheduling)",
    )
    ap.add_argument(
        "--stale-after", type=float, default=1.5, help="gateway stale threshold and reply wait [ms]"
    )
    ap.add_argument(
        "--bench",
        choices=("python", "c", "both"),
        default="python",
        help="bench implementation: iwip-fmu bench, the C bench (firmware/, built with make), or both "
        "one after the other in this run, with a comparison table",
    )
    ap.add_argument("--json", default=None, help="also write the numbers as JSON here")
    args = ap.parse_args(argv)

    tmp = tempfile.TemporaryDirectory(prefix="rt_key_")
    key_file = P.write_key(Path(tmp.name) / "bench.key")
    benches = {"python": BenchProcess}
    if args.bench in ("c", "both"):
        sys.path.insert(0, str(ROOT / "firmware" / "tests"))
        from cbench import build, c_bench_class

        benches["c"] = c_bench_class(build())
    names = ["python", "c"] if args.bench == "both" else [args.bench]
    if args.via == "master":
        rc = 0
        for name in names:
            print(f"[{name} bench]")
            rc |= run_master(args, key_file, Path(tmp.name) / name, benches[name])
        return rc
    outs = [run_loop(args, key_file, benches[name], name) for name in names]
    if len(outs) > 1:
        print_table(outs)
    if args.json:
        Path(args.json).write_text(json.dumps(outs[0] if len(outs) == 1 else outs, indent=2) + "\n")
    return 0


def process_cpu_s(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far [s] (Linux /proc; NaN elsewhere)."""
    import os

    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def print_table(outs: list[dict]) -> None:
    """The benches side by side (one run of this script, the same loop, machine and settings)."""
    tol = outs[0]["pacing"]["tolerance_s"]
    print(
        f"\n| Bench | Deadlines met (<= {1e6 * tol:.0f} us late) | within half a step | lateness mean / p99 / max "
        f"[us] | stale steps | data age median / p99 [us] | bench late ticks | bench CPU [% of one core] | "
        f"work per step median [us] |"
    )
    print("|---|---:|---:|---|---:|---|---:|---:|---:|")
    for o in outs:
        pc = o["pacing"]
        print(
            f"| {o['bench_impl']} | {100.0 * pc['met_fraction']:.2f} % | {100.0 * o['met_within_half_step']:.2f} % | "
            f"{1e6 * pc['mean_s']:.0f} / {1e6 * pc['p99_s']:.0f} / {1e6 * pc['max_s']:.0f} | "
            f"{o['stale_steps']} ({100.0 * o['stale_steps'] / max(1, o['steps']):.2f} %) | "
            f"{o['data_age_us']['median']:.0f} / {o['data_age_us']['p99']:.0f} | {o['bench']['rt.late_ticks']} | "
            f"{100.0 * o['bench_cpu_s'] / o['wall_s']:.1f} | "
            f"{o['work_per_step_us']['median']:.0f} |"
        )


def run_loop(args, key_file: Path, bench_cls, name: str) -> dict:
    """The paced closed loop against one bench implementation (``bench_cls``: a ``BenchProcess`` class)."""
    h, n = args.step, round(args.duration / args.step)
    x0 = (0.05, 0.0, 0.0, 0.0)
    ctrl = STWController(ControllerConfig(gains=PRESETS["paper-torque"], use_observer=True))
    obs = DisturbanceObserver(ObserverConfig())
    bench_args = ["--mode", "realtime", "--period", str(args.step * 1e3 / args.rtf)]
    if args.rt_priority > 0:
        bench_args += ["--rt-priority", str(args.rt_priority)]
    with bench_cls(key_file, *bench_args) as bench:
        plant = (FmuPlant if args.via == "fmu" else ClientPlant)(
            bench.port, key_file, x0, args.stale_after * 1e-3
        )
        fifo = set_realtime_priority(args.rt_priority)
        gc.collect()
        gc.freeze()
        gc.disable()
        y = plant.y0
        obs.reset(y[1], y[3])
        tau = ctrl.step(y[0], y[1], y[3], 0.0, 0.0, h)
        pacer = Pacer(h, rtf=args.rtf)
        ages, stale, work = [], 0, []
        t_start = time.perf_counter()
        for k in range(n):
            pacer.wait(k)
            w0 = time.perf_counter()
            y, status, age = plant.step(k * h, h, tau)
            dh = obs.step(y[0], y[1], y[3], tau, h)
            tau = ctrl.step(y[0], y[1], y[3], dh[0], dh[1], h)
            work.append(time.perf_counter() - w0)
            ages.append(age)
            stale += bool(status & P.Status.STALE)
        wall = time.perf_counter() - t_start
        gc.enable()
        client_counts = plant.close()
        bench_cpu = process_cpu_s(bench.proc.pid)
        counts = bench.stop()
    st = pacer.stats()
    ages.sort()
    work.sort()
    out = {
        "via": args.via,
        "bench_impl": name,
        "sched_fifo": fifo,
        "steps": n,
        "step_s": h,
        "rtf": args.rtf,
        "wall_s": wall,
        "pacing": st.as_dict(),
        "met_within_half_step": sum(1 for x in pacer.lateness if x <= 0.5 * h / args.rtf)
        / max(1, n),
        "work_per_step_us": {
            "median": 1e6 * statistics.median(work),
            "p99": 1e6 * work[int(0.99 * (n - 1))],
            "max": 1e6 * work[-1],
        },
        "data_age_us": {
            "median": 1e6 * statistics.median(ages),
            "p99": 1e6 * ages[int(0.99 * (n - 1))],
            "max": 1e6 * ages[-1],
        },
        "stale_steps": stale,
        "final_theta1": y[0],
        "bench_cpu_s": bench_cpu,
        "bench": {
            k: counts.get(k, 0)
            for k in (
                "rt.ticks",
                "rt.late_ticks",
                "safety.watchdog_trips",
                "accepted.COMMAND",
                "rejected",
            )
        },
        "client": {k: v for k, v in client_counts.items() if k.startswith(("rt.", "rejected"))},
    }
    print(
        f"[{name} bench] real-time loop via {args.via}: {n} steps of {h * 1e3:g} ms at RTF {args.rtf:g} in {wall:.3f} s wall"
        f" (SCHED_FIFO {'on' if fifo else 'off'})"
    )
    print(f"pacing: {st}")
    half = sum(1 for x in pacer.lateness if x <= 0.5 * h / args.rtf) / max(1, len(pacer.lateness))
    print(f"deadlines met within half a step ({0.5e6 * h / args.rtf:.0f} us): {100.0 * half:.2f} %")
    print(
        f"work per step: median {out['work_per_step_us']['median']:.0f} us, p99 {out['work_per_step_us']['p99']:.0f} us, "
        f"max {out['work_per_step_us']['max']:.0f} us"
    )
    print(
        f"data age: median {out['data_age_us']['median']:.0f} us, p99 {out['data_age_us']['p99']:.0f} us, "
        f"max {out['data_age_us']['max']:.0f} us; stale steps {stale} ({100.0 * stale / n:.2f} %)"
    )
    print(f"bench: {out['bench']}")
    print(f"final theta1 = {y[0]:.3e} rad")
    return out


if __name__ == "__main__":
    sys.exit(main())
