#!/usr/bin/env bash
# The test command: bootstraps .venv if needed, lints, then runs the whole suite.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
bash scripts/bootstrap.sh
source scripts/env.sh
echo "== ruff"
ruff check .
echo "== pytest"
python -m pytest -q --durations=20 "$@"
