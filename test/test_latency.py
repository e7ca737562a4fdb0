"""The CPU wake-up latency request the lockstep nodes hold and the CPUs they run on (vbi/ros/latency.py)."""

import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from vbi.ros.latency import CpuLatencyRequest, run_cpus


def test_cpu_latency_request_holds_the_value_and_fails_softly(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with CpuLatencyRequest(0, device) as request:
        assert request.active and request.reason == ""
        assert device.read_bytes() == struct.pack("=i", 0)
    assert not request.active
    request.close()
    missing = CpuLatencyRequest(0, tmp_path / "absent")
    assert not missing.active and "absent" in missing.reason and "No such file" in missing.reason
    device.chmod(0o400)
    if os.geteuid() != 0:  # root writes through the mode bits
        refused = CpuLatencyRequest(0, device)
        assert not refused.active and "Permission denied" in refused.reason
    with pytest.raises(ValueError, match="latency_us"):
        CpuLatencyRequest(-1, device)


def test_run_cpus_give_the_bridge_and_each_vehicle_a_cpu():
    assert run_cpus(1, [0, 1]) == [0, 1]  # the paper's run on two cores: one each
    assert run_cpus(3, [2, 5, 7, 9, 11]) == [2, 5, 7, 9]  # enough CPUs: all apart
    assert run_cpus(3, [0, 1]) == [-1] * 4  # fewer CPUs than nodes: left to the OS
    assert run_cpus(0, [3]) == [3]


PINNED = """
import os, sys, threading, time
from vbi.ros.latency import pin_process
stop = threading.Event()
early = threading.Thread(target=stop.wait)  # a thread started before the pin, as rclpy's and DDS's are
early.start()
cpu = max(os.sched_getaffinity(0))
pin_process(cpu)
late = threading.Thread(target=stop.wait)
late.start()
affinities = {tuple(sorted(os.sched_getaffinity(int(t)))) for t in os.listdir("/proc/self/task")}
stop.set()
print(cpu, affinities)
try:
    pin_process(4095)
except ValueError as error:
    print(error)
"""


def test_pin_process_moves_every_thread_and_refuses_a_cpu_it_may_not_use():
    result = subprocess.run([sys.executable, "-c", PINNED], capture_output=True, text=True, timeout=60,
                            cwd=Path(__file__).resolve().parent.parent, check=True)
    first, second = result.stdout.strip().splitlines()
    cpu, affinities = first.split(" ", 1)
    assert affinities == f"{{({cpu},)}}"  # the main thread, the early and the late thread: all on that CPU
    assert second == f"cpu: must be -1 or one of the CPUs this process may use ({cpu}), got 4095"


@pytest.mark.parametrize("node", ["bridge_node", "vehicle_node"])
def test_a_node_given_a_cpu_it_may_not_use_stops_with_one_line(node, ros_environment):
    result = subprocess.run([sys.executable, "-m", f"vbi.ros.{node}", "--ros-args", "-p", "cpu:=4095"],
                            env=ros_environment, capture_output=True, text=True, timeout=120)
    errors = [line for line in result.stderr.splitlines() if "error" in line]
    assert result.returncode == 2, result.stderr
    assert len(errors) == 1 and f"{node}: error: cpu: must be -1 or one of the CPUs" in errors[0] and \
        "got 4095" in errors[0]
