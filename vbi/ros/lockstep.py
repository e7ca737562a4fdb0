"""Lockstep messages between the vehicle node and the bridge node (the two halves of Figure 4).

Both directions use ``sensor_msgs/JointState`` with one "joint" per tyre and the samples flattened sample-major
into the arrays; ``header.stamp`` is the simulation time of the message's first sample and ``header.frame_id``
the key ``run_id/window/iteration/part`` (:class:`vbi_common.conventions.LockstepKey`). An iteration of a window
travels in parts (:func:`vbi.coupling.part_bounds`, from the vehicle node's ``part_steps``), each iteration's in
order, each part's first sample the previous one's last; part k of iteration i + 1 may come as soon as part k of
iteration i is answered (the vehicle integrates ahead, :mod:`vbi.coupling`).

* request, iteration i, part k: position = tyre x [m], velocity = tyre dx/dt [m/s], effort = tyre load P [N, up];
  part 0 of iteration 1 of window w + 1 also commits window w's newest complete iteration (it was computed from
  that iteration's look-ahead, below; the iteration integrated ahead of it is incomplete and discarded);
* response, iteration i, part k: position = deck deflection under the tyre [m, up], velocity = its rate as the
  tyre sees it [m/s], effort = the loads it answers [N]; for the last part, unless w is the last window, the
  arrays run on over window w + 1 (whose first sample is w's last) with the loads held at their value at w's last
  sample: the look-ahead, iteration 0 of window w + 1 as if this answer were committed (zero deflections where no
  tyre is on the deck);
* request ``commit`` (the last window only): name = (start_sample, stop_sample), position = (start, stop),
  velocity = effort = 0.

The handshake and run state travel as JSON in ``std_msgs/String`` on the status topic.

Window messages are written and read as their CDR bytes (``Publisher.publish(bytes)``, raw subscriptions):
encoding puts the arrays straight into the serialised message and decoding reads them in place, instead of
converting a Python message with thousands of floats in each direction (about half the cost of a W = 1 round
trip; bench/README.md). The layout is plain CDR (XCDR1) of ``sensor_msgs/JointState``, checked byte for byte
against rclpy's serializer in the tests; a node may still receive messages from any publisher of the type.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from std_msgs.msg import String

from vbi.ros.common import NANOSECONDS
from vbi_common.conventions import LockstepKey


_LITTLE_ENDIAN_CDR = b"\x00\x01\x00\x00"


def _aligned(offset: int, size: int) -> int:
    """The next offset aligned to ``size``, counted from the end of the 4-byte encapsulation header."""
    return offset + (-(offset - 4)) % size


def _string_size(offset: int, text: bytes) -> int:
    return _aligned(offset, 4) + 4 + len(text) + 1


@lru_cache(maxsize=64)
def _window_layout(frame_id_size: int, names: tuple[str, ...], size: int) -> tuple[bytes, int, tuple[int, ...]]:
    """A window message's bytes with everything but the stamp, frame id and array values written, the frame
    id's offset and the three arrays' offsets (each array ``size`` float64 values)."""
    strings = [b"\x00" * frame_id_size] + [name.encode() for name in names]
    layout, offset = [], 12  # after the encapsulation header and the stamp
    for index, text in enumerate(strings):
        if index == 1:  # the names' count precedes them
            offset = _aligned(offset, 4)
            layout.append((offset, len(names), b""))
            offset += 4
        offset = _aligned(offset, 4)
        layout.append((offset, len(text) + 1, text))
        offset += 4 + len(text) + 1
    starts = []
    for _ in range(3):
        offset = _aligned(offset, 4)
        layout.append((offset, size, b""))
        offset += 4
        if size:
            offset = _aligned(offset, 8)
            starts.append(offset)
            offset += 8 * size
        else:
            starts.append(offset)
    buffer = bytearray(offset)
    buffer[:4] = _LITTLE_ENDIAN_CDR
    for position, count, text in layout:
        struct.pack_into("<I", buffer, position, count)
        buffer[position + 4 : position + 4 + len(text)] = text
    return bytes(buffer), layout[0][0] + 4, tuple(starts)


def encode_window(key: LockstepKey, time_ns: int, tyre_names: list[str], position, velocity, effort) -> bytes:
    """The serialised JointState of a window message: header, names, and three float64 arrays of equal size."""
    frame_id = key.encode().encode()
    arrays = [np.ascontiguousarray(values, dtype="<f8").ravel() for values in (position, velocity, effort)]
    template, frame_offset, starts = _window_layout(len(frame_id), tuple(tyre_names), arrays[0].size)
    buffer = bytearray(template)
    struct.pack_into("<iI", buffer, 4, *divmod(int(time_ns), NANOSECONDS))
    buffer[frame_offset : frame_offset + len(frame_id)] = frame_id
    for values, start in zip(arrays, starts):
        if values.size != arrays[0].size:
            raise ValueError("a window message's three arrays must have one value per tyre and sample each")
        np.frombuffer(buffer, dtype="<f8", count=values.size, offset=start)[:] = values
    return bytes(buffer)


def commit_message(key: LockstepKey, time_ns: int, start: int, stop: int) -> bytes:
    return encode_window(key, time_ns, ["start_sample", "stop_sample"], [start, stop], [0.0, 0.0], [0.0, 0.0])


class RawJointState:
    """A serialised JointState read in place: frame id (the key), stamp, the names (decoded when asked for) and
    the three arrays (views of the bytes)."""

    __slots__ = ("frame_id", "time_ns", "name_count", "_name_spans", "_raw", "position", "velocity", "effort")

    def __init__(self, raw: bytes, frame_id: str, time_ns: int, name_spans: list[tuple[int, int]], arrays):
        self._raw, self.frame_id, self.time_ns = raw, frame_id, time_ns
        self._name_spans, self.name_count = name_spans, len(name_spans)
        self.position, self.velocity, self.effort = arrays

    @property
    def names(self) -> list[str]:
        return [self._raw[start:stop].decode() for start, stop in self._name_spans]

    @classmethod
    def parse(cls, raw: bytes) -> "RawJointState | None":
        """None if the bytes are not a well-formed CDR JointState."""
        if len(raw) < 16 or raw[0] != 0 or raw[1] not in (0, 1):
            return None
        order = "<" if raw[1] == 1 else ">"
        length = len(raw)
        try:
            sec, nanosec, size = struct.unpack_from(order + "iII", raw, 4)
            if size < 1 or 16 + size > length:
                raise ValueError("frame id out of range")
            frame_id = raw[16 : 15 + size].decode()
            offset = _aligned(16 + size, 4)
            (count,) = struct.unpack_from(order + "I", raw, offset)
            offset += 4
            if count > length:
                raise ValueError("too many names")
            spans = []
            for _ in range(count):
                offset = _aligned(offset, 4)
                (size,) = struct.unpack_from(order + "I", raw, offset)
                if size < 1 or offset + 4 + size > length:
                    raise ValueError("name out of range")
                spans.append((offset + 4, offset + 3 + size))
                offset += 4 + size
            arrays = []
            for _ in range(3):
                offset = _aligned(offset, 4)
                (size,) = struct.unpack_from(order + "I", raw, offset)
                offset = _aligned(offset + 4, 8) if size else offset + 4
                if offset + 8 * size > length:
                    raise ValueError("array out of range")
                arrays.append(np.frombuffer(raw, dtype=order + "f8", count=size, offset=offset))
                offset += 8 * size
        except (struct.error, ValueError, UnicodeDecodeError):
            return None
        return cls(raw, frame_id, sec * NANOSECONDS + nanosec, spans, arrays)


@dataclass(frozen=True)
class WindowData:
    """A decoded, validated window message: arrays shaped (samples, tyres)."""

    key: LockstepKey
    time_ns: int
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def rows(self, first: int, stop: int) -> "WindowData":
        """Samples first..stop-1 (an answer's own window, or the look-ahead that follows it)."""
        return WindowData(self.key, self.time_ns, self.position[first:stop], self.velocity[first:stop],
                          self.effort[first:stop])


def decode_window(message: RawJointState, samples: int, tyres: int) -> tuple[WindowData | None, str]:
    """The window's arrays, or None and the reason to drop it (bad key, wrong sizes, non-finite values)."""
    key = LockstepKey.decode(message.frame_id)
    if key is None:
        return None, "bad_key"
    expected = samples * tyres
    if message.name_count != tyres or any(
        values.size != expected for values in (message.position, message.velocity, message.effort)
    ):
        return None, "wrong_size"
    arrays = [values.reshape(samples, tyres) for values in (message.position, message.velocity, message.effort)]
    if not all(np.isfinite(values).all() for values in arrays):
        return None, "not_finite"
    return WindowData(key, message.time_ns, *arrays), ""


def decode_commit(message: RawJointState) -> tuple[LockstepKey | None, tuple[int, int] | None]:
    key = LockstepKey.decode(message.frame_id)
    if key is None or key.step != "commit" or message.position.size != 2:
        return None, None
    start, stop = message.position
    if not (np.isfinite(start) and np.isfinite(stop)):
        return None, None
    return key, (int(start), int(stop))


def status_message(**fields) -> String:
    return String(data=json.dumps(fields, sort_keys=True))


def decode_status(message: String) -> dict | None:
    try:
        data = json.loads(message.data)
    except (json.JSONDecodeError, TypeError):
        return None
    return data if isinstance(data, dict) and "node" in data and "state" in data else None
