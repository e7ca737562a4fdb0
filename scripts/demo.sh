#!/usr/bin/env bash
# Sets up .venv if needed, then runs the main job on the paper scenario; results go to out/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
mkdir -p out
.venv/bin/vbi modes msg_config/paper_three_span.yaml --plot out/mode_shapes.png
echo "results: out/mode_shapes.png"
