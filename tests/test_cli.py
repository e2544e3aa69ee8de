"""The CLI's documented claims (README "Commands"; ``iwip_fmu.orchestration.cli``).

* ``iwip-fmu validate``: exit code = number of problems, non-zero on a deliberately broken FMU;
* ``iwip-fmu sweep --scheduler ADDR`` against a real Dask scheduler on 127.0.0.1;
* ``iwip-fmu crosscheck --fmi-files DIR``: the FMI Cross-Check folders, checked by driving each
  FMU with fmpy's own ``simulate_fmu`` from its ``_in.csv`` (an independent master);
* bad input: one line on stderr, no traceback, a non-zero exit, for compare, crosscheck,
  validate, sweep, run, build and bench.

Under ``CI=true`` a missing optional package (distributed, pandas) fails instead of skipping.
"""

from __future__ import annotations

import importlib
import logging
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from iwip_fmu.orchestration.cli import main

_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def _need(name: str):
    """The optional package ``name``; a skip without it, except under CI=true (a failure)."""
    return importlib.import_module(name) if _CI else pytest.importorskip(name)


def _one_line_error(capsys, rc: int, command: str, *words: str) -> str:
    """Assert the CLI failed with one stderr line naming the command (and ``words``); return it."""
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc != 0, err
    assert "Traceback" not in err and len(lines) == 1, err
    assert lines[0].startswith(f"iwip-fmu {command}: "), lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def _rewrite_fmu(src: Path, dst: Path, edit) -> Path:
    """Copy the FMU ``src`` to ``dst`` with ``edit(text) -> text`` applied to its modelDescription.xml."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                new = edit(data.decode())
                assert new != data.decode(), "the edit changed nothing"
                data = new.encode()
            zout.writestr(item, data)
    return dst


# -- validate ------------------------------------------------------------------------------------


@pytest.mark.fmu
def test_validate_counts_a_broken_model_structure(built_fmus, tmp_path, capsys):
    """One output dropped from ModelStructure/Outputs: exactly one fmpy problem, so exit code 1,
    printed under that FMU; the intact FMU in the same folder has none."""
    broken = _rewrite_fmu(
        built_fmus["IWIPPlant"],
        tmp_path / "bad" / "IWIPPlant.fmu",
        lambda s: re.sub(r"(<Outputs>\s*)<Unknown [^>]*/>", r"\1", s, count=1),
    )
    (tmp_path / "bad" / "STWController.fmu").write_bytes(built_fmus["STWController"].read_bytes())
    rc = main(["validate", str(broken.parent), "--checks", "fmpy"])
    out = capsys.readouterr().out
    assert rc == 1, out
    assert "IWIPPlant.fmu: 1 problem(s) (fmpy 1)" in out
    assert "ModelStructure/Outputs must have exactly one entry" in out
    assert "STWController.fmu: 0 problem(s) (fmpy 0)" in out
    assert main(["validate", str(built_fmus["IWIPPlant"].parent), "--checks", "fmpy"]) == 0


@pytest.mark.fmu
def test_validate_exit_code_is_the_number_of_problems(built_fmus, tmp_path, capsys):
    """Two FMUs broken the same way: two problems, exit code 2."""
    for name in ("IWIPPlant", "DisturbanceObserver"):
        _rewrite_fmu(
            built_fmus[name],
            tmp_path / f"{name}.fmu",
            lambda s: re.sub(r"(<Outputs>\s*)<Unknown [^>]*/>", r"\1", s, count=1),
        )
    assert main(["validate", str(tmp_path), "--checks", "fmpy"]) == 2
    capsys.readouterr()


@pytest.mark.fmu
def test_validate_reports_an_unreadable_model_description_as_a_problem(
    built_fmus, tmp_path, capsys
):
    broken = _rewrite_fmu(
        built_fmus["IWIPPlant"],
        tmp_path / "IWIPPlant.fmu",
        lambda s: s.replace(
            'causality="parameter" variability="fixed"',
            'causality="parameter" variability="fixed" initial="calculated"',
            1,
        ),
    )
    assert (
        main(["validate", str(broken.parent), "--checks", "fmpy"]) == 2
    )  # fmpy alone counts both problems
    capsys.readouterr()
    rc = main(
        ["validate", str(broken.parent)]
    )  # every check: the bench/probe set-up reads the modelDescription
    cap = capsys.readouterr()
    assert rc >= 2 and "internal error" not in cap.err and "Traceback" not in cap.err
    assert "IWIPPlant.fmu:" in cap.out and 'initial="calculated"' in cap.out


@pytest.mark.fmu
def test_validate_errors_are_one_line(tmp_path, capsys):
    rc = main(["validate", str(tmp_path), "--checks", "nope"])
    _one_line_error(capsys, rc, "validate", "--checks", "nope")
    (tmp_path / "IWIPPlant.fmu").write_text("not a zip")
    rc = main(["validate", str(tmp_path), "--checks", "fmpy"])
    err = capsys.readouterr().err
    assert rc != 0 and "Traceback" not in err and len(err.strip().splitlines()) <= 1


# -- sweep --scheduler -----------------------------------------------------------------------------


@pytest.fixture
def scheduler():
    """A real Dask scheduler with one worker process, on 127.0.0.1 only (no dashboard)."""
    distributed = _need("distributed")
    _need("pandas")
    _need("pyarrow")
    cluster = distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )
    try:
        yield cluster
    finally:
        cluster.close()


@pytest.mark.integration
@pytest.mark.network
def test_sweep_on_an_existing_scheduler(scheduler, fmu_dir, tmp_path, capsys):
    """``--scheduler`` connects to the given scheduler (no cluster of its own): the cases are tasks
    there, and their rows equal the serial in-process run of the same cases."""
    import pandas as pd

    addr = scheduler.scheduler_address
    assert addr.startswith("tcp://127.0.0.1:")
    rc = main(
        [
            "sweep",
            "smoke",
            "--scheduler",
            addr,
            "--out",
            str(tmp_path / "d"),
            "--fmu-dir",
            str(fmu_dir),
            "--limit",
            "3",
            "--no-figures",
            "-q",
        ]
    )
    assert rc == 2  # --limit: cases left, reported as missing
    assert "cases missing" in capsys.readouterr().err
    done = {
        t[0]
        for t in scheduler.scheduler.transition_log
        if t[2] == "memory" and str(t[0]).startswith("iwip-case-")
    }
    assert len(done) == 3, done
    d = pd.read_csv(tmp_path / "d" / "results.csv").sort_values("case")
    assert list(d["status"]) == ["ok"] * 3
    rc = main(
        [
            "sweep",
            "smoke",
            "--workers",
            "0",
            "--out",
            str(tmp_path / "s"),
            "--fmu-dir",
            str(fmu_dir),
            "--limit",
            "3",
            "--no-figures",
            "-q",
        ]
    )
    assert rc == 2
    s = pd.read_csv(tmp_path / "s" / "results.csv").sort_values("case")
    cols = ["case", "status", "success", "recovery_time", "peak_abs_theta1_after_last_event"]
    pd.testing.assert_frame_equal(d[cols].reset_index(drop=True), s[cols].reset_index(drop=True))
    capsys.readouterr()


@pytest.mark.integration
@pytest.mark.network
def test_sweep_unreachable_scheduler_is_one_line(fmu_dir, tmp_path, capsys):
    _need("distributed")
    import socket

    with socket.socket() as sock:  # a free port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    rc = main(
        [
            "sweep",
            "smoke",
            "--scheduler",
            f"tcp://127.0.0.1:{port}",
            "--out",
            str(tmp_path / "x"),
            "--fmu-dir",
            str(fmu_dir),
            "--limit",
            "1",
            "--no-figures",
            "-q",
        ]
    )
    _one_line_error(capsys, rc, "sweep")


@pytest.mark.fmu
def test_sweep_with_unreadable_fmus_fails(tmp_path, capsys):
    _need("pandas")
    _need("distributed")
    junk = tmp_path / "junk"
    junk.mkdir()
    for name in ("IWIPPlant", "STWController", "DisturbanceObserver", "HardwareGateway"):
        (junk / f"{name}.fmu").write_text("not a zip")
    rc = main(
        [
            "sweep",
            "smoke",
            "--workers",
            "0",
            "--fmu-dir",
            str(junk),
            "--out",
            str(tmp_path / "o"),
            "--limit",
            "2",
            "--no-figures",
            "-q",
        ]
    )
    _one_line_error(capsys, rc, "sweep", "IWIPPlant.fmu")


# -- crosscheck --fmi-files ------------------------------------------------------------------------


@pytest.mark.fmu
def test_crosscheck_fmi_files_reproduced_by_fmpy(fmu_dir, tmp_path, capsys):
    """Each ``<Model>_ref.csv`` is what fmpy's ``simulate_fmu`` gives for that FMU alone, driven by
    ``<Model>_in.csv`` with the ``_ref.opt`` settings: bit for bit."""
    from fmpy import simulate_fmu

    assert main(["crosscheck", "--fmi-files", str(tmp_path / "xc"), "--fmu-dir", str(fmu_dir)]) == 0
    written = [Path(p) for p in capsys.readouterr().out.split()]
    assert written and all(p.is_file() for p in written)
    refs = sorted(p for p in written if p.name.endswith("_ref.csv"))
    assert {p.name for p in refs} == {
        "IWIPPlant_ref.csv",
        "STWController_ref.csv",
        "DisturbanceObserver_ref.csv",
    }
    for ref_csv in refs:
        model = ref_csv.name[: -len("_ref.csv")]
        folder = ref_csv.parent
        assert folder.parts[-6:-1] == ("2.0", "cs", "linux64", "iwip-fmu", folder.parts[-2])
        opt = dict(
            line.split(", ") for line in (folder / f"{model}_ref.opt").read_text().splitlines()
        )
        ref = np.genfromtxt(ref_csv, delimiter=",", names=True)
        inp = np.genfromtxt(folder / f"{model}_in.csv", delimiter=",", names=True)
        assert float(opt["StopTime"]) == ref["time"][-1] and len(ref) == len(inp)
        assert max(np.abs(inp[n]).max() for n in inp.dtype.names[1:]) > 0.0  # the inputs move
        r = simulate_fmu(
            str(folder / f"{model}.fmu"),
            start_time=float(opt["StartTime"]),
            stop_time=float(opt["StopTime"]),
            step_size=float(opt["StepSize"]),
            output_interval=float(opt["OutputIntervalLength"]),
            input=inp,
            output=[n for n in ref.dtype.names[1:]],
        )
        common = [n for n in ref.dtype.names if n in r.dtype.names]
        assert len(common) >= 3, common
        moved = 0
        for n in common:
            assert np.array_equal(r[n], ref[n]), (model, n, float(np.abs(r[n] - ref[n]).max()))
            moved += bool(np.abs(ref[n]).max() > 0.0)
        assert moved >= 2, model  # not a trivial all-zero reference


@pytest.mark.core
def test_crosscheck_fmi_files_refuses_run_options(tmp_path, capsys):
    rc = main(["crosscheck", "--fmi-files", str(tmp_path), "--scenario", "paper_dostw"])
    _one_line_error(capsys, rc, "crosscheck", "--fmi-files", "--scenario")
    rc = main(["crosscheck", "--fmi-files", str(tmp_path), "--step", "0.002"])
    _one_line_error(capsys, rc, "crosscheck", "--step")
    assert not any(tmp_path.iterdir())  # refused before writing anything


# -- one-line errors ------------------------------------------------------------------------------


def _junk_fmus(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("IWIPPlant", "STWController", "DisturbanceObserver", "HardwareGateway"):
        (folder / f"{name}.fmu").write_text("not a zip")
    return folder


@pytest.mark.integration
def test_compare_error_is_one_line_naming_the_fmu(tmp_path, capsys):
    rc = main(
        [
            "compare",
            "--quick",
            "--fmu-dir",
            str(_junk_fmus(tmp_path / "j")),
            "--out",
            str(tmp_path / "o"),
            "-q",
        ]
    )
    _one_line_error(capsys, rc, "compare", "IWIPPlant.fmu", "not a readable FMU")
    assert not (tmp_path / "o").exists()


@pytest.mark.core
def test_crosscheck_error_is_one_line(tmp_path, capsys):
    rc = main(["crosscheck", "--tools", "nope", "--out", str(tmp_path)])
    _one_line_error(capsys, rc, "crosscheck", "--tools", "nope")
    rc = main(
        ["crosscheck", "--fmu-dir", str(_junk_fmus(tmp_path / "j")), "--out", str(tmp_path / "o")]
    )
    err = capsys.readouterr().err
    assert rc != 0 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.core
def test_sweep_errors_are_one_line(tmp_path, capsys):
    _need("pandas")
    rc = main(["sweep", "no_such_campaign"])
    _one_line_error(capsys, rc, "sweep", "no_such_campaign", "smoke")
    rc = main(["sweep", "smoke", "--workers", "-1"])
    _one_line_error(capsys, rc, "sweep", "--workers")
    bad = tmp_path / "bad.toml"
    bad.write_text("samples = 'many'\n")
    rc = main(["sweep", str(bad), "--list"])
    _one_line_error(capsys, rc, "sweep", "bad.toml")


@pytest.mark.core
def test_run_errors_are_one_line(tmp_path, capsys):
    rc = main(["run", "no_such_scenario"])
    _one_line_error(capsys, rc, "run", "no_such_scenario", "paper_dostw")
    bad = tmp_path / "typo.toml"
    bad.write_text("[simulation]\nstop_tme = 1.0\n")
    rc = main(
        [
            "run",
            str(bad),
            "--fmu-dir",
            str(_junk_fmus(tmp_path / "j")),
            "--out",
            str(tmp_path / "o"),
        ]
    )
    _one_line_error(capsys, rc, "run", "typo.toml", "stop_tme")


@pytest.mark.core
def test_build_error_is_one_line(tmp_path, capsys):
    (tmp_path / "afile").write_text("")
    rc = main(["build", "--out", str(tmp_path / "afile" / "sub")])
    _one_line_error(capsys, rc, "build", "afile")


@pytest.mark.core
def test_bench_error_is_one_line(tmp_path, capsys):
    rc = main(
        ["bench", "--key-file", str(tmp_path / "missing.key"), "--host", "127.0.0.1", "--port", "0"]
    )
    _one_line_error(capsys, rc, "bench", "missing.key")


@pytest.mark.integration
def test_installed_entry_point_prints_one_line(tmp_path):
    """The ``iwip-fmu`` console script itself (not only ``main``): one line, exit 1, for each command."""
    exe = Path(sys.executable).with_name("iwip-fmu")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "iwip_fmu.orchestration.cli"]
    for args in (
        ["run", "no_such_scenario"],
        ["validate", str(tmp_path), "--checks", "nope"],
        ["crosscheck", "--tools", "nope"],
        ["bench", "--key-file", str(tmp_path / "k"), "--port", "0"],
    ):
        r = subprocess.run(cmd + args, capture_output=True, text=True, cwd=tmp_path, timeout=120)
        assert r.returncode == 1, (args, r.stderr)
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, (
            args,
            r.stderr,
        )


@pytest.mark.fmu
def test_validate_names_a_file_that_is_not_an_fmu(tmp_path, capsys):
    (tmp_path / "IWIPPlant.fmu").write_text("not a zip")
    rc = main(["validate", str(tmp_path)])
    cap = capsys.readouterr()
    assert rc == 1 and "internal error" not in cap.err and "Traceback" not in cap.err
    assert "IWIPPlant.fmu is not a zip archive" in cap.out
