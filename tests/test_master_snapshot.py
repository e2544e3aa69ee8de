"""Saving a running system and continuing from it (issue 23 item 4;
:mod:`iwip_fmu.orchestration.master.snapshot`).

A run branched from a snapshot at ``t`` gives the ``results.csv`` and ``metrics.json`` of the
same scenario run from zero, byte for byte, at several ``t``, with pushes and parameter
changes after ``t`` that the saved run did not have, in FMI 2.0 and 3.0, with both steppers,
kept or streamed rows; a scenario that differs before ``t`` is refused naming what differs;
:class:`Branches` (the studies' path) gives the results of runs from zero.
"""

from __future__ import annotations

import ctypes
import importlib
import pickle
import re
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fmi3_helpers import fmi3_fmus
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from iwip_fmu.export import lqr
from iwip_fmu.orchestration.master import CosimError, Master
from iwip_fmu.orchestration.master.snapshot import (
    SnapshotError,
    SystemSnapshot,
    branches_of,
    resume,
    save_run,
)
from iwip_fmu.orchestration.scenario import Scenario
from iwip_fmu.orchestration.studies.compare.cases import Case
from iwip_fmu.orchestration.studies.compare.runner import Runner, bisect_push

pytestmark = pytest.mark.integration

STOP = 1.5
#: noise, delay and quantisation on; a parameter change and a push before every snapshot time
BASE = {
    "simulation": {"stop_time": STOP, "step": 1e-3, "scheme": "gauss-seidel"},
    "plant": {
        "theta1_0": 0.05,
        "noise_std": 0.003,
        "seed": 5,
        "delay_steps": 3,
        "encoder_cpr": 4096,
    },
    "controller": {"preset": "paper-torque", "use_observer": True},
    "pulse": [{"target": "plant.d1", "start": 0.1, "duration": 0.05, "magnitude": 0.4}],
    "change": [{"time": 0.2, "target": "plant.d2", "value": 0.01}],
}
#: pushes and a change after every snapshot time (the branches)
TAILS = (
    {"pulse": [{"target": "plant.d1", "start": 0.9, "duration": 0.05, "magnitude": 1.5}]},
    {
        "pulse": [{"target": "plant.d1", "start": 0.6, "duration": 0.3, "magnitude": -0.8}],
        "change": [{"time": 1.0, "target": "plant.d2", "value": -0.02}],
    },
)
TIMES = (0.3, 0.6, 0.85)


def scenario(
    master: Master, tail: dict | None = None, name: str = "s", plant: dict | None = None, **sim
) -> Scenario:
    d = {k: (dict(v) if isinstance(v, dict) else list(v)) for k, v in BASE.items()}
    d["simulation"].update(sim)
    d["plant"].update(plant or {})
    for k, v in (tail or {}).items():
        d[k] = d[k] + v
    return Scenario.from_dict(d, source=f"{name}.toml", interface=master.interface())


@pytest.fixture(scope="module")
def master(fmu_dir):
    with Master(fmu_dir=fmu_dir) as m:
        yield m


@pytest.fixture(scope="module")
def master3():
    f3 = fmi3_fmus()
    with Master(fmu_dir=next(iter(f3.values())).parent) as m:
        yield m


def _files(d) -> tuple[bytes, bytes]:
    return (d / "results.csv").read_bytes(), (d / "metrics.json").read_bytes()


def _check_branches(m: Master, tmp_path, stepper: str, **options) -> None:
    """Branch the base run at every time of TIMES with every tail; compare with runs from zero."""
    base = scenario(m)
    r0, snaps = save_run(m, base, TIMES, tmp_path / "base", stepper=stepper, figure=False)
    assert [s.step for s in snaps] == [round(t / 1e-3) for t in TIMES]
    assert _files(tmp_path / "base") == _files(_zero(m, base, tmp_path / "z", stepper))
    for i, tail in enumerate(TAILS):
        sc = scenario(m, tail, name=f"tail{i}")
        want = _files(_zero(m, sc, tmp_path / f"zero{i}", stepper, **options))
        assert want[0] != _files(tmp_path / "base")[0]  # the tail changes the run
        first = min(p["start"] for p in tail["pulse"])
        for snap in snaps:
            out = tmp_path / f"b{i}_{snap.step}"
            if snap.time > first:  # the tail's push is before the snapshot: refused
                with pytest.raises(SnapshotError, match="its pulses before that time differ"):
                    resume(m, snap, sc, out, stepper=stepper, figure=False, **options)
                continue
            resume(m, snap, sc, out, stepper=stepper, figure=False, **options)  # at `first`: ok
            assert _files(out) == want, (i, snap.time)


def _zero(m: Master, sc: Scenario, out, stepper: str, **options):
    m.run(sc, out, stepper=stepper, figure=False, **options)
    return out


@pytest.mark.parametrize("stepper", ["native", "python"])
def test_a_branched_run_equals_the_run_from_zero_byte_for_byte(master, tmp_path, stepper):
    _check_branches(master, tmp_path, stepper)


@pytest.mark.parametrize("keep, chunk", [(False, 50), (False, 64), (True, 50)])
def test_the_saved_rows_replay_through_the_same_flushes(master, tmp_path, keep, chunk):
    # flushes before and after every snapshot (50: every snapshot step is a flush point);
    # streamed (keep False): the metrics summed chunk by chunk
    _check_branches(master, tmp_path, "native", keep_results=keep, chunk=chunk)


def test_fmi3_branches_equal_the_run_from_zero(master3, tmp_path):
    _check_branches(master3, tmp_path, "native")


def test_a_snapshot_is_plain_data_and_continues_in_another_master(master, fmu_dir, tmp_path):
    base = scenario(master)
    _, (snap,) = save_run(master, base, [0.5], tmp_path / "a", figure=False)
    copy = pickle.loads(pickle.dumps(snap))
    assert isinstance(copy, SystemSnapshot) and copy.nbytes > copy.rows.nbytes
    sc = scenario(master, TAILS[0])
    with Master(fmu_dir=fmu_dir) as other:  # other instances of the same FMUs
        resume(other, copy, sc, tmp_path / "b", figure=False)
    master.run(sc, tmp_path / "z", figure=False)
    assert _files(tmp_path / "b") == _files(tmp_path / "z")


def test_a_scenario_that_differs_before_the_snapshot_is_refused(master, tmp_path):
    _, (snap,) = save_run(master, scenario(master), [0.5], None, figure=False)
    early = {"pulse": [{"target": "plant.d1", "start": 0.4, "duration": 0.05, "magnitude": 1.0}]}
    cases = {
        "pulses": scenario(master, early),
        "start values": scenario(master, plant={"seed": 6}),
        "stop time": scenario(master, stop_time=STOP + 0.5),
    }
    for what, sc in cases.items():
        with pytest.raises(SnapshotError, match=f"its .*{what}.* before that time differ"):
            resume(master, snap, sc, None, figure=False)


def test_saving_needs_the_rows_and_a_time_inside_the_run(master, tmp_path):
    sc = scenario(master)
    with pytest.raises(SnapshotError, match="rows in memory"):
        save_run(master, sc, [0.5], tmp_path / "a", keep_results=False, figure=False)
    for t in (0.0, STOP, STOP + 1):
        with pytest.raises(SnapshotError, match="0 < k < 1500"):
            save_run(master, sc, [t], None, figure=False)
    with pytest.raises(TypeError, match="unexpected run option 'colour'"):
        save_run(master, sc, [0.5], None, colour=1)


def test_an_altered_state_is_refused_naming_the_call(master, tmp_path):
    _, (snap,) = save_run(master, scenario(master), [0.5], None, figure=False)
    blob = bytearray(snap.states["plant"])
    blob[-1] ^= 0xFF
    bad = replace(snap, states={**snap.states, "plant": bytes(blob)})
    with pytest.raises(CosimError, match=r"plant: fmi2DeSerializeFMUstate failed at t = 0\.500 s"):
        resume(master, bad, scenario(master), None, figure=False)
    # the master runs on (the refused instance is freed, the others reused)
    r = master.run(scenario(master), None, figure=False)
    assert r.results["time"][-1] == pytest.approx(STOP)


def test_branches_give_the_bisection_of_runs_from_zero(master, fmu_dir):
    """The compare study's path: every probe after the first continues the snapshot at the push."""
    with Master(fmu_dir=fmu_dir) as other:
        branches_of(other).enabled = False  # every probe from zero
        b = branches_of(master)
        n0, s0 = b.n_resumed, b.steps_skipped
        base = Case("paper-torque", True, (1.0,), stop_time=2.0)
        got = bisect_push(Runner(master=master), "paper-torque", "DO-STW", 3, base=base)
        want = bisect_push(Runner(master=other), "paper-torque", "DO-STW", 3, base=base)
        assert branches_of(other).n_resumed == 0
    assert repr(got) == repr(want)
    assert b.n_resumed - n0 == len(got["tried"]) - 1 >= 4
    assert b.steps_skipped - s0 == 1000 * (b.n_resumed - n0)


def test_a_master_state_continues_in_fmpy(master, fmu_dir, tmp_path):
    """Item 5: a state the master saved continues in fmpy's FMU2Slave with the same outputs."""
    sc = scenario(master, TAILS[0])
    r, (snap,) = save_run(master, sc, [0.5], None, figure=False)
    path = fmu_dir / "IWIPPlant.fmu"
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(str(path)),
        modelIdentifier=md.coSimulation.modelIdentifier,
    )
    f.instantiate()
    try:
        f.setFMUstate(f.deSerializeFMUstate(snap.states["plant"]))
        col = {c: i for i, c in enumerate(master.columns(sc))}
        rows = np.column_stack([r.results[c] for c in master.columns(sc)])
        ins = [v.name for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
        src = [col[master.sources.get(f"plant.{x}", f"plant.{x}")] for x in ins]
        outs = [c for c in col if c.startswith("plant.") and c.partition(".")[2] not in ins]
        assert len(outs) >= 3
        for k in range(snap.step, snap.step + 300):  # plant first (Gauss-Seidel): inputs of row k
            f.setReal([vr[x] for x in ins], [float(rows[k, j]) for j in src])
            f.doStep(k * 1e-3, 1e-3)
            got = f.getReal([vr[c.partition(".")[2]] for c in outs])
            assert got == [float(rows[k + 1, col[c]]) for c in outs], k
    finally:
        f.terminate()
        f.freeInstance()


def test_state_handles_round_trip_through_the_instance_api(master):
    master.run(scenario(master), None, figure=False)
    inst = master.pool["plant"]
    inst.reset()
    st = ctypes.c_void_p()
    assert inst.get_state(st) == 0 and st.value
    status, blob = inst.serialize_state(st)
    assert status == 0 and len(blob) > 0
    st2 = ctypes.c_void_p()
    assert inst.deserialize_state(blob, st2) == 0 and inst.set_state(st2) == 0
    assert inst.free_state(st) == 0 and inst.free_state(st2) == 0 and not st.value
    assert inst.free_state(ctypes.c_void_p()) == 0


def test_a_system_with_a_stateless_fmu_runs_from_zero(fmu_dir, tmp_path):
    """The LQR controller (plain C) declares no FMU state: saving is refused naming it, the
    studies' Branches run every case from zero (the LQR column of compare, lqr_push_map)."""
    d = tmp_path / "fmus"
    d.mkdir()
    for f in Path(fmu_dir).glob("*.fmu"):
        shutil.copyfile(f, d / f.name)
    lqr.build_lqr(d, "2")
    ssd = Path(lqr.__file__).resolve().parents[3] / "orchestration" / "SystemStructure_lqr.ssd"
    with Master(ssd, d) as m:
        sc = Scenario.from_dict(
            {"simulation": {"stop_time": 0.5}, "pulse": BASE["pulse"]},
            source="lqr.toml",
            interface=m.interface(),
        )
        with pytest.raises(SnapshotError, match=r"'controller' \(LQRController.fmu\) does not"):
            save_run(m, sc, [0.2], None, figure=False)
        b = branches_of(m)
        r1, r2 = b.run(sc, figure=False), b.run(sc, figure=False)
        assert b.n_resumed == 0 and not b.snapshots
        assert np.array_equal(r1.results["plant.theta1"], r2.results["plant.theta1"])


#: the third-party co-simulation hosts reachable here:
#: (module, its C library, C API prefix, Python module, class)
HOSTS = (
    ("libcosimpy", "libcosimc/libcosimc.so", "cosim_", "CosimExecution", "CosimExecution"),
    ("ecospy", "binaries/libecosc.so", "ecos_", "EcosSimulation", "EcosSimulation"),
)


@pytest.mark.interop
@pytest.mark.parametrize("module, lib, prefix, pymod, cls", HOSTS, ids=[h[0] for h in HOSTS])
def test_the_third_party_hosts_offer_no_state_save_and_restore(module, lib, prefix, pymod, cls):
    """Item 5: libcosimpy 0.0.6 (libcosimc 0.11.2) and ecospy 0.7.2 expose no FMU-state or
    execution-state save/restore (libcosim's C++ execution::export_current_state/import_state
    and ecos's model_instance::get_state/set_state are not in their C APIs). If a version adds
    it, this fails: then test the round trip through it."""
    mod = importlib.import_module(module)
    so = Path(mod.__file__).parent / lib
    names = {
        m.group()[:-1].decode()
        for m in re.finditer(
            rb"(?<![A-Za-z0-9_])" + prefix.encode() + rb"[a-z_]*\x00", so.read_bytes()
        )
    }
    assert len(names) > 40  # the C API was read
    words = re.compile("state|snapshot|save|restore|serializ")
    assert not [n for n in names if words.search(n)]
    api = importlib.import_module(f"{module}.{pymod}")
    assert not [a for a in dir(getattr(api, cls)) if words.search(a.lower()) and a[0] != "_"]
