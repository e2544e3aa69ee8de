"""FMI 3.0 variants in third-party tools (issue 13): ecos (CLI and ecospy) = the master; libcosim guarded; native load."""

from __future__ import annotations

import os
import shutil
import subprocess
import zipfile

import pytest
from fmi3_helpers import fmi3_fmus

from iwip_fmu.export.loader import native_env
from iwip_fmu.orchestration.studies.interop.crosscheck import (
    LIBCOSIM_UNSUPPORTED,
    crosscheck,
    libcosim_guard,
)

pytestmark = pytest.mark.interop


def _need(module: str):
    try:
        __import__(module)
    except ImportError:
        if os.environ.get("CI") == "true":
            pytest.fail(f"{module} is not installed")
        pytest.skip(f"{module} not installed")


def test_ecos_cli_and_ecospy_equal_the_master_on_fmi3_fmus(tmp_path):
    _need("ecospy")
    fmus = fmi3_fmus()
    rep = crosscheck(out=tmp_path, fmu_dir=next(iter(fmus.values())).parent, fmi_version=3)
    assert rep.tools["ecos"].ok, rep.tools["ecos"].note
    assert rep.tools["ecospy"].ok, rep.tools["ecospy"].note
    for tool in ("ecos", "ecospy"):
        worst = max(d["max_abs"] for d in rep.diffs[tool].values())
        print(f"{tool}: max |tool - master| = {worst:.3e}")
        assert worst <= 1e-9
    assert rep.n_steps == 30000 and rep.failures == 0
    lc = rep.tools["libcosim"]
    assert not lc.ok and lc.note.startswith(LIBCOSIM_UNSUPPORTED)


def test_libcosim_guard_reads_only_the_model_description(fmu_dir):
    f3 = list(fmi3_fmus().values())
    assert libcosim_guard(sorted(fmu_dir.glob("*.fmu"))) is None
    note = libcosim_guard(f3)
    assert note.startswith("FMI 3.0 not supported by libcosim") and "IWIPPlant.fmu" in note


DLOPEN = r"""
#include <dlfcn.h>
#include <stdio.h>
int main(int argc, char **argv) {
    void *h = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!h) { printf("FAIL %s\n", dlerror()); return 1; }
    const char *(*v)(void) = (const char *(*)(void))dlsym(h, "fmi3GetVersion");
    printf("OK %s\n", v ? v() : "?");
    return 0;
}
"""


def test_a_native_process_loads_the_fmu_binary_without_ld_preload(tmp_path):
    """pythonfmu3's own binary does not dlopen in a plain C process; the FMU's binary (the loader) does."""
    cc = shutil.which("gcc")
    if cc is None:
        if os.environ.get("CI") == "true":
            pytest.fail("gcc missing")
        pytest.skip("gcc missing")
    src = tmp_path / "dl.c"
    src.write_text(DLOPEN)
    exe = tmp_path / "dl"
    subprocess.run([cc, "-o", str(exe), str(src), "-ldl"], check=True)
    with zipfile.ZipFile(fmi3_fmus()["IWIPPlant"]) as zf:
        zf.extractall(tmp_path / "u")
    binaries = tmp_path / "u" / "binaries" / "x86_64-linux"
    env = native_env()
    real = subprocess.run(
        [str(exe), str(binaries / "IWIPPlant_pythonfmu.so")],
        capture_output=True,
        text=True,
        env=env,
    )
    assert real.returncode == 1 and "undefined symbol" in real.stdout
    shim = subprocess.run(
        [str(exe), str(binaries / "IWIPPlant.so")], capture_output=True, text=True, env=env
    )
    assert shim.returncode == 0 and shim.stdout.strip() == "OK 3.0", shim.stdout
