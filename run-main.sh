#!/usr/bin/env bash
# The main job: bootstraps .venv if needed, then trains RVMTD on world S1 over ROS 2
# (simulator in lockstep, learner and recorder as separate processes) for at most about
# five minutes, and prints where the results, plots, bag and model are.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
bash scripts/bootstrap.sh
source scripts/env.sh
out="${1:-runs/main}"
rvmtd-train --world s1 --method rvmtd --episodes 300 --seed 0 --time-limit 270 --out "$out"
