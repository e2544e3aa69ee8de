#!/usr/bin/env bash
# The README's test command: set up, check the import layers, then run every test tier.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
ruff check . && ruff format --check .   # lint + format ([tool.ruff] in pyproject.toml)
python3 scripts/static_checks.py --mypy --docs out/api   # on the installed tree: import contracts, mypy, the API reference (Sphinx, -W -n)
make -C firmware         # the C bench (firmware/README.md): build/iwip-bench, system cc only
make -C firmware check   # the same with ASan + UBSan, then the C unit tests
# pytest under coverage ([tool.coverage.*] in pyproject.toml: Python subprocesses measured too);
# the floors apply to a full run only (no arguments): a selection covers less by design.
export COVERAGE_FILE="$PWD/out/coverage/.coverage"
mkdir -p out/coverage && rm -f out/coverage/.coverage*
rc=0
python3 -m coverage run -m pytest -q "$@" || rc=$?
# measured 92.1 % total, lowest module 74.1 % (issue 17); the floors sit a little below
if [ "$#" -eq 0 ]; then floors=(--fail-under 90 --module-floor 60); else floors=(); fi
python3 scripts/coverage_check.py "${floors[@]}" || rc=$(( rc ? rc : 3 ))
exit "$rc"
