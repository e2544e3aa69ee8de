"""Campaigns on Dask (issue 7): the smoke campaign (20 short cases) on a local cluster of 2
worker processes: every case present, identical to the same cases run serially in this
process, a resumed run (journal entries deleted, a run stopped after N cases, a SIGINT'd
CLI run, a killed worker) runs only the missing cases, a failing case is a row with its
error; campaign validation errors name the file, the key and what was expected.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")
distributed = pytest.importorskip("distributed")

from iwip_fmu.orchestration.studies.sweep import (CampaignError, campaign_from_dict, journal_path, largest_recoverable,  # noqa: E402
                                 load_campaign, read_journal, recoverable_push, run_campaign)

pytestmark = pytest.mark.integration

SMOKE = "smoke"
VOLATILE = ["wall_time", "cpu_time"]  # the only columns allowed to differ between runs


@pytest.fixture(scope="module")
def client():
    """A local Dask cluster of 2 single-threaded worker processes, shared by the module."""
    import logging

    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                           silence_logs=logging.ERROR)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def campaign(fmu_dir):
    return load_campaign(SMOKE, fmu_dir=fmu_dir)


@pytest.fixture(scope="module")
def dask_run(tmp_path_factory, campaign, client, fmu_dir):
    out = tmp_path_factory.mktemp("sweep") / "dask"
    return run_campaign(campaign, out, client=client, fmu_dir=fmu_dir)


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory, campaign, fmu_dir):
    out = tmp_path_factory.mktemp("sweep") / "serial"
    return run_campaign(campaign, out, workers=0, fmu_dir=fmu_dir, figures=False)


def _same(a, b):
    pd.testing.assert_frame_equal(a.drop(columns=VOLATILE).reset_index(drop=True),
                                  b.drop(columns=VOLATILE).reset_index(drop=True))


def test_every_case_present_and_both_workers_used(dask_run, campaign):
    df = dask_run.table
    assert campaign.n_cases == 20
    assert list(df["case"]) == list(range(20))
    assert sorted(dask_run.ran) == list(range(20)) and dask_run.skipped == [] and dask_run.complete
    assert (df["status"] == "ok").all(), df.loc[df["status"] != "ok", "error"].tolist()
    # both outcomes occur: the grid spans recoverable and toppling pushes
    assert df["success"].any() and not df["success"].all()
    workers = {json.loads(journal_path(dask_run.out_dir, c).read_text())["worker"] for c in range(20)}
    assert len(workers) == 2, workers
    # the table on disk is the table returned; CSV has the same rows
    _same(pd.read_parquet(dask_run.out_dir / "results.parquet"), df)
    assert len(pd.read_csv(dask_run.out_dir / "results.csv")) == 20
    for name in ("success_vs_axes.png", "largest_push.png", "summary.json", "campaign.json"):
        assert (dask_run.out_dir / name).stat().st_size > 0
    summary = json.loads((dask_run.out_dir / "summary.json").read_text())
    assert summary["complete"] and set(summary["schemes"]) == {"STW", "DO-STW"}


def test_identical_to_serial_in_process(dask_run, serial_run):
    _same(dask_run.table, serial_run.table)


def test_cases_deterministic_and_paired(campaign):
    a, b = campaign.cases(), campaign.cases()
    assert [(c.case, c.seed, c.inputs, c.key) for c in a] == [(c.case, c.seed, c.inputs, c.key) for c in b]
    for stw, do in zip(a[0::2], a[1::2]):  # both schemes of a point: same draws and noise seed
        assert (stw.scheme, do.scheme) == ("STW", "DO-STW")
        assert stw.inputs == do.inputs and stw.seed == do.seed
        assert stw.scenario.value("plant", "seed") == stw.seed
        assert stw.scenario.value("controller", "use_observer") is False
        assert do.scenario.value("controller", "use_observer") is True
    assert len({c.seed for c in a}) == 10  # one seed per point


def test_resume_runs_only_missing_cases(tmp_path, dask_run, campaign, client, fmu_dir):
    out = tmp_path / "resume"
    shutil.copytree(dask_run.out_dir, out)
    lost = [3, 8, 17]
    for c in lost:
        journal_path(out, c).unlink()
    (out / "journal" / "case-000005.json").write_text('{"key": "trunc')  # a torn entry reruns too
    res = run_campaign(campaign, out, client=client, fmu_dir=fmu_dir, figures=False)
    assert sorted(res.ran) == sorted(lost + [5])
    assert sorted(res.skipped) == sorted(set(range(20)) - set(lost) - {5})
    _same(res.table, dask_run.table)
    # nothing left: a further run runs nothing
    again = run_campaign(campaign, out, client=client, fmu_dir=fmu_dir, figures=False)
    assert again.ran == [] and len(again.skipped) == 20


def test_stop_after_n_then_resume(tmp_path, dask_run, campaign, client, fmu_dir):
    out = tmp_path / "limit"
    first = run_campaign(campaign, out, client=client, fmu_dir=fmu_dir, limit=7, figures=False)
    assert len(first.ran) == 7 and len(first.missing) == 13 and not first.complete
    assert len(first.table) == 7
    second = run_campaign(campaign, out, client=client, fmu_dir=fmu_dir, figures=False)
    assert sorted(second.ran) == sorted(set(range(20)) - set(first.ran))
    assert sorted(second.skipped) == sorted(first.ran)
    _same(second.table, dask_run.table)


def test_killed_worker_loses_no_case(tmp_path, dask_run, campaign, client, fmu_dir):
    out = tmp_path / "killed"
    pids = list(client.run(os.getpid).values())
    killed = []

    def kill_one(row):
        if not killed:
            os.kill(pids[0], signal.SIGKILL)  # a worker dies mid-campaign; the nanny restarts it
            killed.append(pids[0])

    res = run_campaign(campaign, out, client=client, fmu_dir=fmu_dir, figures=False, on_result=kill_one)
    assert killed and res.complete
    _same(res.table, dask_run.table)
    client.wait_for_workers(2, timeout=60)


def test_sigint_cli_then_resume(tmp_path, dask_run, campaign, client, fmu_dir):
    """Ctrl-C on ``iwip-fmu sweep``: exit 130, every journal entry readable, the resume runs the rest."""
    out = tmp_path / "sigint"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "iwip_fmu.orchestration.cli", "sweep", SMOKE, "--out", str(out), "--workers", "2",
                          "--fmu-dir", str(fmu_dir), "--no-figures"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=env)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60 and len(list((out / "journal").glob("case-*.json"))) < 4 and p.poll() is None:
        time.sleep(0.05)
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    done = read_journal(out)
    if p.returncode == 0:  # finished before the signal: nothing to resume (slow poll on a loaded machine)
        assert len(done) == 20
    else:
        assert p.returncode == 130, err
        assert "resume" in err
    assert all(e["row"]["status"] == "ok" for e in done.values())
    res = run_campaign(campaign, out, client=client, fmu_dir=fmu_dir, figures=False)
    assert sorted(res.ran) == sorted(set(range(20)) - set(done))
    _same(res.table, dask_run.table)


def test_failing_case_is_a_row(tmp_path, client, fmu_dir):
    d = {"base": "paper_dostw", "seed": 3, "success_hold": 0.2, "scenario": {"simulation": {"stop_time": 0.5}, "pulse": []},
         "axis": [{"name": "controller.k2", "values": [0.15, 0.0]}]}
    camp = campaign_from_dict(d, source=str(tmp_path / "bad.toml"), base_dir=tmp_path, fmu_dir=fmu_dir)
    res = run_campaign(camp, tmp_path / "bad", client=client, fmu_dir=fmu_dir, figures=False)
    df = res.table
    assert list(df["case"]) == [0, 1] and res.complete
    ok, bad = df.iloc[0], df.iloc[1]
    assert ok["status"] == "ok" and bool(ok["success"])
    assert bad["status"] == "failed" and not bool(bad["success"])
    assert "'k2' must be finite and > 0, got 0.0" in bad["error"] and "controller" in bad["error"]
    # failures are finished cases: a resume does not rerun them (unless asked to)
    again = run_campaign(camp, tmp_path / "bad", client=client, fmu_dir=fmu_dir, figures=False)
    assert again.ran == []
    retried = run_campaign(camp, tmp_path / "bad", workers=0, fmu_dir=fmu_dir, figures=False, retry_failed=True)
    assert retried.ran == [1]


@pytest.mark.parametrize("patch, expect", [
    ({"bogus": 1}, "top level: unknown key 'bogus'"),
    ({"base": "no_such_scenario"}, "base: expected a shipped scenario name"),
    ({"axis": [{"name": "plant.mass", "values": [1.0]}]}, "component 'plant' has no variable 'mass'"),
    ({"axis": [{"name": "plant.theta1", "values": [1.0]}]}, "expected a parameter or input"),
    ({"axis": [{"name": "plant.m", "dist": "gauss", "mean": 1.0}]}, "dist: expected one of uniform, normal, choice"),
    ({"axis": [{"name": "plant.m", "dist": "uniform", "low": 2.0, "high": 1.0}], "samples": 2}, "high: expected a number > low"),
    ({"axis": [{"name": "plant.m", "dist": "uniform", "low": 1.0, "high": 2.0}]}, "samples: missing key"),
    ({"axis": [{"name": "plant.m", "values": []}]}, "values: expected a non-empty list"),
    ({"axis": [{"name": "push.3.magnitude", "values": [1.0]}]}, "expects pulse #3, but the scenario (base + [scenario]) has 2"),
    ({"axis": [{"name": "push.start", "values": [0.5, 40.0]}]}, "case 1 (default, push.start = 40): "),
    ({"axis": [{"name": "plant.m", "values": ["heavy"]}]}, "[plant] m: expected a number"),
    ({"scheme": [{"name": "A", "overrides": {"controller.use_observe": True}}]}, "did you mean 'use_observer'"),
    ({"scheme": [{"name": "A"}, {"name": "A"}]}, "expected a unique scheme name"),
    ({"summary": {"versus": ["nope"]}}, "[summary] versus: expected a list of columns"),
    ({"scenario": {"simulation": {"stop_time": 5.0}}}, "[[pulse]] #1 start: expected a time <= stop_time"),
])
def test_validation_errors_name_file_and_key(tmp_path, fmu_dir, patch, expect):
    d = {"base": "paper_dostw", "seed": 1, **patch}
    src = str(tmp_path / "camp.toml")
    with pytest.raises(CampaignError) as ei:
        camp = campaign_from_dict(d, source=src, base_dir=tmp_path, fmu_dir=fmu_dir)
        camp.cases()
    msg = str(ei.value)
    assert msg.startswith(src) and expect in msg, msg


def test_shipped_campaigns_load_with_sane_sizes(fmu_dir):
    sizes = {n: load_campaign(n, fmu_dir=fmu_dir) for n in ("smoke", "gain_map", "dfki_robustness")}
    assert sizes["smoke"].n_cases == 20
    for name, c in sizes.items():
        cases = c.cases()
        assert len(cases) == c.n_cases <= 1000, name
        # 30 s of simulation ~ 1 s of master time: keep every campaign under ~15 min on one core
        assert c.n_cases * cases[0].scenario.stop_time / 30.0 < 900, name
    dfki = sizes["dfki_robustness"]
    rows = [c.row_inputs() for c in dfki.cases()]
    assert all(0.75 <= r["plant.m"] <= 1.25 and 0 <= r["plant.delay_steps"] <= 40 for r in rows)
    assert {s.name for s in dfki.schemes} == {"STW", "DO-STW"}


def test_largest_recoverable_push_definition():
    # successes below the smallest failing push count; a success above a failure does not
    assert largest_recoverable([0.1, 0.2, 0.3, 0.4, 0.5], [True, True, False, True, False]) == (0.2, False)
    assert largest_recoverable([0.1, 0.2], [True, True]) == (0.2, True)
    assert largest_recoverable([0.1, 0.2], [False, True]) == (None, False)
    # recovered in half the cases: isotonic fit of success on push
    assert recoverable_push([0.1, 0.2, 0.3, 0.4, 0.5], [1, 1, 0, 1, 0]) == (0.4, False)
    assert recoverable_push([0.1, 0.2], [1, 1]) == (0.2, True)
    assert recoverable_push([0.1, 0.2], [0, 0]) == (None, False)


def test_targets_presets_relative_and_integers(tmp_path, fmu_dir):
    from iwip_fmu.model.controller import PRESETS
    from iwip_fmu.model.params import DEFAULT

    d = {"base": "paper_dostw", "seed": 5, "samples": 3,
         "overrides": {"plant.tau_max": 5.0, "simulation.stop_time": 25.0},
         "scheme": [{"name": "printed"}, {"name": "levant", "overrides": {"controller.preset": "levant-acceleration"}}],
         "axis": [{"name": "scale", "targets": ["plant.m", "plant.M"], "relative": True, "dist": "uniform", "low": 0.75, "high": 1.25},
                  {"name": "push.2.magnitude", "relative": True, "values": [2.0]},
                  {"name": "plant.delay_steps", "dist": "normal", "mean": 20.0, "std": 10.0, "low": 0.0, "high": 40.0},
                  {"name": "plant.encoder_cpr", "dist": "choice", "values": [0, 4096], "weights": [1, 3]}]}
    camp = campaign_from_dict(d, source=str(tmp_path / "t.toml"), base_dir=tmp_path, fmu_dir=fmu_dir)
    cases = camp.cases()
    assert len(cases) == 6
    for c in cases:
        sc = c.scenario
        f = c.inputs["scale"]
        assert 0.75 <= f <= 1.25
        assert sc.value("plant", "m") == pytest.approx(DEFAULT.m * f) and sc.value("plant", "M") == pytest.approx(DEFAULT.M * f)
        assert [p.magnitude for p in sc.pulses] == [0.5, 1.0]  # only the 2nd push, relative to its 0.5 N.m
        assert isinstance(sc.value("plant", "delay_steps"), int) and 0 <= sc.value("plant", "delay_steps") <= 40
        assert sc.value("plant", "encoder_cpr") in (0, 4096)
        assert sc.value("plant", "tau_max") == 5.0 and sc.stop_time == 25.0
        assert c.inputs["plant.delay_steps"] == sc.value("plant", "delay_steps")  # the column holds the applied integer
        g = PRESETS["paper-torque" if c.scheme == "printed" else "levant-acceleration"]
        assert sc.value("controller", "k1") == g.k1 and sc.value("controller", "k2") == g.k2
    assert cases[0].inputs == cases[1].inputs and cases[0].inputs != cases[2].inputs


def test_case_that_kills_its_worker_is_a_crashed_row_rerun_on_resume(tmp_path, client, fmu_dir):
    """A worker dies while running a case (SIGKILL, allowed-failures = 0): the case is a row with
    status 'crashed' and a KilledWorker error, counted missing; the resume reruns exactly it."""
    import logging
    import threading

    import dask
    from distributed import Client, LocalCluster

    from iwip_fmu.orchestration.studies.sweep import fmu_bundle

    d = {"base": "paper_dostw", "seed": 4, "success_hold": 0.1, "scenario": {"pulse": []},
         "axis": [{"name": "simulation.stop_time", "values": [0.2, 10.0]}]}
    camp = campaign_from_dict(d, source=str(tmp_path / "crash.toml"), base_dir=tmp_path, fmu_dir=fmu_dir)
    long_case = camp.cases(fmu_bundle(None, fmu_dir)["id"])[1]
    key = f"iwip-case-1-{long_case.key}"
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=logging.ERROR)
    own = Client(cluster)
    killed = []

    def killer():
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60 and not killed:
            for addr, keys in own.processing().items():
                if key in keys:
                    time.sleep(0.3)  # well inside the ~1 s run
                    pid = own.run(os.getpid, workers=[addr])[addr]
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                    return
            time.sleep(0.02)

    th = threading.Thread(target=killer, daemon=True)
    th.start()
    try:
        res = run_campaign(camp, tmp_path / "crash", client=own, fmu_dir=fmu_dir, figures=False)
    finally:
        th.join(5)
        own.close()
        cluster.close()
    assert killed
    rows = res.table.set_index("case")
    assert rows.loc[0, "status"] == "ok"
    assert rows.loc[1, "status"] == "crashed" and "KilledWorker" in rows.loc[1, "error"]
    assert res.missing == [1] and not res.complete
    again = run_campaign(camp, tmp_path / "crash", client=client, fmu_dir=fmu_dir, figures=False)
    assert again.ran == [1] and again.complete
    assert (again.table["status"] == "ok").all()


def test_one_coordinator_per_out_folder(tmp_path, campaign, fmu_dir):
    import socket

    out = tmp_path / "locked"
    (out / "journal").mkdir(parents=True)
    lock = out / ".sweep.lock"
    lock.write_text(f"{os.getpid()} {socket.gethostname()}\n")  # a live coordinator holds it
    with pytest.raises(CampaignError, match="another sweep"):
        run_campaign(campaign, out, workers=0, fmu_dir=fmu_dir, limit=1, figures=False)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock.write_text(f"{dead.pid} {socket.gethostname()}\n")  # left by a dead one: taken over
    res = run_campaign(campaign, out, workers=0, fmu_dir=fmu_dir, limit=1, figures=False)
    assert len(res.ran) == 1 and not lock.exists()


def test_cli_exit_codes_and_list(tmp_path, fmu_dir, capsys):
    from iwip_fmu.orchestration.cli import main

    out = tmp_path / "cli"
    assert main(["sweep", SMOKE, "--list", "--fmu-dir", str(fmu_dir)]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert len(listed) == 20 and listed[0].split()[:2] == ["0", "STW"]
    args = ["sweep", SMOKE, "--out", str(out), "--workers", "0", "--fmu-dir", str(fmu_dir), "--no-figures", "-q"]
    assert main(args + ["--limit", "3"]) == 2  # cases missing: exit 2, resume hint
    assert "rerun with --out" in capsys.readouterr().err
    assert main(args) == 0 and len(read_journal(out)) == 20
    assert main(["sweep", str(tmp_path / "nope.toml")]) == 1
    assert "no such campaign file" in capsys.readouterr().err
