"""The closed loop as one FMI 3.0 FMU (issue 13, item 4): ``iwip-fmu build --closed-loop --fmi-version 3``.

fmpy 0.3.32's container binary exports the ``fmi3*`` functions and loads each component by its
``fmiMajorVersion``; the FMI 3.0 container of the three FMI 3.0 loop FMUs must validate (0
problems) and compute the master's Jacobi run within 1e-9. The container runs in a child
process (as in the cross-check: a container loading its nested FMUs next to FMUs already
loaded by this process is kept out of it).
"""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
import zipfile
from contextlib import redirect_stdout

import pytest
from fmi3_helpers import require_pythonfmu3

from iwip_fmu.orchestration.cli import main
from iwip_fmu.orchestration.studies.interop.container import CLOSED_LOOP_NAME, build_closed_loop
from iwip_fmu.orchestration.studies.interop.crosscheck import TOL

pytestmark = pytest.mark.interop

#: child: validate the container and compare it with the master (Jacobi) on the same FMI 3.0 FMUs
COMPARE = r"""
import json, sys
from fmpy.validation import validate_fmu
from iwip_fmu.orchestration.studies.interop.container import compare_closed_loop
fmu_dir, fmu, out = sys.argv[1:4]
problems = [str(p) for p in validate_fmu(fmu)]
d = compare_closed_loop(fmu_dir, out, scenario="paper_dostw", fmu=fmu)
print(json.dumps({"problems": problems, "diff": d}))
"""


def _tools() -> None:
    require_pythonfmu3()
    if not (
        shutil.which("gcc") or shutil.which("cc")
    ):  # the FMI 3.0 native loader is compiled at build time
        if os.environ.get("CI") == "true":
            pytest.fail("no C compiler (scripts/setup.sh installs gcc)")
        pytest.skip("no C compiler")


def _compare(fmu_dir, fmu, out) -> dict:
    r = subprocess.run(
        [sys.executable, "-c", COMPARE, str(fmu_dir), str(fmu), str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def _model_description(fmu) -> str:
    with zipfile.ZipFile(fmu) as zf:
        return zf.read("modelDescription.xml").decode()


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """``iwip-fmu build --fmi-version 3 --closed-loop paper_dostw``: (folder, stdout)."""
    _tools()
    out = tmp_path_factory.mktemp("fmi3_closed_loop")
    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main(
            ["build", "--fmi-version", "3", "--out", str(out), "--closed-loop", "paper_dostw"]
        )
    assert rc == 0
    return out, buf.getvalue()


def test_build_closed_loop_fmi3_is_an_fmi3_container_of_the_fmi3_fmus(built):
    out, stdout = built
    fmu = out / CLOSED_LOOP_NAME
    assert f"IWIPClosedLoop: {fmu}" in stdout
    md = _model_description(fmu)
    assert 'fmiVersion="3.0"' in md
    assert '<Float64 name="time" valueReference="0" causality="independent"' in md
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
        cfg = json.loads(zf.read("resources/container.json"))
    assert "binaries/x86_64-linux/container_fmu.so" in names
    assert (
        not any(n.startswith("binaries/linux64/") for n in names) and "Container.zip" not in names
    )
    assert sorted(c["name"] for c in cfg["components"]) == ["controller", "observer", "plant"]
    assert {c["fmiMajorVersion"] for c in cfg["components"]} == {"3"}
    for c in (
        "IWIPPlant",
        "STWController",
        "DisturbanceObserver",
    ):  # nested FMI 3.0 FMUs, native-loadable
        assert f"resources/{c}/binaries/x86_64-linux/{c}_pythonfmu.so" in names
        assert (
            'fmiVersion="3.0"'
            in zipfile.ZipFile(out / f"{c}.fmu").read("modelDescription.xml").decode()
        )


def test_fmi3_closed_loop_validates_and_equals_the_master(built, tmp_path):
    out, _ = built
    r = _compare(out, out / CLOSED_LOOP_NAME, tmp_path / "cmp")
    assert r["problems"] == []
    worst = max(r["diff"].values())
    print(f"FMI 3.0 closed loop: max |container - master| = {worst:.3e} ({r['diff']})")
    assert set(r["diff"]) >= {"plant.theta1", "controller.tau", "observer.d1_hat"}
    assert worst <= TOL, r["diff"]


def test_the_comparison_sees_a_container_without_the_scenario_values(built, tmp_path):
    """A container with only the FMUs' defaults (no scenario start values) is NOT the scenario's run."""
    out, _ = built
    plain = build_closed_loop(
        out, tmp_path / CLOSED_LOOP_NAME, 1e-3, {"observer": {"tau_lag": 1}}, fmi_version="3"
    )
    r = _compare(out, plain, tmp_path / "cmp")
    assert r["problems"] == []
    assert max(r["diff"].values()) > 1e-3, r["diff"]


def test_versions_are_not_mixed(built, tmp_path, capsys):
    """An FMI 2.0 container of FMI 3.0 FMUs is refused, naming the FMU; the CLI prints one line."""
    out, _ = built
    with pytest.raises(
        ValueError,
        match=r"IWIPPlant\.fmu: an FMI 2 closed loop needs FMI 2 FMUs, this one is FMI 3\.0",
    ):
        build_closed_loop(out, tmp_path / CLOSED_LOOP_NAME, fmi_version="2")
    with pytest.raises(ValueError, match="fmi_version"):
        build_closed_loop(out, tmp_path / CLOSED_LOOP_NAME, fmi_version="3.0")
    assert (
        main(
            [
                "build",
                "--fmi-version",
                "3",
                "--out",
                str(tmp_path / "only"),
                "--only",
                "IWIPPlant",
                "--closed-loop",
            ]
        )
        == 1
    )
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--closed-loop" in err


def test_both_versions_each_get_their_closed_loop(tmp_path):
    _tools()
    assert (
        main(
            [
                "build",
                "--fmi-version",
                "both",
                "--out",
                str(tmp_path),
                "--only",
                "IWIPPlant",
                "STWController",
                "DisturbanceObserver",
                "--closed-loop",
            ]
        )
        == 0
    )
    assert 'fmiVersion="2.0"' in _model_description(tmp_path / "fmi2" / CLOSED_LOOP_NAME)
    assert 'fmiVersion="3.0"' in _model_description(tmp_path / "fmi3" / CLOSED_LOOP_NAME)
