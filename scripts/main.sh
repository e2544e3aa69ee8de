#!/usr/bin/env bash
# The README's main job: set up, build the FMUs, run the paper scenarios, write results and figures.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-results}"
bash scripts/setup.sh
iwip-fmu build
iwip-fmu run paper_stw --out "$OUT/paper_stw"
iwip-fmu run paper_dostw --out "$OUT/paper_dostw"
