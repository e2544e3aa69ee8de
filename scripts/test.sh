#!/usr/bin/env bash
# The README's test command: set up, check the import layers, then run every test tier.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
python3 scripts/lint_imports.py
python3 -m pytest -q "$@"
