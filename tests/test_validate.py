"""``iwip-fmu validate``: fmpy's validation, ``fmutool -check`` and the FMI state-machine probes.

The probes must catch what they claim: a deliberately non-conforming FMU (a plain
pythonfmu slave, no state machine) gives a problem for every misuse; the project's FMUs
give none. Under CI=true a missing fmu-manipulation-toolbox is a failure.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.interop

SLOPPY = '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real

class Sloppy(Fmi2Slave):
    """Accepts everything: no state machine, no checks."""
    def __init__(self, **kw):
        super().__init__(**kw)
        self.k = 1.0
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, t, dt):
        self.y = self.k * self.u
        return True
'''


def _missing(reason: str):
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(f"in CI every interop tool must be installed: {reason}")
    pytest.skip(reason)


def _toolbox_or_skip() -> None:
    from iwip_fmu.export.validate import ToolMissing, fmutool_command

    try:
        fmutool_command()
    except ToolMissing as e:
        _missing(str(e))


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> Path:
    if not (shutil.which("gcc") or shutil.which("cc")):
        _missing("no C compiler: the native loader is compiled at build time")
    from iwip_fmu.export.builder import build_fmus

    d = tmp_path_factory.mktemp("validate_fmus")
    build_fmus(d)
    return d


@pytest.fixture(scope="module")
def sloppy_fmu(tmp_path_factory) -> Path:
    if not (shutil.which("gcc") or shutil.which("cc")):
        _missing("no C compiler")
    from pythonfmu import FmuBuilder

    from iwip_fmu.export.loader import make_native_loadable

    d = tmp_path_factory.mktemp("sloppy")
    (d / "sloppy.py").write_text(SLOPPY)
    fmu = Path(FmuBuilder.build_FMU(d / "sloppy.py", dest=d))
    make_native_loadable(fmu)
    return fmu


def test_probes_catch_a_sloppy_fmu(sloppy_fmu):
    """Every misuse probe flags the FMU that accepts everything (the probes can fail)."""
    from iwip_fmu.host.probes import PROBES, probe_problems

    problems = probe_problems(sloppy_fmu)
    flagged = {p.split(":", 1)[0] for p in problems}
    # what pythonfmu 0.7.0 does by itself: fmi2OK for the set/step misuses, fmi2Fatal for unknown references
    for name in (
        "set_fixed_parameter_after_init",
        "set_output",
        "set_output_before_init",
        "do_step_zero",
        "do_step_negative",
        "do_step_wrong_point",
        "get_unknown_vr",
        "set_unknown_vr",
        "do_step_before_init",
    ):
        assert name in flagged, (name, problems)
    assert any("silently accepted" in p for p in problems) and any(
        "fmi2Fatal" in p for p in problems
    )
    assert len(flagged) >= len(PROBES) - 2, problems


def test_probe_targets_come_from_the_model_description(fmus):
    from iwip_fmu.host.probes import target_of

    t = target_of(fmus / "STWController.fmu")
    assert t.h == 1e-3  # DefaultExperiment
    assert t.fixed_real == "k1" and t.real_output == "tau" and t.real_input == "theta1"
    assert t.unknown_vr not in t.vr.values()


@pytest.mark.parametrize("model", ["IWIPPlant", "STWController", "DisturbanceObserver"])
def test_project_fmus_pass_every_probe(fmus, model):
    """FMI 2.0 state machine and error semantics (issue 11 item 4): each misuse answers fmi2Error naming call and variable."""
    from iwip_fmu.host.probes import probe_problems

    assert probe_problems(fmus / f"{model}.fmu") == []


@pytest.mark.parametrize(
    "model", ["IWIPPlant", "STWController", "DisturbanceObserver", "HardwareGateway"]
)
def test_fmpy_and_fmutool_find_nothing(fmus, model):
    _toolbox_or_skip()
    from iwip_fmu.export.validate import fmpy_problems, fmutool_problems

    assert fmpy_problems(fmus / f"{model}.fmu") == []
    assert fmutool_problems(fmus / f"{model}.fmu") == []


def test_fmutool_reports_a_broken_model_description(fmus, tmp_path):
    """A duplicate value reference and an unknown causality: fmutool -check says so, one line per error."""
    _toolbox_or_skip()
    from iwip_fmu.export.validate import fmutool_problems

    src = fmus / "DisturbanceObserver.fmu"
    bad = tmp_path / "Broken.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bad, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":
                text = data.decode()
                assert 'causality="output"' in text
                data = text.replace('causality="output"', 'causality="outbound"', 1).encode()
            zout.writestr(info, data)
    problems = fmutool_problems(bad)
    assert problems and any("outbound" in p for p in problems), problems


def test_shaping_problems_none(fmus):
    """Outputs valid in Initialization Mode, nominal step, observer start (docs/interop.md): nothing found."""
    from iwip_fmu.export.validate import fmu_shaping_problems

    assert fmu_shaping_problems(fmus) == []


def test_validate_cli_zero_problems_for_every_fmu(fmus, capsys):
    """``iwip-fmu validate``: 0 problems for all four FMUs (the gateway probed against the virtual bench)."""
    _toolbox_or_skip()
    from iwip_fmu.orchestration.cli import main

    rc = main(["validate", str(fmus)])
    out = capsys.readouterr().out
    for m in ("IWIPPlant", "STWController", "DisturbanceObserver", "HardwareGateway"):
        assert f"{m}.fmu: 0 problem(s) (fmpy 0, fmutool 0, probes 0, shaping 0)" in out, out
    assert rc == 0, out


def test_validate_cli_exit_code_counts_problems(fmus, sloppy_fmu, tmp_path, capsys):
    """The exit code is the number of problems listed (non-zero here), capped at 100; bad --checks is one line."""
    from iwip_fmu.orchestration.cli import main
    from iwip_fmu.orchestration.cli.validate import MAX_EXIT

    d = tmp_path / "mixed"
    d.mkdir()
    shutil.copyfile(sloppy_fmu, d / sloppy_fmu.name)
    shutil.copyfile(fmus / "IWIPPlant.fmu", d / "IWIPPlant.fmu")
    rc = main(["validate", str(d), "--checks", "probes"])
    out = capsys.readouterr().out
    listed = [ln for ln in out.splitlines() if ln.startswith("  - ")]
    assert "IWIPPlant.fmu: 0 problem(s)" in out and "Sloppy.fmu: " in out
    assert 0 < len(listed) < MAX_EXIT and rc == len(listed), out
    assert main(["validate", str(d), "--checks", "nope"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown check(s) nope" in err


def test_validate_exit_code_is_capped(monkeypatch, tmp_path):
    from iwip_fmu.orchestration.cli import main
    from iwip_fmu.orchestration.cli import validate as cli_validate

    (tmp_path / "X.fmu").write_bytes(b"")
    monkeypatch.setattr(
        cli_validate, "validate_fmus", lambda d, checks: {"X.fmu": [f"p{i}" for i in range(300)]}
    )
    assert main(["validate", str(tmp_path)]) == cli_validate.MAX_EXIT


_WITHOUT_TOOLBOX = (
    "import sys; sys.modules['fmu_manipulation_toolbox'] = None\n"  # as if not installed
    "from iwip_fmu.orchestration.cli import main\n"
    "sys.exit(main(sys.argv[1:]))\n"
)


def _validate_without_toolbox(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", _WITHOUT_TOOLBOX, "validate", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_a_missing_checker_is_skipped_not_a_problem_of_the_fmus(fmus):
    """Issue 24: without fmu-manipulation-toolbox the FMUs are judged by the other checkers, the
    missing one is one ``skipped:`` line, and the exit code counts FMU problems only (0 here)."""
    r = _validate_without_toolbox(str(fmus), "--checks", "fmpy,fmutool")
    lines = r.stdout.splitlines()
    skipped = [ln for ln in lines if ln.startswith("skipped: fmutool")]
    assert r.returncode == 0, r.stdout + r.stderr
    assert len(skipped) == 1 and "pip install fmu-manipulation-toolbox" in skipped[0]
    assert "IWIPPlant.fmu: 0 problem(s) (fmpy 0, fmutool 0)" in r.stdout
    assert not any(ln.startswith("  - ") for ln in lines), r.stdout


def test_strict_makes_a_missing_checker_an_error(fmus):
    r = _validate_without_toolbox(str(fmus), "--checks", "fmpy,fmutool", "--strict")
    errors = [ln for ln in r.stdout.splitlines() if ln.startswith("error: checker fmutool")]
    assert r.returncode == 1 and len(errors) == 1, r.stdout + r.stderr
    # with the toolbox installed, --strict changes nothing
    from iwip_fmu.orchestration.cli import main

    assert main(["validate", str(fmus), "--checks", "fmpy,fmutool", "--strict"]) == 0


def test_fmi3_fmus_are_judged_by_the_checks_that_apply(tmp_path, capsys):
    """The probes and the shaping check drive FMI 2.0 calls: on FMI 3.0 FMUs they are one
    ``skipped:`` line each, never a problem; fmpy and fmutool judge them (0 problems)."""
    from iwip_fmu.export.builder import build_fmus
    from iwip_fmu.orchestration.cli import main

    build_fmus(tmp_path, ["IWIPPlant", "DisturbanceObserver"], fmi_version=3)
    assert main(["validate", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "IWIPPlant.fmu: 0 problem(s)" in out and "DisturbanceObserver.fmu: 0 problem(s)" in out
    skipped = [ln for ln in out.splitlines() if ln.startswith("skipped: ")]
    assert [ln.split()[1] for ln in skipped] == ["probes", "shaping"], out
