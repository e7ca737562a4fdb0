"""MCAP logs in the ROS 2 profile, written from serialised (CDR) messages: what rosbag2 writes, no rosbag2.

* header profile ``ros2``; one ``ros2msg`` schema per type, named ``pkg/msg/Type``, with its dependencies;
* channels with ``cdr`` encoding and ``offered_qos_profiles`` metadata carrying every field rosbag2 writes;
* zstd chunks of ``chunk_size_bytes``, message indexes, statistics and the full summary, written by
  :meth:`McapLog.close` (call it from a ``finally``). Every completed chunk is flushed to disk at once, so a
  killed writer loses at most the open chunk, which :func:`repair` drops.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from vbi.ros.schemas import message_definition
from vbi_common.conventions import QosProfile
from vbi_common.errors import InputError

LIBRARY = "vbi"
_INFINITE = {"sec": 9223372036, "nsec": 854775807}


def _duration(seconds: float) -> dict:
    if seconds <= 0:
        return dict(_INFINITE)
    whole = int(seconds)
    return {"sec": whole, "nsec": int(round((seconds - whole) * 1e9))}


def qos_metadata(profile: QosProfile) -> str:
    """offered_qos_profiles as rosbag2 writes it: a YAML list with one publisher's profile."""
    fields = {
        "history": profile.history,
        "depth": profile.depth,
        "reliability": profile.reliability,
        "durability": profile.durability,
        "deadline": _duration(profile.deadline_s),
        "lifespan": _duration(profile.lifespan_s),
        "liveliness": profile.liveliness,
        "liveliness_lease_duration": _duration(profile.liveliness_lease_duration_s),
        "avoid_ros_namespace_conventions": "true" if profile.avoid_ros_namespace_conventions else "false",
    }
    lines = []
    for index, (key, value) in enumerate(fields.items()):
        prefix = "- " if index == 0 else "  "
        if isinstance(value, dict):
            lines.append(f"{prefix}{key}:")
            lines += [f"    {inner}: {number}" for inner, number in value.items()]
        else:
            lines.append(f"{prefix}{key}: {value}")
    return "\n".join(lines)


class _FlushingFile:
    """A file whose every write reaches the OS at once (the MCAP writer writes whole chunks). Deliberately
    not an io.RawIOBase: the writer would wrap that in a buffer of its own."""

    def __init__(self, path: Path):
        self._file = open(path, "wb")

    def write(self, data) -> int:
        written = self._file.write(data)
        self._file.flush()
        return written

    def flush(self) -> None:
        self._file.flush()

    def tell(self) -> int:
        return self._file.tell()

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()


class McapLog:
    """Append serialised ROS 2 messages to an MCAP file; :meth:`close` writes the summary."""

    def __init__(self, path: str | Path, chunk_size_bytes: int = 256 * 1024):
        self.path = Path(path)
        self._file = _FlushingFile(self.path)
        self._writer = Writer(self._file, chunk_size=chunk_size_bytes, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self.message_counts: dict[str, int] = {}
        self.closed = False

    def add_channel(self, topic: str, type_name: str, qos: QosProfile) -> int:
        if topic in self._channels:
            return self._channels[topic]
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding="ros2msg", data=message_definition(type_name).encode()
            )
        channel = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": qos_metadata(qos)},
        )
        self._channels[topic] = channel
        self._sequence[topic] = 0
        self.message_counts[topic] = 0
        return channel

    def write(self, topic: str, data: bytes, log_time_ns: int) -> None:
        self._writer.add_message(
            self._channels[topic], log_time=log_time_ns, data=data, publish_time=log_time_ns,
            sequence=self._sequence[topic],
        )
        self._sequence[topic] += 1
        self.message_counts[topic] += 1

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP Metadata record (the format's own key-value record, indexed in the summary)."""
        self._writer.add_metadata(name, data)

    def close(self) -> None:
        """Write the open chunk, the indexes and the summary; safe to call twice."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()


def read_messages(path: str | Path, topics: list[str] | None = None):
    """(topic, schema name, log time ns, CDR bytes) in log-time order."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        for schema, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
            yield channel.topic, schema.name if schema else "", message.log_time, message.data


#: The first field types of a message that starts with its time stamp (a header, or a time as /clock's).
_STAMP_FIELDS = {"Header", "std_msgs/Header", "std_msgs/msg/Header", "builtin_interfaces/Time",
                 "builtin_interfaces/msg/Time"}


def _first_field_type(definition: str) -> str:
    for line in definition.splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            return line.split()[0]
    return ""


def stamped_topics(path: str | Path) -> set[str]:
    """The topics of a log whose ros2msg schema starts with a std_msgs/Header or a builtin_interfaces/Time
    (every stream of the suite, and /clock): their messages carry their simulation time (:func:`stamp_ns`)."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    if summary is None:
        return set()
    return {channel.topic for channel in summary.channels.values()
            if channel.schema_id in summary.schemas and summary.schemas[channel.schema_id].encoding == "ros2msg"
            and _first_field_type(summary.schemas[channel.schema_id].data.decode(errors="replace")) in _STAMP_FIELDS}


def stamp_ns(data: bytes) -> int:
    """The time stamp that starts a serialised message of a stamped topic (:func:`stamped_topics`): after the
    4-byte CDR encapsulation header (its second byte odd: little endian), int32 sec and uint32 nanosec."""
    seconds, nanoseconds = struct.unpack_from("<iI" if data[1] & 1 else ">iI", data, 4)
    return seconds * 1_000_000_000 + nanoseconds


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """name -> key-value data of every Metadata record of a log (the last of a name wins)."""
    with open(path, "rb") as stream:
        return {record.name: dict(record.metadata) for record in make_reader(stream).iter_metadata()}


def channels(path: str | Path) -> dict[str, tuple[str, dict]]:
    """topic -> (schema name, channel metadata) from the summary."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    if summary is None:
        raise ValueError(f"{path}: the MCAP file has no summary (was it closed? try 'vbi bag repair')")
    return {
        channel.topic: (summary.schemas[channel.schema_id].name, dict(channel.metadata))
        for channel in summary.channels.values()
    }


def repair(source: str | Path, target: str | Path) -> dict[str, int]:
    """Copy every complete record of a truncated MCAP (a killed recorder) into a valid, summarised MCAP.
    InputError, and nothing written, if source does not start with the MCAP magic and a header record."""
    schemas: dict[int, Schema] = {}
    channel_records: dict[int, Channel] = {}
    messages: list[Message] = []
    metadata: list[Metadata] = []
    with open(source, "rb") as stream:
        records = StreamReader(stream, skip_magic=False).records
        try:
            first = next(records)
        except Exception:  # noqa: BLE001 - no magic, or too short for a header: whatever the reader says
            first = None
        if not isinstance(first, Header):
            raise InputError(f"{source}: not an MCAP file (it does not start with the MCAP magic and header)")
        try:
            for record in records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channel_records[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
                elif isinstance(record, Metadata):
                    metadata.append(record)
        except Exception:  # noqa: BLE001 - a truncated tail ends the readable part, whatever the reader says
            pass
    counts: dict[str, int] = {}
    with open(target, "wb") as output:
        writer = Writer(output, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library=LIBRARY)
        schema_ids = {
            old: writer.register_schema(name=s.name, encoding=s.encoding, data=s.data) for old, s in schemas.items()
        }
        channel_ids = {}
        for old, channel in channel_records.items():
            channel_ids[old] = writer.register_channel(
                topic=channel.topic, message_encoding=channel.message_encoding,
                schema_id=schema_ids.get(channel.schema_id, 0), metadata=channel.metadata,
            )
            counts[channel.topic] = 0
        for message in messages:
            if message.channel_id in channel_ids:
                writer.add_message(channel_ids[message.channel_id], message.log_time, message.data,
                                   message.publish_time, message.sequence)
                counts[channel_records[message.channel_id].topic] += 1
        for record in metadata:
            writer.add_metadata(record.name, record.metadata)
        writer.finish()
    return counts
