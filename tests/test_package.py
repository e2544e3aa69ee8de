"""The package as a user gets it: a wheel (not editable) installed into a new virtual
environment, used from an empty folder (issue 18 item 7), on a machine without a C compiler
(issue 24 item 1): the wheel carries the FMUs' loaders prebuilt (``setup.py``'s build step), so
``iwip-fmu build`` runs on a ``PATH`` with no ``gcc``, ``cc`` or mingw and still gives every FMU
the project's Linux and win64 loaders.

The venv sees the test machine's site-packages for the third-party dependencies (nothing is
fetched), but ``iwip_fmu`` itself must come from the wheel: the test checks where it imports
from, that no top-level ``orchestration`` package exists, and that nothing is written inside
the installed package.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest
from test_results_pinned import PINNED

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd, cwd, timeout=600):
    r = subprocess.run(
        [str(c) for c in cmd],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")},
    )
    assert r.returncode == 0, f"{cmd}: rc={r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


def _tree(folder: Path) -> dict[str, int]:
    return {
        str(p.relative_to(folder)): p.stat().st_mtime_ns
        for p in folder.rglob("*")
        if "__pycache__" not in p.parts
    }


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"  # a copy: an in-tree build would leave build/ in the checkout
    skip = {ROOT / "build", ROOT / "fmus" / "build", ROOT / "out", ROOT / "results", ROOT / ".git"}

    def ignore(folder, names):
        return [
            n
            for n in names
            if Path(folder) / n in skip
            or n in ("__pycache__", ".pytest_cache")
            or n.endswith((".egg-info", ".fmu"))
        ]

    shutil.copytree(ROOT, src, ignore=ignore)
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            tmp / "dist",
            src,
        ],
        cwd=tmp,
    )
    (wheel,) = (tmp / "dist").glob("iwip_fmu-*.whl")
    env_dir = tmp / "venv"
    venv.EnvBuilder(system_site_packages=True, with_pip=False, symlinks=True).create(env_dir)
    py = env_dir / "bin" / "python"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            py,
            "install",
            "--no-deps",
            "--no-index",
            "-q",
            wheel,
        ],
        cwd=tmp,
    )
    site = Path(
        _run(
            [py, "-c", "import iwip_fmu, os; print(os.path.dirname(iwip_fmu.__file__))"], cwd=tmp
        ).stdout.strip()
    )
    return env_dir, site, wheel


#: compilers the build must not need (and, on the test's PATH, cannot find)
COMPILER = re.compile(
    r"^(cc|c\+\+|c89|c99|cpp|gcc|g\+\+|tcc|clang.*|gcc-.*|g\+\+-.*|.*-gcc(-.*)?|.*-g\+\+(-.*)?|.*-cc|.*mingw.*)$"
)


def _path_without_compilers(env_dir: Path, tmp: Path) -> str:
    """A PATH: the venv's bin, then one folder linking every other program on PATH but compilers."""
    bin_dir = tmp / "bin-no-cc"
    bin_dir.mkdir()
    for folder in os.environ.get("PATH", "").split(os.pathsep):
        if not folder or not os.path.isdir(folder):
            continue
        for exe in Path(folder).iterdir():
            dest = bin_dir / exe.name
            if COMPILER.match(exe.name) or dest.exists() or not os.access(exe, os.X_OK):
                continue
            dest.symlink_to(exe)
    return f"{env_dir / 'bin'}{os.pathsep}{bin_dir}"


def test_wheel_is_what_imports(installed, tmp_path):
    env_dir, site, _ = installed
    py = env_dir / "bin" / "python"
    assert site.is_relative_to(env_dir), f"iwip_fmu imports from {site}, not the wheel in {env_dir}"
    assert (site / "orchestration" / "scenarios" / "paper_dostw.toml").is_file()
    assert (site / "fmus" / "iwip_plant.py").is_file()
    for v in (2, 3):  # the loaders, prebuilt, with the hash of the sources they come from
        for lib in (f"loader{v}-linux64.so", f"loader{v}-win64.dll"):
            assert (site / "native" / "prebuilt" / lib).is_file(), lib
            assert (site / "native" / "prebuilt" / f"{lib}.sha256").is_file(), lib
    # every package of the source tree is in the wheel (pyproject's list is explicit)
    sources = {"src/iwip_fmu": site, "orchestration": site / "orchestration", "fmus": site / "fmus"}
    for rel, dest in sources.items():
        for init in (ROOT / rel).rglob("__init__.py"):
            if "build" in init.relative_to(ROOT / rel).parts[:-1] and rel != "src/iwip_fmu":
                continue
            sub = init.parent.relative_to(ROOT / rel)
            assert (dest / sub / "__init__.py").is_file(), (
                f"package {rel}/{sub} is missing from the wheel"
            )
    r = subprocess.run(
        [py, "-c", "import orchestration"], cwd=tmp_path, capture_output=True, text=True
    )
    assert r.returncode != 0 and "No module named 'orchestration'" in r.stderr


def test_build_validate_run_from_an_empty_folder(installed, tmp_path):
    """No compiler on PATH: build, validate (exit 0) and run; the FMUs carry the project's loaders."""
    env_dir, site, _ = installed
    exe = env_dir / "bin" / "iwip-fmu"
    before = _tree(site)
    work = tmp_path / "empty"
    work.mkdir()
    path = _path_without_compilers(env_dir, tmp_path)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "CC")}
    env["PATH"] = path
    check = subprocess.run(
        ["sh", "-c", "command -v gcc cc x86_64-w64-mingw32-gcc"], env=env, capture_output=True
    )
    assert check.stdout == b"", check.stdout  # the build really has no compiler

    def run(*args):
        r = subprocess.run(
            [str(exe), *args], cwd=work, env=env, capture_output=True, text=True, timeout=900
        )
        assert r.returncode == 0, (
            f"{args}: rc={r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
        )
        return r

    r = run("build")
    assert "no linux64 loader" not in r.stderr and "no win64 loader" not in r.stderr, r.stderr
    fmus = sorted((work / "fmus" / "build").glob("*.fmu"))
    assert [p.name for p in fmus] == [
        "DisturbanceObserver.fmu",
        "HardwareGateway.fmu",
        "IWIPPlant.fmu",
        "STWController.fmu",
    ]
    objdump = shutil.which("x86_64-w64-mingw32-objdump")
    for fmu in fmus:
        _check_loaders(fmu, tmp_path, objdump)
    r = run("validate")
    assert r.stdout.count("0 problem(s)") == 4, r.stdout
    run("run", "paper_dostw", "--no-figure", "--quiet")
    digest = hashlib.sha256((work / "out" / "paper_dostw" / "results.csv").read_bytes()).hexdigest()
    assert digest == PINNED[("paper_dostw", "gauss-seidel")]
    assert _tree(site) == before, "something was written inside the installed package"


def _check_loaders(fmu: Path, tmp: Path, objdump: str | None) -> None:
    """The FMU's Linux and win64 binaries are the project's loaders; the win64 one exports every
    fmi2* function pythonfmu's DLL exports and imports no python3*.dll."""
    import zipfile

    from iwip_fmu.export.loader import BUILD_INFO, LOADER_MARKER

    ident = fmu.stem
    with zipfile.ZipFile(fmu) as zf:
        names = set(zf.namelist())
        assert LOADER_MARKER in zf.read(f"binaries/linux64/{ident}.so")
        assert LOADER_MARKER in zf.read(f"binaries/win64/{ident}.dll")
        assert f"binaries/win64/{ident}_pythonfmu.dll" in names
        info = zf.read(f"resources/{BUILD_INFO}").decode()
        assert "libpython=" in info and "executable=" in info
        binary = zf.read(f"binaries/linux64/{ident}.so")
        assert os.path.realpath(sys.executable).encode() not in binary  # data, not in the binary
        if objdump is None:
            if os.environ.get("CI") == "true":
                pytest.fail("CI: no x86_64-w64-mingw32-objdump (binutils-mingw-w64-x86-64)")
            return
        d = tmp / f"dll_{ident}"
        d.mkdir()
        for n in (f"{ident}.dll", f"{ident}_pythonfmu.dll"):
            (d / n).write_bytes(zf.read(f"binaries/win64/{n}"))
    ours, theirs = (
        subprocess.run([objdump, "-p", str(d / n)], capture_output=True, text=True).stdout
        for n in (f"{ident}.dll", f"{ident}_pythonfmu.dll")
    )

    def exports(dump):
        table = dump.split("[Ordinal/Name Pointer] Table", 1)[-1]
        return set(re.findall(r"^\s*\[\s*\d+\]\s+(fmi2\w+)", table, re.MULTILINE))

    assert exports(theirs) and exports(theirs) <= exports(ours), exports(theirs) - exports(ours)
    imports = re.findall(r"DLL Name: (\S+)", ours)
    assert not [i for i in imports if i.lower().startswith("python3")], imports


def test_auditwheel_policy(installed):
    """The wheel's manylinux policy (auditwheel show): glibc 2.17, the loaders' floor."""
    _, _, wheel = installed
    aw = shutil.which("auditwheel")
    if not aw:
        if os.environ.get("CI") == "true":
            pytest.fail("CI: auditwheel not installed (pip install auditwheel)")
        pytest.skip("auditwheel not installed")
    r = subprocess.run([aw, "show", str(wheel)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    print(r.stdout)
    assert '"manylinux_2_17_x86_64"' in " ".join(r.stdout.split()), r.stdout


def test_cli_error_is_one_line_without_traceback(installed, tmp_path):
    env_dir, _, _ = installed
    r = subprocess.run(
        [env_dir / "bin" / "iwip-fmu", "run", "no_such_scenario"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode != 0
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "no_such_scenario" in r.stderr
