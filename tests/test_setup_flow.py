"""Set-up runs one way, parse -> system -> build -> master, counted in one ``iwip-fmu run``.

A fresh interpreter (the FMU cache is per process) runs the CLI in-process with counters on
``read_ssd`` (every module's binding), on the resolution of a component's FMU
(``SystemStructure._resolve``), on ``ensure_fmus`` and on every shared library opened through
``ctypes.CDLL`` (an FMU's is under ``binaries/``). Before this flow: ``read_ssd`` 3-4 times,
``resolve_source`` 12 times, and the three FMU libraries opened by the scenario parser before
``ensure_fmus`` ran.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from iwip_fmu.orchestration.ssp import SSD_PATH, read_ssd

pytestmark = pytest.mark.integration

PROBE = r"""
import ctypes, json, sys
events = []
_init = ctypes.CDLL.__init__
def counted_init(self, name, *a, **k):
    if name and "/binaries/" in str(name).replace("\\", "/"):
        events.append(["load", str(name)])
    return _init(self, name, *a, **k)
ctypes.CDLL.__init__ = counted_init

import iwip_fmu.orchestration.cli as cli
import iwip_fmu.orchestration.cli.run as cli_run
import iwip_fmu.orchestration.cli.sweep as cli_sweep
from iwip_fmu.orchestration import ssp

def counted_read_ssd(*a, _read=ssp.read_ssd, **k):
    events.append(["read_ssd", str(a[0]) if a else ""])
    return _read(*a, **k)
for m in list(sys.modules.values()):
    if getattr(m, "read_ssd", None) is ssp.read_ssd and m is not ssp:
        m.read_ssd = counted_read_ssd
ssp.read_ssd = counted_read_ssd
resolve = ssp.SystemStructure._resolve
def counted_resolve(self, *a, **k):
    events.append(["resolve", a[0]])
    return resolve(self, *a, **k)
ssp.SystemStructure._resolve = counted_resolve
for mod in (cli_run, cli_sweep):
    def counted_ensure(*a, _ensure=mod.ensure_fmus, **k):
        events.append(["ensure", k.get("command")])
        return _ensure(*a, **k)
    mod.ensure_fmus = counted_ensure
rc = cli.main(sys.argv[1:])
print("EVENTS " + json.dumps({"rc": rc, "events": events}))
"""


def _events(args: list[str], cwd, rc: int = 0) -> list[list[str]]:
    r = subprocess.run(
        [sys.executable, "-c", PROBE, *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("EVENTS ")), None)
    assert line is not None, r.stderr[-3000:]
    out = json.loads(line[len("EVENTS ") :])
    assert out["rc"] == rc, r.stderr[-3000:]
    return out["events"]


def _count(events, kind: str) -> int:
    return sum(1 for e in events if e[0] == kind)


def test_one_run_reads_the_ssd_once_and_loads_each_fmu_after_ensure(fmu_dir, tmp_path):
    n = len(read_ssd(SSD_PATH).components)
    args = ["run", "paper_stw", "--fmu-dir", str(fmu_dir), "--out", str(tmp_path / "o")]
    events = _events([*args, "--no-figure", "-q"], tmp_path)
    assert _count(events, "read_ssd") == 1
    assert _count(events, "resolve") == n  # one resolution per component
    assert [e for e in events if e[0] == "ensure"] == [["ensure", "run"]]
    kinds = [e[0] for e in events]
    first_ensure = kinds.index("ensure")
    loads = [e[1] for e in events if e[0] == "load"]
    assert len(set(loads)) == n  # every component's library, each from one extraction
    assert "load" not in kinds[:first_ensure]  # parsing and the SSD never load an FMU
    assert kinds.index("read_ssd") < first_ensure < kinds.index("load")


def test_a_sweep_reads_the_ssd_once_before_its_cases(fmu_dir, tmp_path):
    args = ["sweep", "smoke", "--workers", "0", "--limit", "1", "--fmu-dir", str(fmu_dir)]
    # rc 2: --limit 1 leaves cases missing
    events = _events([*args, "--out", str(tmp_path / "s"), "--no-figures", "-q"], tmp_path, rc=2)
    kinds = [e[0] for e in events]
    first_ensure, first_load = kinds.index("ensure"), kinds.index("load")
    assert [e for e in events if e[0] == "ensure"] == [["ensure", "sweep"]]
    assert first_ensure < first_load  # the campaign is checked without loading an FMU
    assert kinds[:first_ensure].count("read_ssd") == 1  # the command's one read
    # after it, only the (in-process) worker reads: the SSD copy its FMU bundle wrote
    later = [e[1] for e in events[first_ensure:] if e[0] == "read_ssd"]
    assert later and all("iwip-sweep-" in p for p in later), later
    assert _count(events, "resolve") == 2 * len(read_ssd(SSD_PATH).components)  # one per structure
