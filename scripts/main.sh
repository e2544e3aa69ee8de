#!/usr/bin/env bash
# The README's main job: set up, build the FMUs, run the paper scenarios and the STW vs DO-STW
# comparison, write results and figures under results/ (or the folder given as $1).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-results}"
bash scripts/setup.sh
iwip-fmu build
iwip-fmu validate
iwip-fmu run paper_stw --out "$OUT/paper_stw"
iwip-fmu run paper_dostw --out "$OUT/paper_dostw"
iwip-fmu compare --out "$OUT/compare"
echo "results: $OUT/paper_stw, $OUT/paper_dostw (results.csv, metrics.json, figure.png), $OUT/compare/paper-reproduction.md"
