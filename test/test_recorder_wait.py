"""Nodes started by hand with ``wait_for_subscribers: -1`` (the shipped params file) and no recorder (issue 22,
item 28): the bridge looks for a recorder for RECORDER_DISCOVERY_S from its start while the vehicle joins; the
vehicle node takes the bridge's word instead of first waiting as long again on its own."""

import re
import subprocess
import sys
from pathlib import Path

from test.conftest import ROOT

PARAMS = ROOT / "msg_config" / "vbi_nodes.params.yaml"
STAMP = re.compile(r"^\[INFO\] \[(\d+\.\d+)\] \[\w+\]: (.*)$")


def start(node: str, environment: dict, folder: Path) -> tuple[subprocess.Popen, Path]:
    log = folder / f"{node}.log"
    command = [sys.executable, "-m", f"vbi.ros.{node}", "--ros-args", "--params-file", str(PARAMS),
               "-p", f"summary_path:={folder / node}.json", "-p", "low_latency:=false"]
    return subprocess.Popen(command, cwd=ROOT, env=environment, stdout=open(log, "w"), stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL), log


def first_line(log: Path, text: str) -> float:
    """The ROS log stamp (s, this machine's clock) of the first line of ``log`` containing ``text``."""
    for line in log.read_text().splitlines():
        match = STAMP.match(line)
        if match and text in match.group(2):
            return float(match.group(1))
    raise AssertionError(f"no line with {text!r} in {log}:\n{log.read_text()}")


def test_without_a_recorder_the_vehicle_joins_at_once_and_takes_the_bridges_word(ros_environment, tmp_path):
    processes = {}
    try:
        for node in ("bridge_node", "vehicle_node"):
            processes[node] = start(node, ros_environment, tmp_path)
        codes = {node: process.wait(timeout=180) for node, (process, _) in processes.items()}
    finally:
        for process, _ in processes.values():
            if process.poll() is None:
                process.kill()
                process.wait()
    logs = {node: log for node, (_, log) in processes.items()}
    assert codes == {"bridge_node": 0, "vehicle_node": 0}, {node: log.read_text() for node, log in logs.items()}
    joined = first_line(logs["bridge_node"], "vehicle 'vehicle' joined")
    decided = first_line(logs["bridge_node"], "no recorder: not waiting")
    # the vehicle joined before the bridge concluded there is no recorder, and concluded so after it
    assert joined <= decided <= first_line(logs["vehicle_node"], "no recorder: not waiting")
