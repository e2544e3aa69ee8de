"""Mutation score of the model layer (plant, controller, observer, params) with mutmut.

Not part of the test run (it takes minutes): a benchmark that prints a figure. mutmut (PyPI,
``pip install mutmut``) changes the four modules one small edit at a time (operators,
constants, comparisons, ...) and runs the model-layer tests against each mutant; a mutant the
tests do not notice "survives". The score is killed / (killed + survived) over the mutants
mutmut could test (timeouts count as killed, as mutmut does; mutants no test reaches count as
survived).

Everything happens in a sandbox folder (a temporary one unless ``--work``): the package source,
the selected tests and a ``pyproject.toml`` with the ``[tool.mutmut]`` configuration are copied
there, so nothing is written in the checkout.

    python3 benchmarks/mutation_model.py                 # score per module and overall
    python3 benchmarks/mutation_model.py --survivors     # also print every surviving mutant's diff
    python3 benchmarks/mutation_model.py --work /tmp/mm  # keep the sandbox (re-runs are incremental)
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODULES = ("plant", "controller", "observer", "params")
#: The tests that check the model layer (FMI-free, fast).
TESTS = (
    "tests/test_core.py",
    "tests/test_model_updates.py",
    "tests/test_actuator_model.py",
    "tests/test_oracles_model.py",
)

PYPROJECT = """[tool.mutmut]
source_paths = ["src/"]
only_mutate = [{only}]
pytest_add_cli_args_test_selection = [{tests}]
pytest_add_cli_args = ["-q", "-p", "no:cacheprovider", "-x"]
"""


def _sandbox(work: Path) -> None:
    (work / "src").mkdir(parents=True, exist_ok=True)
    shutil.copytree(
        ROOT / "src" / "iwip_fmu",
        work / "src" / "iwip_fmu",
        dirs_exist_ok=True,
        ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.pyc"),
    )
    (work / "tests").mkdir(exist_ok=True)
    for t in ("tests/conftest.py",) + TESTS:
        shutil.copy2(ROOT / t, work / t)
    only = ", ".join(f'"src/iwip_fmu/model/{m}.py"' for m in MODULES)
    tests = ", ".join(f'"{t}"' for t in TESTS)
    pytest_ini = re.search(
        r"^\[tool\.pytest\.ini_options\]\n.*?(?=^\[)",
        (ROOT / "pyproject.toml").read_text(),
        re.S | re.M,
    ).group(0)  # the tier markers
    (work / "pyproject.toml").write_text(
        PYPROJECT.format(only=only, tests=tests) + "\n" + pytest_ini
    )


def _results(work: Path) -> list[tuple[str, str]]:
    out = subprocess.run(
        [sys.executable, "-m", "mutmut", "results", "--all", "true"],
        cwd=work,
        capture_output=True,
        text=True,
    )
    rows = []
    for line in out.stdout.splitlines():
        m = re.match(r"\s*(\S+): (.+)$", line)
        if m:
            rows.append((m.group(1), m.group(2).strip()))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--work",
        type=Path,
        default=None,
        help="sandbox folder (default: a temporary one, removed after)",
    )
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="mutmut worker processes")
    ap.add_argument(
        "--survivors", action="store_true", help="print the diff of every surviving mutant"
    )
    args = ap.parse_args(argv)
    try:
        import mutmut  # noqa: F401
    except ImportError:
        print("mutation_model: mutmut is not installed (pip install mutmut)", file=sys.stderr)
        return 2
    work = args.work or Path(tempfile.mkdtemp(prefix="iwip-mutmut-"))
    try:
        _sandbox(work)
        t0 = time.perf_counter()
        env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
        run = subprocess.run(
            [sys.executable, "-m", "mutmut", "run", "--max-children", str(args.jobs)],
            cwd=work,
            env=env,
            capture_output=True,
            text=True,
        )
        wall = time.perf_counter() - t0
        rows = _results(work)
        if not rows:
            print(run.stdout[-4000:], run.stderr[-4000:], sep="\n", file=sys.stderr)
            print("mutation_model: mutmut produced no results", file=sys.stderr)
            return 1
        per: dict[str, Counter] = defaultdict(Counter)
        for name, status in rows:
            mod = name.split(".")[2] if name.startswith("iwip_fmu.model.") else name
            per[mod][status] += 1
        killed_like = ("killed", "timeout", "segfault", "suspicious")
        print(
            f"mutmut on iwip_fmu.model ({', '.join(MODULES)}), tests: {', '.join(TESTS)}; {wall:.0f} s wall"
        )
        tot_k = tot_n = 0
        for mod in MODULES:
            c = per.get(mod, Counter())
            k = sum(c[s] for s in killed_like)
            n = k + c["survived"] + c["no tests"]
            tot_k, tot_n = tot_k + k, tot_n + n
            extra = ", ".join(
                f"{s} {v}" for s, v in sorted(c.items()) if s not in ("killed", "survived")
            )
            print(
                f"  {mod:<11} {k:4d} killed / {n:4d} = {100 * k / n if n else 0:5.1f} %"
                f"   (survived {c['survived']}{', ' + extra if extra else ''})"
            )
        print(
            f"  {'total':<11} {tot_k:4d} killed / {tot_n:4d} = {100 * tot_k / tot_n if tot_n else 0:5.1f} %"
        )
        survivors = [n for n, s in rows if s in ("survived", "no tests")]
        if args.survivors:
            for name in survivors:
                diff = subprocess.run(
                    [sys.executable, "-m", "mutmut", "show", name],
                    cwd=work,
                    capture_output=True,
                    text=True,
                ).stdout
                print(f"\n--- {name}\n{diff.strip()}")
        else:
            print(f"surviving mutants: {len(survivors)} (--survivors prints their diffs)")
        return 0
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
