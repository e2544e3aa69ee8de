"""``iwip-fmu crosscheck``: the paper scenario (Jacobi) in the fmpy master against ecos, ecospy, libcosim and
fmu-manipulation-toolbox's container FMU, at 1 ms and at 2 ms.

Every tool must match the master within 1e-9 in every compared signal (measured: 0.0). A
tool that is not installed skips its test, and fails it under CI=true.
"""

from __future__ import annotations

import pytest
from interop_helpers import built_fmus, ecos_or_skip, libcosim_or_skip, missing, toolbox_or_skip

pytestmark = pytest.mark.interop


@pytest.fixture(scope="module")
def project_fmus(tmp_path_factory):
    return built_fmus(tmp_path_factory)


def _installed_tools() -> list[str]:
    from iwip_fmu.orchestration.studies.interop.tools import libcosim_available

    tools = []
    try:
        ecos_or_skip()
        tools += ["ecos", "ecospy"]
    except pytest.skip.Exception:
        pass  # (in CI ecos_or_skip fails instead)
    if libcosim_available():
        tools.append("libcosim")
    try:
        toolbox_or_skip()
        tools.append("fmucontainer")
    except pytest.skip.Exception:
        pass
    return tools


def test_parameter_set_leaves_the_wiring_alone(tmp_path):
    from iwip_fmu.orchestration.ssp import SSD_PATH, read_ssd
    from iwip_fmu.orchestration.studies.interop.crosscheck import add_parameter_set

    text = add_parameter_set(
        SSD_PATH.read_text(),
        "t",
        {"plant": {"theta1_0": 0.05, "substeps": 2}, "controller": {"use_observer": True}},
    )
    (tmp_path / "SystemStructure.ssd").write_text(text)
    a, b = read_ssd(SSD_PATH), read_ssd(tmp_path / "SystemStructure.ssd")
    assert a.connections == b.connections
    assert {k: (c.source, c.connectors) for k, c in a.components.items()} == {
        k: (c.source, c.connectors) for k, c in b.components.items()
    }
    assert text.count("<ssv:ParameterSet ") == 2 and '<ssv:Boolean value="true"/>' in text
    assert '<ssv:Integer value="2"/>' in text and '<ssv:Real value="0.05"/>' in text


@pytest.fixture(scope="module")
def xc_report(project_fmus, tmp_path_factory):
    """The paper scenario (Jacobi, 30 s at 1 ms) in the fmpy master and every installed third-party tool."""
    from iwip_fmu.orchestration.studies.interop.crosscheck import crosscheck

    return crosscheck(
        "paper_dostw", tmp_path_factory.mktemp("xc"), project_fmus, tuple(_installed_tools())
    )


def _short_scenario(tmp_path):
    """The paper scenario shortened to 1 s, pushes at 0.3 s and 0.6 s."""
    from iwip_fmu.orchestration.scenario import SCENARIO_DIR

    src = (SCENARIO_DIR / "paper_dostw.toml").read_text()
    short = (
        src.replace("stop_time = 30.0", "stop_time = 1.0")
        .replace("start = 10.5", "start = 0.3")
        .replace("start = 21.0", "start = 0.6")
    )
    assert short != src
    sc = tmp_path / "short.toml"
    sc.write_text(short)
    return sc


def _assert_matches(rep, tool: str) -> None:
    from iwip_fmu.orchestration.studies.interop.crosscheck import SIGNALS, format_report

    if tool not in rep.tools:
        missing(f"{tool} is not installed")
    r = rep.tools[tool]
    assert r.ok, f"{tool} run failed: {r.note}"
    assert all(s in rep.diffs[tool] for s in SIGNALS)
    over = {
        s: rep.diffs[tool][s]["max_abs"]
        for s in SIGNALS
        if not rep.diffs[tool][s]["max_abs"] <= rep.tol
    }
    assert not over, f"{tool} differs from the fmpy master (Jacobi):\n{format_report(rep)}"


def test_ecos_cli_on_the_ssp_matches_fmpy_jacobi(xc_report):
    """ecos run as a subprocess on the .ssp, no LD_PRELOAD; its CSV matches (as printed, 6 decimals)."""
    from iwip_fmu.export.loader import native_env

    assert "LD_PRELOAD" not in native_env()
    if "ecos" in xc_report.tools:
        cmd = xc_report.tools["ecos"].cmd
        assert cmd[1] == "simulate" and cmd[cmd.index("--path") + 1].endswith(".ssp")
    if "ecos" in xc_report.tools and "ecospy" in xc_report.tools and xc_report.tools["ecos"].ok:
        # the native process computes what the same engine computes in a Python host, to the
        # last printed digit
        from iwip_fmu.orchestration.studies.interop.crosscheck import SIGNALS, compare

        d = compare(
            xc_report.tools["ecospy"].data, xc_report.tools["ecos"].data, SIGNALS, printed=True
        )
        assert max(v["max_abs"] for v in d.values()) <= 1e-9, d
    _assert_matches(xc_report, "ecos")


def test_ecos_engine_full_precision_matches_fmpy_jacobi(xc_report):
    _assert_matches(xc_report, "ecospy")


def test_libcosim_matches_fmpy_jacobi(xc_report):
    _assert_matches(xc_report, "libcosim")


def test_fmucontainer_matches_fmpy_jacobi(xc_report):
    """fmu-manipulation-toolbox's native container FMU, built from IWIP.ssp with the start values as container
    start values, run by fmpy: the master's Jacobi loop within 1e-9 (measured 0.0)."""
    _assert_matches(xc_report, "fmucontainer")
    assert xc_report.tools["fmucontainer"].cmd[0].endswith(".fmu")
    import numpy as np

    theta1 = xc_report.tools["fmucontainer"].data["plant.theta1"]
    assert (
        theta1[0] == 0.05 and np.max(np.abs(np.diff(theta1))) > 0
    )  # the start value arrived, the loop moves


def test_toolbox_container_is_native_and_applies_start_values(project_fmus, tmp_path):
    """The container's binary is the toolbox's C container; a start value it is given changes the result."""
    toolbox_or_skip()
    import zipfile

    from iwip_fmu.orchestration.ssp import pack_ssp
    from iwip_fmu.orchestration.studies.interop.fmutoolbox import (
        build_toolbox_container,
        run_toolbox_container,
    )

    ssp = pack_ssp(project_fmus, tmp_path / "IWIP.ssp")
    runs = {}
    for th in (0.0, 0.02):
        fmu = build_toolbox_container(
            ssp, tmp_path / f"c{th}.fmu", 1e-3, {"plant": {"theta1_0": th}}, ["plant.theta1"]
        )
        runs[th] = run_toolbox_container(fmu, 20, 1e-3, [], ["plant.theta1"])["plant.theta1"]
    from pathlib import Path

    import fmu_manipulation_toolbox

    native = (
        Path(fmu_manipulation_toolbox.__file__).parent / "resources" / "linux64" / "container.so"
    ).read_bytes()
    with zipfile.ZipFile(fmu) as zf:
        assert (
            zf.read("binaries/linux64/IWIP.so") == native
        )  # the toolbox's C container, not fmpy's
        assert "resources/container.txt" in zf.namelist()
    assert runs[0.0][0] == 0.0 and runs[0.02][0] == 0.02 and len(runs[0.02]) == 21


def test_crosscheck_at_2ms_matches(project_fmus, tmp_path):
    """``--step 0.002``: the master and every tool at 2 ms (h = 2 ms on every component), within 1e-9."""
    from iwip_fmu.orchestration.studies.interop.crosscheck import crosscheck

    tools = _installed_tools()
    rep = crosscheck(
        str(_short_scenario(tmp_path)), tmp_path / "out", project_fmus, tuple(tools), step=2e-3
    )
    assert rep.step == 2e-3 and rep.n_steps == 500
    for tool in ("ecos", "ecospy", "libcosim", "fmucontainer"):
        _assert_matches(rep, tool)


def test_crosscheck_cli(project_fmus, tmp_path, capsys):
    """``iwip-fmu crosscheck``: exit code 0 and no flagged signal when the tools match; a tolerance nothing can
    meet gives exit code = every (tool, signal) pair, each flagged."""
    libcosim_or_skip()
    from iwip_fmu.orchestration.cli import main
    from iwip_fmu.orchestration.studies.interop.crosscheck import SIGNALS

    sc = _short_scenario(tmp_path)

    def flagged(out):
        return [
            ln
            for ln in out.splitlines()
            if ln.split()[:1] and ln.split()[0] in SIGNALS and ln.rstrip().endswith("!")
        ]

    rc = main(
        [
            "crosscheck",
            "--scenario",
            str(sc),
            "--out",
            str(tmp_path / "out"),
            "--fmu-dir",
            str(project_fmus),
            "--tools",
            "libcosim",
        ]
    )
    out = capsys.readouterr().out
    assert "max |tool - fmpy master|" in out and "controller.tau" in out
    assert rc == 0 and flagged(out) == [], out
    assert (tmp_path / "out" / "crosscheck.json").is_file()
    rc = main(
        [
            "crosscheck",
            "--scenario",
            str(sc),
            "--out",
            str(tmp_path / "neg"),
            "--fmu-dir",
            str(project_fmus),
            "--tools",
            "libcosim",
            "--tol",
            "-1",
        ]
    )
    out = capsys.readouterr().out
    assert rc == len(SIGNALS) == len(flagged(out)), out


def test_crosscheck_cli_refusals(project_fmus, tmp_path, capsys):
    """One line, exit code 1: --fmi-files with --scenario or --step, an unknown tool, a step the scenario is not a
    multiple of."""
    from iwip_fmu.orchestration.cli import main

    cases = [
        (
            ["--fmi-files", str(tmp_path / "x"), "--scenario", "paper_dostw"],
            "--fmi-files cannot take --scenario",
        ),
        (["--fmi-files", str(tmp_path / "x"), "--step", "0.002"], "--fmi-files cannot take --step"),
        (["--tools", "ecos,omsimulator"], "unknown tool(s) omsimulator"),
        (
            ["--step", "0.0007", "--fmu-dir", str(project_fmus), "--out", str(tmp_path / "o")],
            "not a multiple of the step",
        ),
    ]
    for args, text in cases:
        assert main(["crosscheck", *args]) == 1, args
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and text in err and "Traceback" not in err, err
    assert not (tmp_path / "x").exists()


def test_every_host_is_timed_on_one_basis_and_the_fastest_is_named(xc_report):
    """issue 22 item 6: the report names the fastest third-party host and the master's ratio,
    every host timed as TIMING says (load + steps + recording)."""
    from iwip_fmu.orchestration.studies.interop.crosscheck import TIMING, format_report

    d = xc_report.as_dict()
    ran = {t: r.wall for t, r in xc_report.tools.items() if r.ok}
    if not ran:
        missing("no third-party host installed")
    assert d["timing"] == TIMING and d["fastest_peer"] == min(ran, key=ran.get)
    assert d["master_speedup"] == pytest.approx(min(ran.values()) / xc_report.fmpy_wall)
    assert f"fastest third-party host: {d['fastest_peer']} " in format_report(xc_report)
