"""Export an MCAP log's streams for SHM tools that do not read MCAP: one CSV per stream and one NPZ.

Sensor topics give (time_s, value) with value the vertical component as recorded: displacement vector.z [m],
velocity twist.linear.z [m/s], acceleration linear_acceleration.z [m/s^2] (including g when the bridge node
publishes it so). Vehicle Imu streams give linear_acceleration.z; tyre loads give one column per tyre (contact
force, N, downwards). Times are the header stamps (simulation time).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from vbi.ground_truth import decoded
from vbi.ros.mcap_log import read_metadata
from vbi_common.errors import InputError
from vbi_common.files import atomic_output


_MAGIC = b"\x89MCAP0\r\n"
_EXPORTED = ("geometry_msgs/msg/Vector3Stamped", "geometry_msgs/msg/TwistStamped", "sensor_msgs/msg/Imu",
             "sensor_msgs/msg/JointState")


@dataclass
class Export:
    """What export_log wrote: samples per topic, and the topics it could not decode with why."""

    counts: dict[str, int] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)


def _stamp_s(message) -> float:
    return message.header.stamp.sec + message.header.stamp.nanosec * 1e-9


def _value(schema: str, message) -> list[float]:
    if schema == "geometry_msgs/msg/Vector3Stamped":
        return [message.vector.z]
    if schema == "geometry_msgs/msg/TwistStamped":
        return [message.twist.linear.z]
    if schema == "sensor_msgs/msg/Imu":
        return [message.linear_acceleration.z]
    return list(message.effort)


def _stream_name(topic: str) -> str:
    return topic.strip("/").replace("/", "_")


def _decoder(factory: DecoderFactory, schema, channel):
    """(decoder, None) for a ROS 2 channel of an exported type, (None, reason) if it cannot be decoded, (None,
    None) for other ROS 2 types (such as /clock)."""
    if channel.message_encoding != "cdr":
        return None, f"{channel.message_encoding or 'no'} encoding"
    if schema is None or schema.encoding != "ros2msg":
        return None, f"{schema.encoding if schema else 'no'} schema"
    if schema.name not in _EXPORTED:
        return None, None
    try:
        return factory.decoder_for(channel.message_encoding, schema), None
    except Exception as error:  # noqa: BLE001 - a broken schema spoils its channels only
        return None, f"unreadable schema {schema.name}: {error}"


def _read_streams(path: Path) -> tuple[dict[str, dict], dict[str, str]]:
    """topic -> {time, values, names} of every exportable channel; topic -> why it was skipped."""
    factory = DecoderFactory()
    decoders: dict[int, object] = {}
    streams: dict[str, dict] = {}
    skipped: dict[str, str] = {}
    with open(path, "rb") as stream:
        if stream.read(len(_MAGIC)) != _MAGIC:
            raise InputError(f"{path}: not an MCAP file (it does not start with the MCAP magic)")
        stream.seek(0)
        for schema, channel, record in make_reader(stream).iter_messages(log_time_order=True):
            if channel.id not in decoders:
                decoders[channel.id], reason = _decoder(factory, schema, channel)
                if reason:
                    skipped[channel.topic] = reason
            decoder = decoders[channel.id]
            if decoder is None:
                continue
            try:
                message = decoder(record.data)
                values = _value(schema.name, message)
                stamp = _stamp_s(message)
            except Exception as error:  # noqa: BLE001 - one undecodable message drops its channel, not the log
                decoders[channel.id] = None
                streams.pop(channel.topic, None)
                skipped[channel.topic] = f"undecodable message: {error}"
                continue
            if not values:
                continue
            entry = streams.setdefault(channel.topic, {"time": [], "values": [], "names": None})
            entry["time"].append(stamp)
            entry["values"].append(values)
            if schema.name == "sensor_msgs/msg/JointState":
                entry["names"] = list(message.name)
    return streams, skipped


def export_log(path: str | Path, out_dir: str | Path) -> Export:
    """Write out_dir/<stream>.csv and out_dir/streams.npz from every channel that decodes (channels in another
    encoding, e.g. JSON written by another tool, or that fail to decode are skipped and named), and
    out_dir/metadata.json: the log's Metadata records (scenario, run, software, modal ground truth) decoded."""
    path, out_dir = Path(path), Path(out_dir)
    if not path.is_file():
        raise InputError(f"{path}: no such MCAP file")
    try:
        streams, skipped = _read_streams(path)
    except InputError:
        raise
    except Exception as error:  # noqa: BLE001 - any unreadable log is a bad input
        raise InputError(f"{path}: not a readable MCAP log ({error}); a killed recording can be fixed with "
                         "'vbi bag repair'") from None
    if not streams:
        named = "".join(f"; skipped {topic} ({reason})" for topic, reason in sorted(skipped.items()))
        raise InputError(f"{path}: no exportable streams (sensor, vehicle or tyre-load topics){named}")
    out_dir.mkdir(parents=True, exist_ok=True)
    arrays = {}
    result = Export(skipped=skipped)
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
        result.counts[topic] = time_s.size
    with atomic_output(out_dir / "streams.npz") as temporary:
        with open(temporary, "wb") as handle:
            np.savez(handle, **arrays)
    with atomic_output(out_dir / "metadata.json") as temporary:
        temporary.write_text(json.dumps(decoded(read_metadata(path)), indent=1))
    return result
