#!/usr/bin/env bash
# The main job: bootstraps .venv if needed, then runs a short mountain-car experiment
# (RVMTD against GPTD, the paper's settings) and prints where its CSV and plots are.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
bash scripts/bootstrap.sh
source scripts/env.sh
out="${1:-runs/main}"
rvmtd-experiment --env mountain-car --method gptd --episodes 30 --seeds 2 --out "$out"
rvmtd-experiment --env mountain-car --method rvmtd --episodes 30 --seeds 2 --out "$out"
echo "main job done: results in $out/results.csv, plots $out/steps.png and $out/return.png"
