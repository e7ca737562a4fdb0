"""Helpers of the DDS tests: run the suite as a user does, read MCAP logs independently of the project."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from test.conftest import PAPER_SCENARIO

GRAVITY_M_S2 = 9.81


def vbi_run(environment: dict, bag: Path, *args: str, timeout: float = 240.0) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "vbi.cli", "run", str(PAPER_SCENARIO), "--bag", str(bag), *args]
    return subprocess.run(command, env=environment, capture_output=True, text=True, timeout=timeout)


def sensor_series(bag: Path) -> dict[str, list[tuple[int, float]]]:
    """topic -> [(stamp ns, vertical value)] of every sensor topic, decoded with mcap-ros2-support."""
    series: dict[str, list[tuple[int, float]]] = {}
    with open(bag, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for schema, channel, _, message in reader.iter_decoded_messages(log_time_order=True):
            if not channel.topic.startswith("/bridge/sensors/"):
                continue
            stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
            if schema.name == "geometry_msgs/msg/Vector3Stamped":
                value = message.vector.z
            elif schema.name == "geometry_msgs/msg/TwistStamped":
                value = message.twist.linear.z
            else:
                value = message.linear_acceleration.z - GRAVITY_M_S2
            series.setdefault(channel.topic, []).append((stamp, value))
    return series
