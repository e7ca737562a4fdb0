#!/usr/bin/env bash
# Sets up .venv if needed, lints with ruff (ruff.toml; stops on its findings), then runs the whole test suite
# (extra arguments go to pytest).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check .
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
exec .venv/bin/python -m pytest "$@"
