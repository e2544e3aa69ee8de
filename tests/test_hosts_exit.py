"""Processes that host the FMUs exit cleanly, and native threads pay no thread state per call (issue 22).

* One Python process hosts the FMUs in fmpy (the project's master), ecospy and libcosim, then
  exits: exit code 0, no heap-corruption message. Before the loader's exit handler (PythonFMU
  #229: pythonfmu's C++ exit handlers destroy its interpreter pointer, then its ELF destructor
  releases it again) such a process ended in ``corrupted double-linked list`` now and then:
  ecospy and libcosim load their own copies of the FMU libraries, which the master's atexit
  hook does not know.
* A plain C program (``tests/native_threads.c``: no Python in the process) steps instances
  from several threads at once, in two rounds of threads that end, frees one instance from
  another thread than its creator and never frees another: exit code 0, the same outputs in
  every thread, under valgrind no invalid read or write (FMI 2.0 and 3.0), and ``strace``
  counts almost no ``munmap`` per FMI call (before the lasting thread state: one per call).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest

pytestmark = pytest.mark.interop

HERE = Path(__file__).resolve().parent
ENV = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}

CHILD = r"""
import sys
from dataclasses import replace
from pathlib import Path

from iwip_fmu.orchestration.master import Master, start_values
from iwip_fmu.orchestration.scenario import load_scenario
from iwip_fmu.orchestration.studies.interop.crosscheck import make_scenario_ssp, scenario_actions
from iwip_fmu.orchestration.studies.interop.tools import run_libcosim

fmus, tmp = Path(sys.argv[1]), Path(sys.argv[2])
sc = replace(load_scenario("paper_dostw"), scheme="jacobi", stop_time=0.2)
m = Master(fmu_dir=fmus)
r = m.run(sc, figure=False)
_, folder, set_name = make_scenario_ssp(sc, fmus, tmp, start_values(m, sc))
from ecospy.EcosSimulation import EcosSimulation

sim = EcosSimulation(step_size=sc.step, ssp_path=str(folder))
sim.init(parameter_set=set_name)
sim.step(sc.n_steps)
sim.terminate()
sim.free()
_, data = run_libcosim(folder, sc.step, sc.n_steps, ["plant.theta1"], scenario_actions(sc))
print("hosted", r.n_steps, len(data["plant.theta1"]))
"""


def _tools_or_skip():
    missing = [m for m in ("ecospy", "libcosimpy") if not _has(m)]
    if missing:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI: {', '.join(missing)} not installed (pip install '.[interop]')")
        pytest.skip(f"{', '.join(missing)} not installed")


def _has(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


@pytest.fixture(scope="module")
def staged(built_fmus, tmp_path_factory) -> Path:
    """The SSD's three FMUs in a folder of their own."""
    d = tmp_path_factory.mktemp("hosted")
    for name in ("IWIPPlant", "STWController", "DisturbanceObserver"):
        shutil.copyfile(built_fmus[name], d / f"{name}.fmu")
    return d


def test_fmpy_ecospy_libcosim_in_one_process_exit_cleanly(staged, tmp_path):
    _tools_or_skip()
    for i in range(3):
        out = tmp_path / f"run{i}"
        out.mkdir()
        r = subprocess.run(
            [sys.executable, "-c", CHILD, str(staged), str(out)],
            capture_output=True,
            text=True,
            timeout=600,
            env=ENV,
        )
        assert r.returncode == 0, (i, r.returncode, r.stderr[-3000:])
        assert "hosted 200 201" in r.stdout, r.stdout + r.stderr[-2000:]
        assert "corrupted" not in r.stderr and "free():" not in r.stderr, r.stderr[-2000:]


# --------------------------------------------------------------------------- a C host's threads
def _unit(fmu: Path, dest: Path, fmi: int) -> str:
    zipfile.ZipFile(fmu).extractall(dest)
    root = ElementTree.parse(dest / "modelDescription.xml").getroot()
    ident = root.find("CoSimulation").get("modelIdentifier")
    token = root.get("guid") if fmi == 2 else root.get("instantiationToken")
    ins, outs = [], []
    for v in root.find("ModelVariables"):
        real = v.find("Real") is not None if fmi == 2 else v.tag == "Float64"
        if real and v.get("causality") in ("input", "output"):
            (ins if v.get("causality") == "input" else outs).append(v.get("valueReference"))
    return f"{dest}|{ident}|{token}|{','.join(ins) or '-'}|{','.join(outs) or '-'}"


@pytest.fixture(scope="module")
def threads_exe(tmp_path_factory) -> Path:
    cc = shutil.which("cc") or shutil.which("gcc")
    if not cc:
        pytest.fail("no C compiler for tests/native_threads.c")
    exe = tmp_path_factory.mktemp("native_threads") / "native_threads"
    subprocess.run(
        [cc, "-O1", "-g", "-o", str(exe), str(HERE / "native_threads.c"), "-ldl", "-lpthread"],
        check=True,
    )
    return exe


@pytest.fixture(scope="module")
def fmi3_plant(tmp_path_factory) -> Path:
    from iwip_fmu.export.builder import build_fmus

    out = tmp_path_factory.mktemp("fmi3")
    return build_fmus(out, ["IWIPPlant"], fmi_version=3)["IWIPPlant"]


def _fmu(built_fmus, fmi3_plant, fmi: int) -> Path:
    return built_fmus["IWIPPlant"] if fmi == 2 else fmi3_plant


@pytest.mark.parametrize("fmi", [2, 3])
def test_c_host_threads_share_nothing_and_exit_cleanly(
    built_fmus, fmi3_plant, threads_exe, tmp_path, fmi
):
    spec = _unit(_fmu(built_fmus, fmi3_plant, fmi), tmp_path / "fmu", fmi)
    r = subprocess.run(
        [str(threads_exe), str(fmi), "4", "300", spec],
        capture_output=True,
        text=True,
        timeout=300,
        env=ENV,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    outputs = [ln.split(None, 2)[2] for ln in r.stdout.splitlines() if ln.startswith("outputs")]
    assert len(outputs) == 9 and len(set(outputs)) == 1, r.stdout  # 2 rounds x 4 threads + main
    assert r.stdout.rstrip().endswith("done")


@pytest.mark.parametrize("fmi", [2, 3])
def test_c_host_threads_under_valgrind(built_fmus, fmi3_plant, threads_exe, tmp_path, fmi):
    """No invalid read or write, at thread end or at exit (PythonFMU #229's invalid read at exit
    was there in every C host with pythonfmu 0.7.0's binary)."""
    vg = shutil.which("valgrind")
    if not vg:
        if os.environ.get("CI") == "true":
            pytest.fail("CI: no valgrind (apt-get install valgrind)")
        pytest.skip("no valgrind")
    spec = _unit(_fmu(built_fmus, fmi3_plant, fmi), tmp_path / "fmu", fmi)
    r = subprocess.run(
        [vg, "-q", "--error-exitcode=9", str(threads_exe), str(fmi), "3", "40", spec],
        capture_output=True,
        text=True,
        timeout=900,
        env=ENV,
    )
    assert r.returncode == 0 and "Invalid" not in r.stderr, r.stderr[-4000:]


@pytest.mark.parametrize("fmi", [2, 3])
def test_c_host_pays_no_thread_state_per_call(built_fmus, fmi3_plant, threads_exe, tmp_path, fmi):
    """strace: munmap calls per FMI call of the stepping threads, far below one (a thread state
    made and destroyed per call was one munmap of its 16 KiB each)."""
    st = shutil.which("strace")
    if not st:
        if os.environ.get("CI") == "true":
            pytest.fail("CI: no strace (apt-get install strace)")
        pytest.skip("no strace")
    spec = _unit(_fmu(built_fmus, fmi3_plant, fmi), tmp_path / "fmu", fmi)
    steps, threads = 500, 2
    r = subprocess.run(
        [
            st,
            "-f",
            "-c",
            "-e",
            "trace=munmap",
            str(threads_exe),
            str(fmi),
            str(threads),
            str(steps),
            spec,
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=ENV,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    m = re.search(r"^\s*[\d.]+\s+[\d.]+\s+\d+\s+(\d+)(?:\s+\d+)?\s+munmap", r.stderr, re.MULTILINE)
    n_munmap = int(m.group(1)) if m else 0
    fmi_calls = (
        (2 * threads + 1) * steps * 3
    )  # 2 rounds of threads + the main thread, 3 calls a step
    print(f"FMI {fmi}.0: {n_munmap} munmap for {fmi_calls} FMI calls")
    assert n_munmap < 0.05 * fmi_calls, r.stderr[-2000:]


@pytest.mark.slow
def test_fmpy_ecospy_libcosim_process_under_valgrind(staged, tmp_path):
    """The same process under valgrind: no invalid access in pythonfmu's binaries (each copy of
    the FMU libraries ecospy and libcosim load had one at exit: PythonFMU #229)."""
    _tools_or_skip()
    vg = shutil.which("valgrind")
    if not vg:
        if os.environ.get("CI") == "true":
            pytest.fail("CI: no valgrind (apt-get install valgrind)")
        pytest.skip("no valgrind")
    r = subprocess.run(
        [vg, "--error-limit=no", sys.executable, "-c", CHILD, str(staged), str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=1800,
        env={**ENV, "PYTHONMALLOC": "malloc"},
    )
    assert r.returncode == 0, r.stderr[-3000:]
    blocks = re.split(r"==\d+== \n", r.stderr)
    bad = [b for b in blocks if "Invalid" in b and "_pythonfmu.so" in b]
    assert not bad, bad[0][-3000:]
