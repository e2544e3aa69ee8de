"""The committed report regenerates: ``iwip-fmu compare`` (full, not ``--quick``) against docs/paper-reproduction.json.

Every number of the JSON is compared, not only the verdict lines: the main comparison, the 9
sensitivity variants, the robustness rows, the bisection (7 iterations), the ambiguities and the
actuator section. Tolerance, stated: floats within ``rel 1e-6`` or ``abs 1e-12`` (the
sliding-mode loop amplifies last-bit differences of another libm; d_hat at rounding level,
~1e-16 N.m, falls under the absolute part); integers, booleans, ``None`` and verdicts exactly;
text field by field with its numbers at ``rel 1e-3`` (they are printed with 4 significant
digits). Wall times (``run_time``, ``figure_time``) and ``jobs`` are not compared.

The claim "the numbers do not depend on ``--jobs``" is checked as identical JSON (every
field but the wall times and ``jobs``) for ``--jobs 1`` (the serial path) and ``--jobs 2``
(worker processes).

Cost, measured (2-core machine shared with other jobs, load ~10): one full compare 150 s before the
actuator section, see the test's docstring for the current figure. Both runs fit CI's 90 minutes.
The FMUs are built fresh (session fixture), never taken from fmus/build/, so a report generated
with stale FMUs is caught.
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from iwip_fmu.orchestration.cli import main

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "docs" / "paper-reproduction.json"
NOT_COMPARED = {"run_time", "figure_time", "jobs"}
REL, ABS, TEXT_REL = 1e-6, 1e-12, 1e-3
_NUM = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def _close(a: float, b: float, rel: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= max(ABS, rel * max(abs(a), abs(b)))


def differences(want, got, path: str = "", rel: float = REL) -> list[str]:
    """Every difference between two JSON trees beyond the stated tolerance, one line each."""
    out: list[str] = []
    if isinstance(want, dict) and isinstance(got, dict):
        for k in sorted(set(want) | set(got)):
            if k in NOT_COMPARED and not path:
                continue
            if k not in want or k not in got:
                out.append(f"{path}/{k}: only in {'committed' if k in want else 'regenerated'}")
            else:
                out += differences(want[k], got[k], f"{path}/{k}", rel)
    elif isinstance(want, list) and isinstance(got, list):
        if len(want) != len(got):
            out.append(f"{path}: {len(want)} vs {len(got)} items")
        else:
            for i, (a, b) in enumerate(zip(want, got)):
                out += differences(a, b, f"{path}[{i}]", rel)
    elif isinstance(want, bool) or isinstance(got, bool) or want is None or got is None:
        if want is not got and want != got:
            out.append(f"{path}: {want!r} vs {got!r}")
    elif isinstance(want, (int, float)) and isinstance(got, (int, float)):
        exact = isinstance(want, int) and isinstance(got, int)
        if (want != got) if exact else not _close(float(want), float(got), rel):
            out.append(f"{path}: {want!r} vs {got!r}")
    elif isinstance(want, str) and isinstance(got, str):
        if _NUM.split(want) != _NUM.split(got):
            out.append(f"{path}: text differs: {want[:120]!r} vs {got[:120]!r}")
        else:
            for a, b in zip(_NUM.findall(want), _NUM.findall(got)):
                if not _close(float(a), float(b), TEXT_REL):
                    out.append(f"{path}: number {a} vs {b} in {want[:80]!r}")
                    break
    elif want != got:
        out.append(f"{path}: {want!r} vs {got!r}")
    return out


def test_differences_can_fail():
    """The comparison itself: each kind of change is reported, the stated tolerances are honoured."""
    base = {"run_time": 1.0, "a": {"x": 1.0, "n": 3, "v": "HOLDS", "ok": True, "none": None,
                                   "t": "push 1: 2.224 s vs 8.916 s", "l": [1.0, 2.0]}}
    assert differences(base, json.loads(json.dumps(base))) == []
    assert differences(base, {**base, "run_time": 99.0}) == []  # wall time not compared

    def changed(**kw):
        return differences(base, {"run_time": 1.0, "a": {**base["a"], **kw}})

    assert changed(x=1.0 + 1e-7) == [] and changed(x=1.0 + 1e-5) != []
    assert changed(n=4) != [] and changed(v="DOES NOT HOLD") != [] and changed(ok=False) != []
    assert changed(none=0.0) != [] and changed(l=[1.0]) != [] and changed(l=[1.0, 2.1]) != []
    assert changed(t="push 1: 2.225 s vs 8.916 s") == [] and changed(t="push 1: 2.3 s vs 8.916 s") != []
    assert changed(t="push 1: 2.224 s vs 8.916 s (not settled)") != []
    assert differences({"d": 1e-16}, {"d": 3e-16}) == []  # rounding-level d_hat
    assert differences(base, {"a": base["a"], "extra": 1}) != []


@pytest.fixture(scope="module")
def regenerated(fmu_dir, tmp_path_factory):
    """``iwip-fmu compare --jobs J`` (full) for J = 1 and 2: J -> the JSON."""
    out = {}
    for jobs in (2, 1):
        d = tmp_path_factory.mktemp(f"compare_j{jobs}")
        rc = main(["compare", "--out", str(d), "--fmu-dir", str(fmu_dir), "--jobs", str(jobs), "--quiet"])
        assert rc == 0
        out[jobs] = json.loads((d / "paper-reproduction.json").read_text())
    return out


def test_full_report_regenerates_the_committed_json(regenerated):
    committed = json.loads(COMMITTED.read_text())
    got = regenerated[2]
    assert got["quick"] is False and got["jobs"] == 2
    diff = differences(committed, got)
    assert diff == [], f"{len(diff)} differences, first ones:\n" + "\n".join(diff[:30])
    # coverage of the comparison: every section present and non-trivial
    assert len(got["sensitivity"]) == 9 and len(got["robustness"]) == 4
    assert len(got["bisection"]) == 4 and all(len(b["tried"]) >= 8 for b in got["bisection"].values())
    assert got["n_runs"] == committed["n_runs"]


def test_numbers_do_not_depend_on_jobs(regenerated):
    """``--jobs 1`` (serial, in-process) and ``--jobs 2`` (worker processes): the same JSON, exactly."""
    a, b = regenerated[1], regenerated[2]
    assert a["jobs"] == 1 and b["jobs"] == 2
    assert differences(a, b, rel=0.0) == []
    strip = {k: v for k, v in a.items() if k not in NOT_COMPARED}
    assert json.dumps(strip, sort_keys=True) == json.dumps({k: v for k, v in b.items() if k not in NOT_COMPARED},
                                                           sort_keys=True)
