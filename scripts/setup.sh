#!/usr/bin/env bash
# Creates .venv (Python 3.11) and installs the pinned requirements and this package into it. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
python_bin="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$python_bin" -m venv .venv
fi
stamp=.venv/.vbi-installed
if [ ! -f "$stamp" ] || [ requirements.txt -nt "$stamp" ] || [ setup.py -nt "$stamp" ]; then
  log=.venv/pip-install.log
  echo "setting up .venv (pip install -r requirements.txt -e .; log in $log)"
  if ! { .venv/bin/python -m pip install --upgrade pip && .venv/bin/python -m pip install -r requirements.txt -e .; } >"$log" 2>&1; then
    tail -n 40 "$log" >&2
    echo "setup failed: see $log" >&2
    exit 1
  fi
  touch "$stamp"
fi
