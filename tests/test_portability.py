"""Portable FMUs: the loader finds CPython 3.10-3.13 at run time (docs/portability.md).

The matrix: the FMUs, built once (by this interpreter), run

* in a native host (the ecos CLI) with each pyenv interpreter 3.10-3.13 in turn as the only
  one reachable: a private mount namespace (``unshare -m``) hides every other interpreter
  (tmpfs over the other pyenv versions and the pyenv shims, an empty file bound over
  every other ``python3*`` executable and ``libpython3*.so*`` in the system folders);
* in fmpy under each interpreter (the master run from the source tree);

and the paper scenario gives byte-identical results across the versions. A missing
interpreter, ``unshare``, ecos, gcc, mingw-w64 or wine is a failure under ``CI=true``
(scripts/setup.sh installs them), a skip elsewhere.
"""

from __future__ import annotations

import glob
import os
import re
import shutil
import stat
import subprocess
import sys
import textwrap
import time
import zipfile
from dataclasses import replace
from pathlib import Path

import pytest

pytestmark = pytest.mark.interop

ROOT = Path(__file__).resolve().parents[1]
VERSIONS = ("3.10", "3.11", "3.12", "3.13")
PYENV = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv"))


def _missing(reason: str):
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(
            f"in CI every interpreter and tool of the portability matrix must be installed: {reason}"
        )
    pytest.skip(reason)


def _interpreters() -> dict[str, Path]:
    """version -> pyenv installation folder (newest patch release of each minor)."""
    found: dict[str, Path] = {}
    for d in sorted(
        PYENV.glob("versions/3.*"), key=lambda p: [int(x) for x in re.findall(r"\d+", p.name)]
    ):
        m = re.fullmatch(r"(3\.\d+)\.\d+", d.name)
        if m and (d / "bin" / f"python{m[1]}").is_file():
            found[m[1]] = d
    return found


def _interpreter(version: str, need_fmpy: bool = False) -> Path:
    d = _interpreters().get(version)
    if d is None:
        _missing(f"no pyenv CPython {version} under {PYENV}/versions")
    lib = d / "lib" / f"libpython{version}.so.1.0"
    if not lib.is_file():
        _missing(
            f"{d} has no shared {lib.name} (pyenv needs PYTHON_CONFIGURE_OPTS=--enable-shared)"
        )
    mods = "numpy, fmpy" if need_fmpy else "numpy"
    proc = subprocess.run(
        [str(d / "bin" / "python3"), "-c", f"import {mods}"], capture_output=True, text=True
    )
    if proc.returncode != 0:
        _missing(
            f"CPython {version} lacks {mods} (scripts/setup.sh installs them): {proc.stderr.strip()[-200:]}"
        )
    return d


def _unshare_or_skip() -> None:
    if not shutil.which("unshare"):
        _missing("no unshare (util-linux)")
    proc = subprocess.run(["unshare", "-m", "true"], capture_output=True, text=True)
    if proc.returncode != 0:
        _missing(
            f"unshare -m does not work here (needs root or user namespaces): {proc.stderr.strip()}"
        )


@pytest.fixture(scope="module")
def ecos(tmp_path_factory) -> Path:
    """A copy of the ecos CLI outside every interpreter's folder (ecospy lives in this one's site-packages)."""
    from iwip_fmu.orchestration.studies.interop.tools import ToolMissing, ecos_executable

    try:
        exe = ecos_executable()
    except ToolMissing as e:
        _missing(str(e))
    copy = tmp_path_factory.mktemp("ecos") / "ecos"
    shutil.copy2(exe, copy)
    copy.chmod(copy.stat().st_mode | stat.S_IXUSR)
    proc = subprocess.run([str(copy), "--version"], capture_output=True, text=True)
    if proc.returncode != 0:
        _missing(f"ecos does not start: {proc.stderr.strip()[:200]} (apt-get install libtbb12)")
    return copy


def _system_pythons() -> list[str]:
    """Interpreters and libpythons outside pyenv that a search could find."""
    out = set()
    for pat in ("/usr/bin/python3*", "/usr/local/bin/python3*", "/bin/python3*"):
        out.update(p for p in glob.glob(pat) if re.fullmatch(r"python3(\.\d+)?", Path(p).name))
    for d in (
        "/usr/local/lib",
        "/usr/local/lib64",
        "/usr/lib64",
        "/usr/lib/x86_64-linux-gnu",
        "/usr/lib",
        "/lib64",
        "/lib/x86_64-linux-gnu",
    ):
        out.update(glob.glob(f"{d}/libpython3*.so*"))
    return sorted(p for p in out if os.path.exists(p))


def masked(
    keep: str | None,
    cmd: list[str],
    env: dict[str, str],
    tmp: Path,
    extra: str = "",
    timeout: float = 600,
) -> subprocess.CompletedProcess:
    """Run ``cmd`` in a private mount namespace where only pyenv's ``keep`` (None: no Python;
    ``"system"``: only the Debian one in /usr) is reachable."""
    _unshare_or_skip()
    keep_dir = _interpreters().get(keep) if keep else None
    empty = tmp / "empty"
    empty.write_bytes(b"")
    lines = ["set -e", "mount --make-rprivate /"]
    for d in sorted(PYENV.glob("versions/*")):
        if d != keep_dir and d.is_dir():
            lines.append(f"mount -t tmpfs tmpfs '{d}'")
    if (PYENV / "shims").is_dir():
        lines.append(f"mount -t tmpfs tmpfs '{PYENV / 'shims'}'")
    for f in _system_pythons() if keep != "system" else ():
        lines.append(f"mount --bind '{empty}' '{f}'")
    lines.append(extra)
    lines.append('exec "$@"')
    script = tmp / "mask.sh"
    script.write_text("\n".join(lines) + "\n")
    return subprocess.run(
        ["unshare", "-m", "bash", str(script), *cmd],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=tmp,
    )


# --------------------------------------------------------------------------- a probe FMU
PROBE = '''
import sys
from pythonfmu import Fmi2Slave, Fmi2Causality, Real
import numpy as np  # an extension module: the C API must be in the global scope

class PyProbe(Fmi2Slave):
    """y = 2 u + t; minor = the minor version of the Python the FMU runs in."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.u = 0.0
        self.y = 0.0
        self.minor = float(sys.version_info.minor)
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(Real("minor", causality=Fmi2Causality.output))

    def do_step(self, t, dt):
        self.y = float(np.float64(2.0) * self.u + t)
        return True
'''


@pytest.fixture(scope="module")
def probe_fmu(tmp_path_factory) -> Path:
    """A pythonfmu FMU that outputs which Python runs it, with the loader (Linux and win64)."""
    if not (shutil.which("gcc") or shutil.which("cc")):
        _missing("no C compiler: the loader is compiled at build time")
    from pythonfmu import FmuBuilder

    from iwip_fmu.export.loader import make_native_loadable

    d = tmp_path_factory.mktemp("probe")
    (d / "pyprobe.py").write_text(PROBE)
    fmu = Path(FmuBuilder.build_FMU(d / "pyprobe.py", dest=d))
    assert make_native_loadable(fmu) is True
    return fmu


def _ecos_probe(
    ecos: Path, fmu: Path, keep: str | None, tmp: Path, path: str, extra_env=None, extra_mount=""
):
    env = {"PATH": path, "HOME": str(tmp)}
    env.update(extra_env or {})
    csv = tmp / "PyProbe.csv"
    if csv.exists():
        csv.unlink()
    proc = masked(
        keep,
        [
            str(ecos),
            "simulate",
            "--path",
            str(fmu),
            "--stepSize",
            "0.1",
            "--stopTime",
            "1.05",
            "-l",
            "warn",
        ],
        env,
        tmp,
        extra_mount,
    )
    return proc, csv


def _probe_columns(csv: Path) -> dict[str, list[float]]:
    from iwip_fmu.orchestration.studies.interop.tools import read_ecos_csv

    _t, data = read_ecos_csv(csv)
    return {k.split(".", 1)[1]: list(v) for k, v in data.items()}


@pytest.mark.parametrize("version", VERSIONS)
def test_probe_fmu_in_ecos_with_only_this_python(probe_fmu, ecos, tmp_path, version):
    """Native host, one interpreter reachable: the FMU runs in exactly that one (3.11 = the
    build machine's path; the others = the python3 on PATH)."""
    d = _interpreter(version)
    proc, csv = _ecos_probe(ecos, probe_fmu, version, tmp_path, f"{d / 'bin'}:/usr/bin:/bin")
    assert proc.returncode == 0, proc.stderr[-2000:]
    cols = _probe_columns(csv)
    assert len(cols["y"]) == 11
    assert set(cols["minor"][1:]) == {float(version.split(".")[1])}, cols["minor"]
    assert cols["y"][1:] == pytest.approx([0.1 * k for k in range(10)], abs=1e-6)


@pytest.mark.parametrize("how", ["libpython", "interpreter", "usual-dir"])
def test_other_search_steps_find_python(probe_fmu, ecos, tmp_path, how):
    """IWIP_FMU_LIBPYTHON (a library or a python3) and /usr/local/lib, with no python3 on PATH."""
    d = _interpreter("3.13")
    lib = d / "lib" / "libpython3.13.so.1.0"
    env, mount = {}, ""
    if how == "libpython":
        env["IWIP_FMU_LIBPYTHON"] = str(lib)
    elif how == "interpreter":
        env["IWIP_FMU_LIBPYTHON"] = str(d / "bin" / "python3.13")
    else:
        mount = f"mount -t tmpfs tmpfs /usr/local/lib && ln -s '{lib}' /usr/local/lib/libpython3.13.so.1.0"
    proc, csv = _ecos_probe(ecos, probe_fmu, "3.13", tmp_path, "/usr/bin:/bin", env, mount)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert set(_probe_columns(csv)["minor"][1:]) == {13.0}


def test_no_python_is_one_clear_message(probe_fmu, ecos, tmp_path):
    """Nothing reachable: fmi2Instantiate returns NULL, one message naming what was searched and the fix; no crash."""
    proc, csv = _ecos_probe(ecos, probe_fmu, None, tmp_path, "/usr/bin:/bin")
    assert proc.returncode >= 0, f"killed by signal {-proc.returncode}"
    msgs = [ln for ln in proc.stderr.splitlines() if "fmi2Instantiate failed" in ln]
    assert len(msgs) == 1, proc.stderr
    m = msgs[0]
    for part in (
        "CPython 3.10-3.13",
        "Searched:",
        "IWIP_FMU_LIBPYTHON: not set",
        "the build machine's libpython",
        "python3 on PATH: none",
        "libpython3.13.so.1.0 .. libpython3.10.so.1.0",
        "Fix:",
    ):
        assert part in m, (part, m)


def test_iwip_fmu_libpython_set_but_wrong_stops_the_search(probe_fmu, ecos, tmp_path):
    proc, _ = _ecos_probe(
        ecos,
        probe_fmu,
        "3.12",
        tmp_path,
        f"{_interpreter('3.12') / 'bin'}:/usr/bin:/bin",
        {"IWIP_FMU_LIBPYTHON": "/nonexistent/libpython3.12.so.1.0"},
    )
    assert proc.returncode >= 0
    assert "IWIP_FMU_LIBPYTHON: /nonexistent/libpython3.12.so.1.0" in proc.stderr
    assert "nothing else was tried" in proc.stderr


# --------------------------------------------------------------------------- the paper scenario
@pytest.fixture(scope="module")
def paper_ecos(built_fmus, tmp_path_factory):
    """The paper scenario (Jacobi) as an SSP with its parameter set and an ecos command line."""
    from iwip_fmu.orchestration.scenario import load_scenario
    from iwip_fmu.orchestration.studies.interop.crosscheck import (
        make_scenario_ssp,
        pack_ssp_zip,
        scenario_actions,
        scenario_start_values,
    )
    from iwip_fmu.orchestration.studies.interop.tools import write_ecos_scenario

    out = tmp_path_factory.mktemp("paper_ecos")
    fmus = out / "fmus"
    fmus.mkdir()
    for p in built_fmus.values():
        shutil.copy2(p, fmus / p.name)
    sc = replace(load_scenario("paper_dostw"), scheme="jacobi")
    values = scenario_start_values(sc, fmus)
    _, folder, set_name = make_scenario_ssp(sc, fmus, out, values)
    ssp = pack_ssp_zip(folder)
    xml = write_ecos_scenario(scenario_actions(sc), sc.step, out / "ecos_scenario.xml")
    args = [
        "simulate",
        "--path",
        str(ssp),
        "--stepSize",
        repr(sc.step),
        "--stopTime",
        repr((sc.n_steps + 0.5) * sc.step),
        "-l",
        "warn",
        "--parameterSet",
        set_name,
        "--scenarioConfig",
        str(xml),
    ]
    return args, ssp.stem, sc.n_steps


@pytest.fixture(scope="module")
def paper_ecos_reference(paper_ecos, ecos, tmp_path_factory) -> bytes:
    """The ecos CSV of the paper scenario with every interpreter reachable (this machine as it is)."""
    args, stem, n = paper_ecos
    d = tmp_path_factory.mktemp("ecos_ref")
    proc = subprocess.run(
        [str(ecos), *args],
        cwd=d,
        capture_output=True,
        text=True,
        timeout=900,
        env={"PATH": "/usr/bin:/bin", "HOME": str(d)},
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    data = (d / f"{stem}.csv").read_bytes()
    assert data.count(b"\n") == n + 2  # header, k = 0..n
    return data


@pytest.mark.slow
@pytest.mark.parametrize("version", VERSIONS)
def test_paper_scenario_in_ecos_is_identical_with_each_python(
    paper_ecos, paper_ecos_reference, ecos, tmp_path, version
):
    args, stem, _n = paper_ecos
    d = _interpreter(version)
    proc = masked(
        version,
        [str(ecos), *args],
        {"PATH": f"{d / 'bin'}:/usr/bin:/bin", "HOME": str(tmp_path)},
        tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / f"{stem}.csv").read_bytes() == paper_ecos_reference


@pytest.mark.slow
def test_paper_scenario_in_ecos_with_debians_python_only(
    paper_ecos, paper_ecos_reference, ecos, tmp_path
):
    """The distribution's Python (apt's python3 and libpython3.X, no numpy, no pip packages) is enough
    for the project's FMUs: they import no numpy at run time."""
    import glob as _glob

    libs = _glob.glob("/usr/lib/x86_64-linux-gnu/libpython3.1[0-3].so.1.0")
    if not (Path("/usr/bin/python3").is_file() and libs):
        _missing(
            "no Debian python3 with its shared libpython3.1X (apt-get install python3 libpython3.11)"
        )
    args, stem, _n = paper_ecos
    proc = masked(
        "system", [str(ecos), *args], {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}, tmp_path
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / f"{stem}.csv").read_bytes() == paper_ecos_reference


RUNNER = textwrap.dedent("""
    import sys
    sys.path.insert(0, {src!r})
    if sys.version_info < (3, 11):  # the master reads TOML with tomllib (3.11+): tomli is the same parser
        import tomli
        sys.modules["tomllib"] = tomli
    import iwip_fmu
    iwip_fmu.__path__.append({root!r})  # iwip_fmu.orchestration, iwip_fmu.fmus as in the installed layout
    from iwip_fmu.orchestration.cli import main
    sys.exit(main(sys.argv[1:]))
""")


@pytest.fixture(scope="module")
def runner(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("runner") / "run_iwip.py"
    p.write_text(RUNNER.format(src=str(ROOT / "src"), root=str(ROOT)))
    return p


@pytest.fixture(scope="module")
def paper_fmpy_reference(built_fmus, tmp_path_factory) -> bytes:
    """results.csv of the paper scenario in the fmpy master in this interpreter."""
    from iwip_fmu.orchestration.master import run_scenario
    from iwip_fmu.orchestration.scenario import load_scenario

    out = tmp_path_factory.mktemp("fmpy_ref")
    run_scenario(
        load_scenario("paper_dostw"), out_dir=out, fmu_dir=next(iter(built_fmus.values())).parent
    )
    return (out / "results.csv").read_bytes()


@pytest.mark.slow
@pytest.mark.parametrize("version", VERSIONS)
def test_paper_scenario_in_fmpy_is_identical_under_each_python(
    built_fmus, paper_fmpy_reference, runner, tmp_path, version
):
    """The master (fmpy) under each interpreter on the FMUs built once: results.csv byte-identical."""
    d = _interpreter(version, need_fmpy=True)
    if version == "3.10":
        proc = subprocess.run(
            [str(d / "bin" / "python3"), "-c", "import tomli"], capture_output=True
        )
        if proc.returncode != 0:
            _missing(
                "CPython 3.10 lacks tomli, which the master needs there (scripts/setup.sh installs it)"
            )
    fmu_dir = next(iter(built_fmus.values())).parent
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    proc = subprocess.run(
        [
            str(d / "bin" / "python3"),
            str(runner),
            "run",
            "paper_dostw",
            "--out",
            str(tmp_path / "out"),
            "--fmu-dir",
            str(fmu_dir),
            "--no-figure",
            "-q",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "out" / "results.csv").read_bytes() == paper_fmpy_reference


@pytest.mark.parametrize("version", VERSIONS)
def test_probe_fmu_in_fmpy_under_each_python(probe_fmu, tmp_path, version):
    d = _interpreter(version, need_fmpy=True)
    code = (
        "import sys; from fmpy import simulate_fmu; "
        f"r = simulate_fmu({str(probe_fmu)!r}, stop_time=1.0, output_interval=0.1, validate=False); "
        "print([float(x) for x in sorted(set(r['minor'][1:]))], float(r['y'][-1]))"
    )
    proc = subprocess.run(
        [str(d / "bin" / "python3"), "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split("]")[0] == f"[{float(version.split('.')[1])!r}"
    assert float(proc.stdout.split("]")[1]) == pytest.approx(0.9, abs=1e-12)


# --------------------------------------------------------------------------- glibc
def test_loader_needs_no_newer_glibc_than_pythonfmu(built_fmus):
    """The loader's floor (symbol versions) is at most pythonfmu's; the ELF reader agrees with objdump -T."""
    from iwip_fmu.export.doctor import required, version_key

    fmu = built_fmus["IWIPPlant"]
    with zipfile.ZipFile(fmu) as zf:
        loader = zf.read("binaries/linux64/IWIPPlant.so")
        real = zf.read("binaries/linux64/IWIPPlant_pythonfmu.so")
    need_loader, need_real = required(loader), required(real)
    assert need_real == "GLIBC_2.32"  # pythonfmu 0.7.0's binary (measured; the docs quote it)
    assert version_key(need_loader) <= version_key(need_real), (need_loader, need_real)
    assert need_loader == "GLIBC_2.17", (
        need_loader
    )  # clock_gettime@GLIBC_2.17; dlopen & co. pinned to 2.2.5
    if shutil.which("objdump"):
        for data, need in ((loader, need_loader), (real, need_real)):
            f = Path(fmu).with_suffix(".tmp.so")
            f.write_bytes(data)
            try:
                dump = subprocess.run(
                    ["objdump", "-T", str(f)], capture_output=True, text=True
                ).stdout
            finally:
                f.unlink()
            versions = set(re.findall(r"\((GLIBC_[\d.]+)\)", dump)) | set(
                re.findall(r"\s(GLIBC_[\d.]+)\s", dump)
            )
            assert max(versions, key=version_key) == need


# --------------------------------------------------------------------------- doctor
def test_doctor_on_a_good_machine(built_fmus):
    from iwip_fmu.export.doctor import doctor
    from iwip_fmu.export.loader import LOADER_MARKER

    lines, problems = doctor([built_fmus["IWIPPlant"]])
    text = "\n".join(lines)
    assert problems == 0, text
    rev = LOADER_MARKER.decode().rsplit(" ", 1)[-1]
    assert f"linux64: IWIPPlant.so (loader {rev}), IWIPPlant_pythonfmu.so (pythonfmu)" in text
    assert "via the build machine's libpython" in text, text  # read from resources/iwip_python.txt
    assert "imports the FMU's module: yes" in text
    assert re.search(
        r"Python for a native host: CPython 3\.\d+ /\S+libpython3\.\d+\.so\.1\.0", text
    ), text
    assert "IWIPPlant_pythonfmu.so: needs glibc 2.32, libstdc++ GLIBCXX_3.4.30" in text


def test_each_fmu_states_the_supported_range(built_fmus):
    from fmpy import read_model_description

    from iwip_fmu.export.loader import DESCRIPTION_NOTE, make_native_loadable

    for fmu in built_fmus.values():
        desc = read_model_description(str(fmu)).description
        assert desc.endswith(DESCRIPTION_NOTE) and desc.count("CPython 3.10-3.13") == 1, desc
        assert make_native_loadable(fmu) is False  # idempotent: patched once, note once


@pytest.fixture(scope="module")
def fmi3_fmus(tmp_path_factory) -> dict[str, Path]:
    from iwip_fmu.export.builder import build_fmus

    return build_fmus(
        tmp_path_factory.mktemp("fmi3"), ["IWIPPlant", "STWController"], fmi_version=3
    )


def test_fmi3_fmus_get_the_same_note_and_loaders(fmi3_fmus):
    """FMI 3.0 FMUs: the same description note as FMI 2.0 (issue 24 item 4), from the one patch
    path, with the FMI 3.0 loaders for x86_64-linux and x86_64-windows."""
    from fmpy import read_model_description

    from iwip_fmu.export.loader import VERSIONS, description_note, make_native_loadable

    note = description_note(3)
    assert note.replace("glibc 2.17 and GCC 6's", "glibc 2.32 and GCC 12's") == description_note(2)
    for name, fmu in fmi3_fmus.items():
        desc = read_model_description(str(fmu)).description
        assert desc.endswith(note) and desc.count("CPython 3.10-3.13") == 1, desc
        with zipfile.ZipFile(fmu) as zf:
            for folder, ext in (("x86_64-linux", "so"), ("x86_64-windows", "dll")):
                assert VERSIONS[3].marker in zf.read(f"binaries/{folder}/{name}.{ext}")
                assert f"binaries/{folder}/{name}_pythonfmu.{ext}" in zf.namelist()
        assert make_native_loadable(fmu) is False  # idempotent


def test_a_loader_that_cannot_be_had_is_said_once_and_not_promised(
    probe_fmu, tmp_path, monkeypatch, capsys
):
    """No prebuilt loader and no mingw: the build says once what is missing and what the FMUs
    lack; an FMU patched then keeps pythonfmu's own DLL and its note does not promise Windows."""
    from fmpy import read_model_description

    from iwip_fmu.export import loader

    monkeypatch.setattr(loader, "PREBUILT_DIR", tmp_path / "no-prebuilt")
    monkeypatch.setattr(loader, "mingw_compiler", lambda: None)
    monkeypatch.setattr(loader, "_said", set())
    for i in range(2):
        lib = loader.compile_loader(tmp_path / f"loader{i}.so")
        assert lib.is_file() and not loader.win64_loader_path(lib).exists()
    err = capsys.readouterr().err
    assert err.count("no win64 loader for the FMI 2.0 FMUs") == 1, err
    assert "x86_64-w64-mingw32-gcc" in err and "imports python3.dll" in err, err
    # an FMU of pythonfmu's own binaries (the probe's, restored), patched without a win64 loader
    raw = tmp_path / "PyProbe.fmu"
    with zipfile.ZipFile(probe_fmu) as zin, zipfile.ZipFile(raw, "w") as zout:
        for info in zin.infolist():
            name = info.filename
            if name in ("binaries/linux64/PyProbe.so", "binaries/win64/PyProbe.dll"):
                continue
            data = zin.read(info)
            info.filename = name.replace("_pythonfmu.", ".")
            zout.writestr(info, data)
    assert loader.make_native_loadable(raw, loader=lib) is True
    desc = read_model_description(str(raw)).description
    assert desc.endswith(loader.description_note(2, ("linux64",))) and "Windows" not in desc, desc
    with zipfile.ZipFile(raw) as zf:
        assert "binaries/win64/PyProbe_pythonfmu.dll" not in zf.namelist()
        assert loader.LOADER_FAMILY not in zf.read("binaries/win64/PyProbe.dll")


def test_doctor_counts_an_old_glibc_as_a_problem(built_fmus):
    from iwip_fmu.export.doctor import diagnose_fmu

    d = diagnose_fmu(built_fmus["IWIPPlant"], glibc="GLIBC_2.31", glibcxx="GLIBCXX_3.4.28")
    whats = [w for w, _fix in d.problems]
    assert any(
        "IWIPPlant_pythonfmu.so needs GLIBC_2.32, this machine has GLIBC_2.31" in w for w in whats
    ), whats
    assert any("GLIBCXX_3.4.30" in w for w in whats), whats
    assert not any("IWIPPlant.so needs" in w for w in whats)  # the loader (2.17) is fine on 2.31


def test_doctor_cli_exit_code_is_the_number_of_problems(built_fmus, probe_fmu, tmp_path):
    """IWIP_FMU_LIBPYTHON names Debian's python3, which has no numpy: the doctor says which Python a
    native host would load and that it cannot import the probe FMU's module (it imports numpy); the
    plant FMU imports no numpy and has no problem there: exit code 1."""
    if not Path("/usr/bin/python3").is_file():
        _missing("no /usr/bin/python3 (Debian's) to point IWIP_FMU_LIBPYTHON at")
    if (
        subprocess.run(["/usr/bin/python3", "-c", "import numpy"], capture_output=True).returncode
        == 0
    ):
        pytest.skip("Debian's python3 has numpy here: no import problem to provoke")
    fmus = [str(built_fmus["IWIPPlant"]), str(probe_fmu)]
    env = dict(os.environ, IWIP_FMU_LIBPYTHON="/usr/bin/python3")
    proc = subprocess.run(
        [sys.executable, "-m", "iwip_fmu.orchestration.cli", "doctor", *fmus],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env=env,
    )
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert proc.stdout.count("PROBLEM:") == 1
    assert (
        "cannot import the FMU's module pyprobe: ModuleNotFoundError: No module named 'numpy'"
        in proc.stdout
    ), proc.stdout
    assert proc.stdout.count("via IWIP_FMU_LIBPYTHON (/usr/bin/python3)") == 2
    proc = subprocess.run(
        [sys.executable, "-m", "iwip_fmu.orchestration.cli", "doctor", str(tmp_path / "nope.fmu")],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1 and "nope.fmu" in proc.stderr, (
        proc.stderr
    )


# --------------------------------------------------------------------------- win64 under wine
WIN_HOST = r"""
#include <stdio.h>
#include <stdarg.h>
#include <string.h>
#include <windows.h>
typedef void (*logger_t)(void *, const char *, int, const char *, const char *, ...);
typedef struct { logger_t logger; void *alloc; void *free_; void *step; void *env; } callbacks_t;
static int n_messages = 0;
static void logger(void *env, const char *name, int status, const char *cat, const char *fmt, ...)
{
    va_list ap;
    n_messages++;
    printf("LOG status=%d category=%s: ", status, cat);
    va_start(ap, fmt);
    vprintf(fmt, ap);
    va_end(ap);
    printf("\n");
}
int main(int argc, char **argv)
{
    HMODULE h = LoadLibraryA(argv[1]);
    int i, missing = 0;
    if (!h) { printf("LOADFAIL %lu\n", GetLastError()); return 2; }
    if (argc > 2 && strcmp(argv[2], "--probe") == 0) { /* the doctor's dry run of the search */
        static char buf[65536];
        int (*probe)(char *, size_t) = (int (*)(char *, size_t))GetProcAddress(h, "iwip_loader_probe");
        printf("PROBE %d\n%s", probe ? probe(buf, sizeof buf) : -1, buf);
        return 0;
    }
    for (i = 2; i < argc; i++)
        if (!GetProcAddress(h, argv[i])) { printf("MISSING %s\n", argv[i]); missing++; }
    printf("EXPORTS %d/%d\n", argc - 2 - missing, argc - 2);
    printf("VERSION %s\n", ((const char *(*)(void))GetProcAddress(h, "fmi2GetVersion"))());
    printf("TYPES %s\n", ((const char *(*)(void))GetProcAddress(h, "fmi2GetTypesPlatform"))());
    {
        callbacks_t cb = {logger, calloc, free, NULL, NULL};
        void *(*inst)(const char *, int, const char *, const char *, const callbacks_t *, int, int) =
            (void *(*)(const char *, int, const char *, const char *, const callbacks_t *, int, int))
                GetProcAddress(h, "fmi2Instantiate");
        void *c = inst("probe", 1, "{guid}", "file:///C:/nowhere", &cb, 0, 0);
        printf("INSTANCE %s messages=%d\n", c ? "non-NULL" : "NULL", n_messages);
    }
    return 0;
}
"""


FAKE_PYTHON = r"""
#include <windows.h>
/* stands in for python3X.dll in the search test: what the loader asks before loading pythonfmu's DLL */
__declspec(dllexport) const char *Py_GetVersion(void) { return "3.12.9 (fake)"; }
__declspec(dllexport) int Py_IsInitialized(void) { return 0; }
__declspec(dllexport) void Py_SetPythonHome(const wchar_t *home) { (void)home; }
"""


def _dll_exports(path: Path) -> list[str]:
    dump = subprocess.run(
        ["x86_64-w64-mingw32-objdump", "-p", str(path)], capture_output=True, text=True
    ).stdout
    table = (
        dump.split("[Ordinal/Name Pointer] Table", 1)[1]
        if "[Ordinal/Name Pointer] Table" in dump
        else ""
    )
    return re.findall(r"^\s*\[\s*\d+\]\s+(\w+)", table, re.MULTILINE)


def test_win64_loader_under_wine(probe_fmu, tmp_path):
    """The win64 loader: loads, exports every fmi2* function of pythonfmu's DLL, answers fmi2GetVersion
    and fmi2GetTypesPlatform, and without a Windows Python fmi2Instantiate is NULL with the message.
    (The Python side on Windows is not tested: there is no Windows Python here.)"""
    cc = shutil.which("x86_64-w64-mingw32-gcc")
    if not cc:
        _missing("no x86_64-w64-mingw32-gcc (apt-get install gcc-mingw-w64-x86-64)")
    wine = shutil.which("wine") or shutil.which("wine64")
    if not wine:
        _missing("no wine (apt-get install wine)")
    with zipfile.ZipFile(probe_fmu) as zf:
        names = zf.namelist()
        assert (
            "binaries/win64/PyProbe.dll" in names
            and "binaries/win64/PyProbe_pythonfmu.dll" in names
        )
        for n in ("binaries/win64/PyProbe.dll", "binaries/win64/PyProbe_pythonfmu.dll"):
            (tmp_path / Path(n).name).write_bytes(zf.read(n))
    expected = [n for n in _dll_exports(tmp_path / "PyProbe_pythonfmu.dll") if n.startswith("fmi2")]
    assert len(expected) == 34, expected  # every FMI 2 co-simulation function pythonfmu exports
    ours = _dll_exports(tmp_path / "PyProbe.dll")
    assert set(expected) <= set(ours), set(expected) - set(ours)
    imports = subprocess.run(
        ["x86_64-w64-mingw32-objdump", "-p", str(tmp_path / "PyProbe.dll")],
        capture_output=True,
        text=True,
    ).stdout
    assert sorted(re.findall(r"DLL Name: (\S+)", imports)) == [
        "ADVAPI32.dll",
        "KERNEL32.dll",
        "msvcrt.dll",
    ]
    (tmp_path / "host.c").write_text(WIN_HOST)
    subprocess.run(
        [cc, "-O1", "-o", str(tmp_path / "host.exe"), str(tmp_path / "host.c")], check=True
    )
    env = {
        "PATH": "/usr/bin:/bin",
        "HOME": str(tmp_path),
        "WINEPREFIX": str(tmp_path / "wineprefix"),
        "WINEDEBUG": "-all",
        "WINEDLLOVERRIDES": "mscoree,mshtml=",
    }
    t0 = time.perf_counter()
    proc = subprocess.run(
        [wine, str(tmp_path / "host.exe"), "PyProbe.dll", *expected],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    wall = time.perf_counter() - t0
    print(f"wine (fresh prefix) ran the win64 check in {wall:.1f} s")
    out = proc.stdout
    assert proc.returncode == 0, out + proc.stderr[-2000:]
    assert f"EXPORTS {len(expected)}/{len(expected)}" in out, out
    assert "VERSION 2.0" in out and "TYPES default" in out, out
    assert "INSTANCE NULL messages=1" in out, out
    log = next(ln for ln in out.splitlines() if ln.startswith("LOG"))
    assert log.startswith("LOG status=3 category=logStatusError:"), log
    for part in (
        "CPython 3.10-3.13",
        "python3X.dll",
        "IWIP_FMU_LIBPYTHON: not set",
        "the folders of PATH: none",
        "PythonCore",
        "Fix:",
    ):
        assert part in log, (part, log)


def test_win64_search_steps_under_wine(probe_fmu, tmp_path):
    """PATH, the PEP 514 registry key and IWIP_FMU_LIBPYTHON each lead the win64 loader's search to a
    python312.dll (a stand-in exporting Py_GetVersion: no Windows CPython exists here), seen through
    the dry run ``iwip_loader_probe``; the real load then goes through the stand-in and pythonfmu's
    DLL up to pythonfmu's first Python call. Running Python on Windows stays untested."""
    cc = shutil.which("x86_64-w64-mingw32-gcc")
    wine = shutil.which("wine") or shutil.which("wine64")
    if not cc or not wine:
        _missing("no x86_64-w64-mingw32-gcc or wine (apt-get install gcc-mingw-w64-x86-64 wine)")
    with zipfile.ZipFile(probe_fmu) as zf:
        for n in ("binaries/win64/PyProbe.dll", "binaries/win64/PyProbe_pythonfmu.dll"):
            (tmp_path / Path(n).name).write_bytes(zf.read(n))
    fake = tmp_path / "fakepy"
    fake.mkdir()
    (tmp_path / "fake.c").write_text(FAKE_PYTHON)
    (tmp_path / "host.c").write_text(WIN_HOST)
    for out in ("python312.dll", "python3.dll"):
        subprocess.run([cc, "-shared", "-o", str(fake / out), str(tmp_path / "fake.c")], check=True)
    subprocess.run(
        [cc, "-O1", "-o", str(tmp_path / "host.exe"), str(tmp_path / "host.c")], check=True
    )
    winfake = "Z:" + str(fake).replace("/", "\\")
    base = {
        "PATH": "/usr/bin:/bin",
        "HOME": str(tmp_path),
        "WINEPREFIX": str(tmp_path / "wineprefix"),
        "WINEDEBUG": "-all",
        "WINEDLLOVERRIDES": "mscoree,mshtml=",
    }

    def run(extra: dict[str, str], *args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [wine, str(tmp_path / "host.exe"), "PyProbe.dll", *args],
            cwd=tmp_path,
            env={**base, **extra},
            capture_output=True,
            text=True,
            timeout=600,
        )

    def probe(extra: dict[str, str]) -> dict[str, str]:
        proc = run(extra, "--probe")
        assert proc.returncode == 0 and "PROBE 1" in proc.stdout, proc.stdout + proc.stderr[-2000:]
        return dict(ln.split("=", 1) for ln in proc.stdout.splitlines()[1:] if "=" in ln)

    found = probe({"WINEPATH": winfake})
    assert (found["version"], found["via"]) == ("3.12", "the folders of PATH"), found
    assert found["lib"].lower() == (winfake + "\\python312.dll").lower(), found
    found = probe({"IWIP_FMU_LIBPYTHON": winfake + "\\python312.dll"})
    assert found["via"] == "IWIP_FMU_LIBPYTHON", found
    proc = run({})
    assert "found none it can use" in proc.stdout, proc.stdout
    subprocess.run(
        [
            wine,
            "reg",
            "add",
            "HKCU\\Software\\Python\\PythonCore\\3.12\\InstallPath",
            "/ve",
            "/d",
            winfake,
            "/f",
        ],
        cwd=tmp_path,
        env=base,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    found = probe({})
    assert found["via"] == "the registry (HKCU PythonCore\\3.12)", found
    # The real load: the stand-in python312.dll and the python3.dll beside it are loaded, pythonfmu's DLL
    # loads against that python3.dll and fmi2Instantiate reaches it: its first Python call is a
    # function the stand-in lacks (wine stops there). So the chain up to Python is exercised.
    proc = run({})
    assert "python3.dll.Py_Initialize" in proc.stderr, proc.stdout + proc.stderr[-2000:]
