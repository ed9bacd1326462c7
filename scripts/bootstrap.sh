#!/usr/bin/env bash
# Create (or refresh) the project's virtual environment at .venv from the pinned
# requirements. Safe to run repeatedly: it does nothing when .venv matches them.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
python="${PYTHON:-python3}"
stamp_src=$(cat "$root"/requirements*.txt "$root/setup.py" "$root/setup.cfg" | sha256sum | cut -d' ' -f1)
if [ -x "$venv/bin/python" ] && [ "$(cat "$venv/.rvmtd-stamp" 2>/dev/null)" = "$stamp_src" ]; then
  exit 0
fi
echo "bootstrap: creating the virtual environment in $venv (about a minute)" >&2
"$python" -c 'import sys; assert sys.version_info >= (3, 10), "Python >= 3.10 is required"'
[ -x "$venv/bin/python" ] || "$python" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade pip
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
  -r "$root/requirements.txt" -r "$root/requirements-ros.txt" -r "$root/requirements-dev.txt"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps -e "$root"
echo "$stamp_src" > "$venv/.rvmtd-stamp"
echo "bootstrap: ready" >&2
