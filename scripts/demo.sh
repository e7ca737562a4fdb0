#!/usr/bin/env bash
# Sets up .venv if needed, then runs the node suite on the paper scenario; results go to out/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
mkdir -p out
scenario=msg_config/paper_three_span.yaml
.venv/bin/vbi run "$scenario" --speed-m-s 20 --bag out/paper_three_span.mcap
.venv/bin/vbi modes "$scenario" --plot out/mode_shapes.png > /dev/null
.venv/bin/vbi simulate "$scenario" --speed-m-s 20 --plot out/time_history_p2.png > /dev/null
.venv/bin/vbi export out/paper_three_span.mcap --out out/export
echo "results: out/paper_three_span.mcap (MCAP log), out/mode_shapes.png, out/time_history_p2.png, out/export/"
