"""Export an MCAP log's streams for SHM tools that do not read MCAP: one CSV per stream and one NPZ.

Every stream gives its header stamps (``time_s``, simulation time) and the vertical component as recorded, in
columns named with their units: displacement ``vector.z`` (``displacement_m``), velocity ``twist.linear.z``
(``velocity_m_s``), acceleration ``linear_acceleration.z`` as sensor_msgs/Imu carries it, a + g
(``acceleration_plus_g_m_s2``; ``acceleration_m_s2`` from a bridge run with ``accelerometer_includes_gravity``
false; ``linear_acceleration_z_m_s2`` when the log does not say). Tyre loads give one column per tyre
(``<tyre>_force_n``: contact force, down positive), the vehicle's DOFs q'' per DOF (``<dof>_acceleration_m_s2``
or ``_rad_s2``). ``metadata.json`` holds the log's Metadata records and ``vbi.export``: every stream's columns,
units and g convention, the tyre and DOF names.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from vbi.ground_truth import RUN, decoded
from vbi.ros.mcap_log import read_metadata
from vbi_common.constants import GRAVITY_M_S2
from vbi_common.errors import InputError
from vbi_common.files import atomic_output

_MAGIC = b"\x89MCAP0\r\n"
_EXPORTED = ("geometry_msgs/msg/Vector3Stamped", "geometry_msgs/msg/TwistStamped", "sensor_msgs/msg/Imu",
             "sensor_msgs/msg/JointState")
#: The record of metadata.json describing the exported files.
EXPORT_RECORD = "vbi.export"
#: The column name (before its units) of an Imu stream's acceleration: with g, without g, not stated.
_ACCELERATION = {True: "acceleration_plus_g", False: "acceleration", None: "linear_acceleration_z"}
#: Units of a vehicle DOF's q'' by the first letter of its name (z: vertical translation; theta, phi: pitch, roll).
_DOF_UNITS = {"z": ("m_s2", "m/s^2"), "t": ("rad_s2", "rad/s^2"), "p": ("rad_s2", "rad/s^2")}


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
            entry = streams.setdefault(channel.topic, {"time": [], "values": [], "names": None,
                                                       "schema": schema.name})
            entry["time"].append(stamp)
            entry["values"].append(values)
            if schema.name == "sensor_msgs/msg/JointState":
                entry["names"] = list(message.name)
    return streams, skipped


def _imu_includes_gravity(topic: str, run: dict | None) -> bool | None:
    """Whether an Imu stream's linear_acceleration.z is a + g: the bridge's sensors as its run record says
    (``bridge_acceleration_includes_gravity``), the vehicle node's IMUs always (in any vbi log), else unknown."""
    if run is None:
        return None
    if topic.startswith("/bridge/"):
        return run.get("bridge_acceleration_includes_gravity")
    return True


def _description(topic: str, schema: str, names: list[str] | None, width: int, run: dict | None) -> dict:
    """What a stream's ``width`` columns hold: names with units, the units, the field read, the g convention."""
    if schema == "geometry_msgs/msg/Vector3Stamped":
        return {"field": "vector.z", "columns": ["displacement_m"], "units": ["m"]}
    if schema == "geometry_msgs/msg/TwistStamped":
        return {"field": "twist.linear.z", "columns": ["velocity_m_s"], "units": ["m/s"]}
    if schema == "sensor_msgs/msg/Imu":
        gravity = _imu_includes_gravity(topic, run)
        return {"field": "linear_acceleration.z", "columns": [f"{_ACCELERATION[gravity]}_m_s2"], "units": ["m/s^2"],
                "includes_gravity": gravity}
    if topic.endswith("/dofs") and names:
        units = [_DOF_UNITS.get(name[:1], ("si", "m/s^2 or rad/s^2")) for name in names]
        return {"field": "effort (q'' per DOF)", "columns": [f"{n}_acceleration_{u[0]}" for n, u in zip(names, units)],
                "units": [u[1] for u in units], "includes_gravity": False}
    if topic.endswith("/tyre_loads") and names:
        return {"field": "effort (contact force per tyre, down positive)", "columns": [f"{n}_force_n" for n in names],
                "units": ["N"] * len(names)}
    return {"field": "effort", "columns": names or [f"effort_{k}" for k in range(width)], "units": [None] * width}


def _names_by_vehicle(streams: dict, stream: str) -> dict[str, list[str]]:
    """vehicle -> the names of its /vehicle/NAME/<stream> JointState (tyres or DOFs)."""
    suffix = f"/{stream}"
    return {topic.split("/")[2]: entry["names"] for topic, entry in sorted(streams.items())
            if topic.startswith("/vehicle/") and topic.endswith(suffix) and entry["names"]}


def export_log(path: str | Path, out_dir: str | Path) -> Export:
    """Write out_dir/<stream>.csv and out_dir/streams.npz from every channel that decodes (channels in another
    encoding, e.g. JSON written by another tool, or that fail to decode are skipped and named), and
    out_dir/metadata.json: the log's Metadata records (scenario, run, software, modal ground truth) decoded, and
    ``vbi.export`` (each stream's columns, units and g convention; the tyre and DOF names). In streams.npz each
    stream has ``NAME__time_s``, ``NAME__values`` (n, or n x columns) and ``NAME__columns`` (the CSV header's)."""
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
    metadata = decoded(read_metadata(path))
    run = metadata.get(RUN)
    out_dir.mkdir(parents=True, exist_ok=True)
    arrays = {}
    described = {}
    result = Export(skipped=skipped)
    for topic, entry in sorted(streams.items()):
        name = _stream_name(topic)
        time_s = np.array(entry["time"])
        values = np.array(entry["values"], dtype=float)
        description = _description(topic, entry["schema"], entry["names"], values.shape[1], run)
        with atomic_output(out_dir / f"{name}.csv") as temporary, open(temporary, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["time_s", *description["columns"]])
            writer.writerows([repr(float(t)), *(repr(float(v)) for v in row)] for t, row in zip(time_s, values))
        arrays[f"{name}__time_s"] = time_s
        arrays[f"{name}__values"] = values if values.shape[1] > 1 else values[:, 0]
        arrays[f"{name}__columns"] = np.array(description["columns"])
        described[name] = {"topic": topic, "csv": f"{name}.csv", **description}
        result.counts[topic] = time_s.size
    with atomic_output(out_dir / "streams.npz") as temporary:
        with open(temporary, "wb") as handle:
            np.savez(handle, **arrays)
    metadata[EXPORT_RECORD] = {"gravity_m_s2": GRAVITY_M_S2, "tyre_names": _names_by_vehicle(streams, "tyre_loads"),
                               "dof_names": _names_by_vehicle(streams, "dofs"), "streams": described}
    with atomic_output(out_dir / "metadata.json") as temporary:
        temporary.write_text(json.dumps(metadata, indent=1))
    return result
