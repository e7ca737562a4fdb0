"""Export an MCAP log's streams for SHM tools that do not read MCAP: one CSV per stream and one NPZ.

Sensor topics give (time_s, value) with value the vertical component as recorded: displacement vector.z [m],
velocity twist.linear.z [m/s], acceleration linear_acceleration.z [m/s^2] (including g when the bridge node
publishes it so). Vehicle Imu streams give linear_acceleration.z; tyre loads give one column per tyre (contact
force, N, downwards). Times are the header stamps (simulation time).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from vbi_common.errors import InputError
from vbi_common.files import atomic_output


def _stamp_s(message) -> float:
    return message.header.stamp.sec + message.header.stamp.nanosec * 1e-9


def _value(schema: str, message) -> list[float]:
    if schema == "geometry_msgs/msg/Vector3Stamped":
        return [message.vector.z]
    if schema == "geometry_msgs/msg/TwistStamped":
        return [message.twist.linear.z]
    if schema == "sensor_msgs/msg/Imu":
        return [message.linear_acceleration.z]
    if schema == "sensor_msgs/msg/JointState":
        return list(message.effort)
    return []


def _stream_name(topic: str) -> str:
    return topic.strip("/").replace("/", "_")


def export_log(path: str | Path, out_dir: str | Path) -> dict[str, int]:
    """Write out_dir/<stream>.csv and out_dir/streams.npz; returns samples per stream."""
    path, out_dir = Path(path), Path(out_dir)
    if not path.is_file():
        raise InputError(f"{path}: no such MCAP file")
    streams: dict[str, dict] = {}
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for schema, channel, _, message in reader.iter_decoded_messages(log_time_order=True):
                values = _value(schema.name, message)
                if not values:
                    continue
                entry = streams.setdefault(channel.topic, {"schema": schema.name, "time": [], "values": [], "names": None})
                entry["time"].append(_stamp_s(message))
                entry["values"].append(values)
                if schema.name == "sensor_msgs/msg/JointState":
                    entry["names"] = list(message.name)
    except InputError:
        raise
    except Exception as error:  # noqa: BLE001 - any unreadable log is a bad input
        raise InputError(f"{path}: not a readable MCAP log ({error}); a killed recording can be fixed with "
                         "'vbi bag repair'") from None
    if not streams:
        raise InputError(f"{path}: no exportable streams (sensor, vehicle or tyre-load topics)")
    out_dir.mkdir(parents=True, exist_ok=True)
    arrays = {}
    counts = {}
    for topic, entry in sorted(streams.items()):
        name = _stream_name(topic)
        columns = entry["names"] or ["value"]
        time_s = np.array(entry["time"])
        values = np.array(entry["values"], dtype=float)
        with atomic_output(out_dir / f"{name}.csv") as temporary, open(temporary, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["time_s", *columns])
            writer.writerows([repr(float(t)), *(repr(float(v)) for v in row)] for t, row in zip(time_s, values))
        arrays[f"{name}__time_s"] = time_s
        arrays[f"{name}__values"] = values if values.shape[1] > 1 else values[:, 0]
        counts[topic] = time_s.size
    with atomic_output(out_dir / "streams.npz") as temporary:
        with open(temporary, "wb") as handle:
            np.savez(handle, **arrays)
    return counts
