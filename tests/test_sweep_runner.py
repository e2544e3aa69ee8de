"""Campaigns on Dask (issue 7): the smoke campaign (20 short cases) on a local cluster of 2
worker processes: every case present, identical to the same cases run serially in this
process, a resumed run (journal entries deleted, a run stopped after N cases, a SIGINT'd
CLI run, a killed worker) runs only the missing cases, a failing case is a row with its
error; the CLI's exit codes. Under CI=true a missing pandas/pyarrow/distributed fails.
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def _dep(name: str):
    """Skip without the optional package ``name``, except under CI=true, where it must be installed."""
    return importlib.import_module(name) if _CI else pytest.importorskip(name)


pd = _dep("pandas")
_dep("pyarrow")
distributed = _dep("distributed")

from iwip_fmu.orchestration.studies.sweep import (  # noqa: E402
    CampaignError,
    campaign_from_dict,
    fmu_bundle,  # noqa: E402
    journal_path,
    load_campaign,
    read_journal,
    run_campaign,
)

pytestmark = pytest.mark.integration

SMOKE = "smoke"
VOLATILE = ["wall_time", "cpu_time"]  # the only columns allowed to differ between runs


@pytest.fixture(scope="module")
def client():
    """A local Dask cluster of 2 single-threaded worker processes, shared by the module."""
    import logging

    from distributed import Client, LocalCluster

    cluster = LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=logging.ERROR,
    )
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def campaign(fmu_dir):
    return load_campaign(SMOKE)


@pytest.fixture(scope="module")
def dask_run(tmp_path_factory, campaign, client, fmu_dir):
    out = tmp_path_factory.mktemp("sweep") / "dask"
    return run_campaign(campaign, out, client=client, fmu_dir=fmu_dir)


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory, campaign, fmu_dir):
    out = tmp_path_factory.mktemp("sweep") / "serial"
    return run_campaign(campaign, out, workers=0, fmu_dir=fmu_dir, figures=False)


def _same(a, b):
    pd.testing.assert_frame_equal(
        a.drop(columns=VOLATILE).reset_index(drop=True),
        b.drop(columns=VOLATILE).reset_index(drop=True),
    )


def test_every_case_present_and_both_workers_used(dask_run, campaign):
    df = dask_run.table
    assert campaign.n_cases == 20
    assert list(df["case"]) == list(range(20))
    assert sorted(dask_run.ran) == list(range(20)) and dask_run.skipped == [] and dask_run.complete
    assert (df["status"] == "ok").all(), df.loc[df["status"] != "ok", "error"].tolist()
    # both outcomes occur: the grid spans recoverable and toppling pushes
    assert df["success"].any() and not df["success"].all()
    workers = {
        json.loads(journal_path(dask_run.out_dir, c).read_text())["worker"] for c in range(20)
    }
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

    res = run_campaign(
        campaign, out, client=client, fmu_dir=fmu_dir, figures=False, on_result=kill_one
    )
    assert killed and res.complete
    _same(res.table, dask_run.table)
    client.wait_for_workers(2, timeout=60)


def test_sigint_cli_then_resume(tmp_path, dask_run, campaign, client, fmu_dir):
    """Ctrl-C on ``iwip-fmu sweep``: exit 130, every journal entry readable, the resume runs the rest."""
    out = tmp_path / "sigint"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "iwip_fmu.orchestration.cli",
            "sweep",
            SMOKE,
            "--out",
            str(out),
            "--workers",
            "2",
            "--fmu-dir",
            str(fmu_dir),
            "--no-figures",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    t0 = time.monotonic()
    while (
        time.monotonic() - t0 < 60
        and len(list((out / "journal").glob("case-*.json"))) < 4
        and p.poll() is None
    ):
        time.sleep(0.05)
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    done = read_journal(out)
    if (
        p.returncode == 0
    ):  # finished before the signal: nothing to resume (slow poll on a loaded machine)
        assert len(done) == 20
    else:
        assert p.returncode == 130, err
        assert "resume" in err
    assert all(e["row"]["status"] == "ok" for e in done.values())
    res = run_campaign(campaign, out, client=client, fmu_dir=fmu_dir, figures=False)
    assert sorted(res.ran) == sorted(set(range(20)) - set(done))
    _same(res.table, dask_run.table)


def test_failing_case_is_a_row(tmp_path, client, fmu_dir):
    d = {
        "base": "paper_dostw",
        "seed": 3,
        "success_hold": 0.2,
        "scenario": {"simulation": {"stop_time": 0.5}, "pulse": []},
        "axis": [{"name": "controller.k2", "values": [0.15, 0.0]}],
    }
    camp = campaign_from_dict(d, source=str(tmp_path / "bad.toml"), base_dir=tmp_path)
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
    retried = run_campaign(
        camp, tmp_path / "bad", workers=0, fmu_dir=fmu_dir, figures=False, retry_failed=True
    )
    assert retried.ran == [1]


def test_case_that_kills_its_worker_is_a_crashed_row_rerun_on_resume(tmp_path, client, fmu_dir):
    """A worker dies while running a case (SIGKILL, allowed-failures = 0): the case is a row with
    status 'crashed' and a KilledWorker error, counted missing; the resume reruns exactly it."""
    import logging
    import threading

    import dask
    from distributed import Client, LocalCluster

    d = {
        "base": "paper_dostw",
        "seed": 4,
        "success_hold": 0.1,
        "scenario": {"pulse": []},
        "axis": [{"name": "simulation.stop_time", "values": [0.2, 60.0]}],
    }
    camp = campaign_from_dict(d, source=str(tmp_path / "crash.toml"), base_dir=tmp_path)
    long_case = camp.cases(fmu_bundle(None, fmu_dir)["id"])[1]
    key = f"iwip-case-1-{long_case.key}"
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        cluster = LocalCluster(
            n_workers=1,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        )
    own = Client(cluster)
    killed = []

    first_done = journal_path(tmp_path / "crash", 0)

    def killer():
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60 and not killed:
            # "processing" includes a task queued behind case 0 on the one worker: wait until
            # case 0 is journaled, so that the worker dies running case 1 (a loaded machine
            # can take longer than the sleep below to load the FMUs and run case 0)
            if not first_done.exists():
                time.sleep(0.02)
                continue
            for addr, keys in own.processing().items():
                if key in keys:
                    time.sleep(0.1)  # well inside the run of 60 s simulated (>= 1 s)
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
    args = [
        "sweep",
        SMOKE,
        "--out",
        str(out),
        "--workers",
        "0",
        "--fmu-dir",
        str(fmu_dir),
        "--no-figures",
        "-q",
    ]
    assert main(args + ["--limit", "3"]) == 2  # cases missing: exit 2, resume hint
    assert "rerun with --out" in capsys.readouterr().err
    assert main(args) == 0 and len(read_journal(out)) == 20
    assert main(["sweep", str(tmp_path / "nope.toml")]) == 1
    assert "no such campaign file" in capsys.readouterr().err
