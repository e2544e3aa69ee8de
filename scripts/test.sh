#!/usr/bin/env bash
# The README's test command: set up, check the import layers, then run every test tier.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
python3 scripts/lint_imports.py
make -C firmware         # the C bench (firmware/README.md): build/iwip-bench, system cc only
make -C firmware check   # the same with ASan + UBSan, then the C unit tests
python3 -m pytest -q "$@"
