"""The committed report regenerates: ``iwip-fmu compare`` (full, not ``--quick``) against docs/paper-reproduction.json.

Every number of the JSON is compared, not only the verdict lines: the main comparison, the 9
sensitivity variants, the robustness rows, the bisection (7 iterations), the ambiguities and the
actuator section. Tolerance, stated: floats within ``rel 1e-6`` or ``abs 1e-12`` (the
sliding-mode loop amplifies last-bit differences of another libm; d_hat at rounding level,
~1e-16 N.m, falls under the absolute part); integers, booleans, ``None`` and verdicts exactly;
text field by field with its numbers at ``rel 1e-3`` (they are printed with 4 significant
digits). Wall times (``run_time``, ``figure_time``) and ``jobs`` are not compared.

The claim "the numbers do not depend on ``--jobs``" is checked as identical JSON (every
field but the wall times and ``jobs``) for ``--jobs 1`` (the serial, in-process path) and
``--jobs 2`` (worker processes) on ``--quick``, which sends every kind of task (case pairs and
bisections, sensitivity, robustness, actuator) down both paths; the ``--quick`` sections that are
full-size (main comparison, claims, ambiguities, the kept sensitivity and robustness rows) are
compared with the committed JSON too.

Cost, measured on a 2-core machine shared with other jobs (load ~10): one full compare with
``--jobs 2`` 7 min 15 s (2 min 30 s before the actuator section), so two full runs do not fit the
budget given to this test; the full ``--jobs 1`` run is therefore replaced by the ``--quick`` pair.
The FMUs are built fresh (session fixture), never taken from fmus/build/, so a report generated
with stale FMUs is caught (it was: h = 2 ms sensitivity, fixed in 923c400).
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
    base = {
        "run_time": 1.0,
        "a": {
            "x": 1.0,
            "n": 3,
            "v": "HOLDS",
            "ok": True,
            "none": None,
            "t": "push 1: 2.224 s vs 8.916 s",
            "l": [1.0, 2.0],
        },
    }
    assert differences(base, json.loads(json.dumps(base))) == []
    assert differences(base, {**base, "run_time": 99.0}) == []  # wall time not compared

    def changed(**kw):
        return differences(base, {"run_time": 1.0, "a": {**base["a"], **kw}})

    assert changed(x=1.0 + 1e-7) == [] and changed(x=1.0 + 1e-5) != []
    assert changed(n=4) != [] and changed(v="DOES NOT HOLD") != [] and changed(ok=False) != []
    assert changed(none=0.0) != [] and changed(l=[1.0]) != [] and changed(l=[1.0, 2.1]) != []
    assert (
        changed(t="push 1: 2.225 s vs 8.916 s") == []
        and changed(t="push 1: 2.3 s vs 8.916 s") != []
    )
    assert changed(t="push 1: 2.224 s vs 8.916 s (not settled)") != []
    assert differences({"d": 1e-16}, {"d": 3e-16}) == []  # rounding-level d_hat
    assert differences(base, {"a": base["a"], "extra": 1}) != []


def _compare(fmu_dir, tmp_path_factory, *args) -> dict:
    d = tmp_path_factory.mktemp("compare")
    rc = main(["compare", "--out", str(d), "--fmu-dir", str(fmu_dir), "--quiet", *args])
    assert rc == 0
    return json.loads((d / "paper-reproduction.json").read_text())


@pytest.fixture(scope="module")
def full(fmu_dir, tmp_path_factory) -> dict:
    """``iwip-fmu compare --jobs 2`` (full)."""
    return _compare(fmu_dir, tmp_path_factory, "--jobs", "2")


@pytest.fixture(scope="module")
def quick(fmu_dir, tmp_path_factory) -> dict[int, dict]:
    """``iwip-fmu compare --quick --jobs J`` for J = 1 and 2."""
    return {j: _compare(fmu_dir, tmp_path_factory, "--quick", "--jobs", str(j)) for j in (1, 2)}


def test_full_report_regenerates_the_committed_json(full):
    committed = json.loads(COMMITTED.read_text())
    assert full["quick"] is False and full["jobs"] == 2
    diff = differences(committed, full)
    assert diff == [], f"{len(diff)} differences, first ones:\n" + "\n".join(diff[:30])
    # what was compared: every section present and non-trivial
    assert len(full["sensitivity"]) == 9 and len(full["robustness"]) == 4
    assert len(full["bisection"]) == 4 and all(
        len(b["tried"]) >= 8 for b in full["bisection"].values()
    )
    assert full["actuator"] and full["n_runs"] == committed["n_runs"]


def test_numbers_do_not_depend_on_jobs(quick):
    """``--jobs 1`` (serial, in-process) and ``--jobs 2`` (worker processes): the same JSON, exactly."""
    a, b = quick[1], quick[2]
    assert a["jobs"] == 1 and b["jobs"] == 2 and a["quick"] is True
    assert a["sensitivity"] and a["robustness"] and a["bisection"]
    assert differences(a, b, rel=0.0) == []
    assert json.dumps(
        {k: v for k, v in a.items() if k not in NOT_COMPARED}, sort_keys=True
    ) == json.dumps({k: v for k, v in b.items() if k not in NOT_COMPARED}, sort_keys=True)


def test_quick_report_sections_equal_the_committed_ones(quick):
    committed = json.loads(COMMITTED.read_text())
    q = quick[2]
    for key in ("main", "claims", "ambiguities"):
        assert differences(committed[key], q[key], f"/{key}") == [], key
    for section in ("sensitivity", "robustness"):
        assert q[section]
        for row in q[section]:
            assert (
                differences(committed[section][row], q[section][row], f"/{section}/{row}") == []
            ), row
