"""``iwip-fmu run`` (orchestration.cli.run) on the master: files, one-line errors, flags."""

from __future__ import annotations

import json

import pytest
from master_helpers import nan_scenario, raw, ssd_with

import iwip_fmu.orchestration.master.events as master_events
from iwip_fmu.orchestration.cli import main
from iwip_fmu.orchestration.scenario import SCENARIO_DIR

pytestmark = pytest.mark.integration


def test_cli_run(fmu_dir, tmp_path, capsys):
    rc = main(["run", "paper_stw", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "o")])
    assert rc == 0
    out = capsys.readouterr().out
    assert (
        "(upright)" in out and "NOT upright" not in out
    )  # issue 17 H4: "upright" alone matches "NOT upright"
    assert "stepper " in out and "recorder " in out
    assert {"results.csv", "metrics.json", "figure.png"} <= {
        p.name for p in (tmp_path / "o").iterdir()
    }


@pytest.mark.parametrize("stepper,recorder", (("python", "process"), ("native", "inline")))
def test_cli_stepper_and_recorder_flags(fmu_dir, tmp_path, capsys, stepper, recorder):
    from stepping_native import require_native

    if stepper == "native":
        require_native()
    p = tmp_path / "s.toml"
    p.write_text(
        "\n".join(
            [
                'description = "flags"',
                "[simulation]",
                "stop_time = 0.5",
                "step = 1e-3",
                "[plant]",
                "theta1_0 = 0.05",
                "[controller]",
                'preset = "paper-torque"',
            ]
        )
        + "\n"
    )
    rc = main(
        [
            "run",
            str(p),
            "--fmu-dir",
            str(fmu_dir),
            "--out",
            str(tmp_path / "o"),
            "--no-figure",
            "--stepper",
            stepper,
            "--recorder",
            recorder,
        ]
    )
    assert rc == 0
    assert f"(stepper {stepper}, recorder {recorder})" in capsys.readouterr().out
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert (m["stepper"], m["recorder"], m["n_samples"]) == (stepper, recorder, 501)


def test_cli_rejects_an_unknown_stepper(fmu_dir, capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", "paper_stw", "--fmu-dir", str(fmu_dir), "--stepper", "turbo"])
    assert e.value.code != 0 and "invalid choice: 'turbo'" in capsys.readouterr().err


def test_cli_fmu_failure_is_one_line_and_non_zero(fmu_dir, tmp_path, capsys):
    rc = main(
        [
            "run",
            str(nan_scenario(tmp_path)),
            "--fmu-dir",
            str(fmu_dir),
            "--out",
            str(tmp_path / "o"),
            "--no-figure",
        ]
    )
    err = capsys.readouterr().err
    assert rc != 0
    assert err.count("\n") == 1
    assert (
        err.startswith("iwip-fmu run: error: plant: fmi2DoStep failed at t = 1.000 s: ")
        and "'d2'" in err
    )
    assert (tmp_path / "o" / "results.csv").read_text().count("\n") == 1002


def test_cli_typo_in_scenario(fmu_dir, tmp_path, capsys):
    p = tmp_path / "typo.toml"
    p.write_text((SCENARIO_DIR / "paper_stw.toml").read_text().replace("stop_time", "stop_tim"))
    rc = main(["run", str(p), "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 1
    assert err == (
        f"iwip-fmu run: error: {p}: [simulation]: unknown key 'stop_tim' (did you mean 'stop_time'?); "
        "expected one of: stop_time, step, scheme, system\n"
    )
    assert not (tmp_path / "o").exists()


def test_cli_wrong_variable_in_ssp_fails_before_any_step(fmu_dir, tmp_path, capsys):
    ssd = ssd_with(tmp_path, "theta1d", "theta1_desired")
    rc = main(
        [
            "run",
            "paper_stw",
            "--fmu-dir",
            str(fmu_dir),
            "--ssd",
            str(ssd),
            "--out",
            str(tmp_path / "o"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 1 and "theta1_desired" in err and str(ssd) in err and err.count("\n") == 1
    assert not (tmp_path / "o" / "results.csv").exists()


def test_cli_builds_missing_fmus(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(
        (SCENARIO_DIR / "tilt_recovery.toml")
        .read_text()
        .replace("stop_time = 10.0", "stop_time = 0.1")
    )
    fmus = tmp_path / "new_fmus"
    rc = main(
        ["run", str(p), "--fmu-dir", str(fmus), "--out", str(tmp_path / "o"), "--no-figure", "-q"]
    )
    assert rc == 0
    assert "building the FMUs" in capsys.readouterr().err
    assert {q.name for q in fmus.glob("*.fmu")} >= {
        "IWIPPlant.fmu",
        "STWController.fmu",
        "DisturbanceObserver.fmu",
    }


def test_cli_interrupted_run_exits_130_and_keeps_rows(fmu_dir, tmp_path, monkeypatch, capsys):
    real = master_events.pulse_value

    def interrupt(table, target, k):
        if k == 1500:
            raise KeyboardInterrupt
        return real(table, target, k)

    monkeypatch.setattr(master_events, "pulse_value", interrupt)
    d = raw("paper_dostw")
    p = tmp_path / "int.toml"
    p.write_text(
        "\n".join(
            [
                f"description = {json.dumps(d['description'])}",
                "[simulation]",
                "stop_time = 3.0",
                "step = 1e-3",
                "[plant]",
                "theta1_0 = 0.05",
                "[controller]",
                'preset = "paper-torque"',
                "use_observer = true",
                "[[pulse]]",
                'target = "plant.d1"',
                "start = 1.5",
                "duration = 0.05",
                "magnitude = 0.5",
            ]
        )
        + "\n"
    )
    rc = main(
        ["run", str(p), "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "o"), "--no-figure"]
    )
    assert rc == 130 and "interrupted" in capsys.readouterr().err
    assert (tmp_path / "o" / "results.csv").read_text().count(
        "\n"
    ) == 1501  # header + t = 0 .. 1.499 s


def test_cli_realtime_flag(fmu_dir, tmp_path, capsys):
    sc = tmp_path / "s.toml"
    sc.write_text(
        "\n".join(
            [
                'description = "paced"',
                "[simulation]",
                "stop_time = 0.3",
                "step = 1e-3",
                "[plant]",
                "theta1_0 = 0.05",
                "[controller]",
                'preset = "paper-torque"',
            ]
        )
        + "\n"
    )
    assert (
        main(
            [
                "run",
                str(sc),
                "--fmu-dir",
                str(fmu_dir),
                "--out",
                str(tmp_path / "o"),
                "--no-figure",
                "--realtime",
                "2",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "pacing at RTF 2" in out and "deadlines" in out
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["pacing"]["steps"] == 300 and m["pacing"]["rtf"] == 2.0
