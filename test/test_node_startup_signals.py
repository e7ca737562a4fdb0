"""A SIGINT or SIGTERM during a node's start-up (while it imports numpy, scipy, rclpy) ends it with 128 + signal,
its summary written and no traceback: each node module records stop signals before its heavy imports."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vbi_common.conventions import config_dir

PAPER_SCENARIO = config_dir() / "paper_three_span.yaml"


def catches(pid: int, number: int) -> bool:
    """Whether the process has a handler installed for the signal (SigCgt of /proc/PID/status)."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    caught = next(line for line in text.splitlines() if line.startswith("SigCgt:")).split()[1]
    return bool(int(caught, 16) >> (number - 1) & 1)


@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM])
def test_bridge_signalled_during_start_up_exits_cleanly(number, ros_environment, tmp_path):
    summary = tmp_path / "bridge.json"
    process = subprocess.Popen(
        [sys.executable, "-m", "vbi.ros.bridge_node", "--ros-args", "-p", f"scenario:={PAPER_SCENARIO}",
         "-p", f"summary_path:={summary}"],
        env=ros_environment, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        # as soon as the stop-signal catcher is in place: SIGTERM has no handler before it (Python's own SIGINT
        # handler is there from interpreter start), long before numpy, scipy and rclpy are imported
        deadline = time.monotonic() + 30.0
        while not catches(process.pid, signal.SIGTERM):
            assert process.poll() is None and time.monotonic() < deadline, "the node never installed its handler"
            time.sleep(0.001)
        assert "rclpy" not in Path(f"/proc/{process.pid}/maps").read_text(), "signalled too late to test start-up"
        os.kill(process.pid, number)
        output, _ = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 128 + number, output
    assert "Traceback" not in output, output
    assert "KeyboardInterrupt" not in output, output
    assert f"stopping on signal {number}" in output, output
    assert json.loads(summary.read_text())["state"] == "interrupted", output


CONSTRUCTION_FAILS = """
import json, sys
import rclpy
from vbi.ros import common
from vbi_common.errors import InputError

seen = {}

class Refused(common.VbiNode):
    def __init__(self):
        super().__init__("refused_node")
        self.create_subscription(common.message_class("std_msgs/msg/String"), "/refused", lambda message: None, 1)
        seen["node"] = self
        raise InputError("parameter output: refused")

real_shutdown = rclpy.try_shutdown

def shutdown(*args, **kwargs):
    try:
        seen["node"].get_name()
        seen["destroyed_first"] = False
    except Exception:  # rclpy's InvalidHandle: destruction was requested
        seen["destroyed_first"] = True
    return real_shutdown(*args, **kwargs)

rclpy.try_shutdown = shutdown
code = common.run_node(Refused, label="refused_node")
print(json.dumps({"code": code, "destroyed_first": seen.get("destroyed_first")}))
"""


def test_a_node_whose_construction_fails_is_destroyed_before_rclpy_shuts_down(ros_environment):
    """Issue 22, item 28: a refused start (the factory raised) leaves no half-built node for the garbage collector
    to finalise after rclpy's shutdown (a SIGSEGV was seen once): run_node destroys it first, and exits 2."""
    result = subprocess.run([sys.executable, "-c", CONSTRUCTION_FAILS], env=ros_environment, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.strip().splitlines()[-1]) == {"code": 2, "destroyed_first": True}, result.stderr
    assert result.stderr.strip().splitlines() == ["refused_node: error: parameter output: refused"]
