"""The lockstep protocol's messages on ROS topics (docs/protocol.md): the typed messages of :mod:`vbi.protocol`
as ``sensor_msgs/JointState`` bytes, and the hello as JSON on the status topic.

A window message has one "joint" per tyre of its vehicle and the samples flattened sample-major into the
arrays; ``header.frame_id`` is the key ``run_id/window/iteration/start/kind``
(:class:`vbi_common.conventions.LockstepKey`) and ``header.stamp`` the time of sample ``start``:

* deflection (bridge -> vehicle): position = deck deflection under the tyre [m, up], velocity = its rate as the
  tyre sees it [m/s], effort = the loads the bridge solved with [N, up];
* loads (vehicle -> bridge): position = tyre x [m], velocity = tyre dx/dt [m/s], effort = tyre load P [N, up];
* commit (bridge -> vehicle): position, velocity = the converged deflection and rate, effort = 0;
* finish (bridge -> vehicle): one joint "windows" holding the number of windows.

The messages are written and read as their CDR bytes (``Publisher.publish(bytes)``, raw subscriptions):
encoding puts the arrays straight into the serialised message and decoding reads them in place, instead of
converting a Python message with thousands of floats (about half the cost of a W = 1 round trip;
bench/README.md). The layout is plain CDR (XCDR1) of ``sensor_msgs/JointState``, checked byte for byte against
rclpy's serializer in the tests; a node may still receive messages from any publisher of the type. The bridge's
topics of each vehicle are :class:`VehicleLinks`.
"""

from __future__ import annotations

import json
import struct
from functools import lru_cache

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from vbi.protocol import Commit, Deflection, Finish, Hello, Loads, Message
from vbi.ros.common import NANOSECONDS, ros_qos
from vbi_common.conventions import Conventions, LockstepKey

_LITTLE_ENDIAN_CDR = b"\x00\x01\x00\x00"


def _aligned(offset: int, size: int) -> int:
    """The next offset aligned to ``size``, counted from the end of the 4-byte encapsulation header."""
    return offset + (-(offset - 4)) % size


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


def encode_window(key: LockstepKey | str, time_ns: int, tyre_names: list[str], position, velocity, effort) -> bytes:
    """The serialised JointState of a window message (or of any frame id given as a string): header, names, and
    three float64 arrays of equal size."""
    frame_id = (key if isinstance(key, str) else key.encode()).encode()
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
    def parse(cls, raw: bytes) -> RawJointState | None:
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


class MessageClock:
    """Stamps of a run's samples: t = start_time_s + k dt, in integer nanoseconds."""

    def __init__(self, start_time_s: float, time_step_s: float):
        self.start_ns = int(round(start_time_s * NANOSECONDS))
        self.dt_ns = int(round(time_step_s * NANOSECONDS))

    def stamp_ns(self, sample: int) -> int:
        return self.start_ns + sample * self.dt_ns


def encode_message(message: Message, tyre_names: list[str], clock: MessageClock) -> bytes:
    """The CDR bytes of a deflection, loads, commit or finish message."""
    if isinstance(message, Finish):
        key = LockstepKey(message.run_id, message.windows, 0, 0, "finish")
        return encode_window(key, 0, ["windows"], [float(message.windows)], [0.0], [0.0])
    if isinstance(message, Deflection):
        kind, arrays = "deflection", (message.deflection_m, message.deflection_rate_m_s, message.loads_n)
    elif isinstance(message, Loads):
        kind, arrays = "loads", (message.tyre_x_m, message.tyre_speed_m_s, message.loads_n)
    elif isinstance(message, Commit):
        kind = "commit"
        arrays = (message.deflection_m, message.deflection_rate_m_s, np.zeros_like(message.deflection_m))
    else:
        raise TypeError(f"no lockstep encoding for {type(message).__name__}")
    key = LockstepKey(message.run_id, message.window, message.iteration, message.start, kind)
    return encode_window(key, clock.stamp_ns(message.start), tyre_names, *arrays)


def decode_message(raw: bytes, vehicle: str, tyres: int, kinds: tuple[str, ...]) -> tuple[Message | None, str]:
    """A lockstep message of ``vehicle`` (its topic) with ``tyres`` joints and one of ``kinds``, or None and the
    reason to drop it (malformed, bad_key, wrong_size, not_finite)."""
    message = RawJointState.parse(raw)
    if message is None:
        return None, "malformed"
    key = LockstepKey.decode(message.frame_id)
    if key is None or key.kind not in kinds:
        return None, "bad_key"
    arrays = (message.position, message.velocity, message.effort)
    if key.kind == "finish":
        if message.name_count != 1 or any(values.size != 1 for values in arrays):
            return None, "wrong_size"
        return Finish(key.run_id, vehicle, key.window), ""
    size = message.position.size
    if message.name_count != tyres or size == 0 or size % tyres or any(values.size != size for values in arrays):
        return None, "wrong_size"
    if not all(np.isfinite(values).all() for values in arrays):
        return None, "not_finite"
    position, velocity, effort = (values.reshape(size // tyres, tyres) for values in arrays)
    if key.kind == "deflection":
        return Deflection(key.run_id, vehicle, key.window, key.iteration, key.start, position, velocity, effort), ""
    if key.kind == "loads":
        return Loads(key.run_id, vehicle, key.window, key.iteration, key.start, position, velocity, effort), ""
    stop = key.start + size // tyres - 1
    return Commit(key.run_id, vehicle, key.window, key.iteration, key.start, stop, position, velocity), ""


def encode_road(run_id: str, tyre_names: list[str], x_m: np.ndarray, elevation_m: np.ndarray,
                slope: np.ndarray) -> bytes:
    """A vehicle's road message (docs/protocol.md): frame id ``run_id``, one joint per tyre, station-major:
    position = r(x_i) on the tyre's wheel line [m, up], velocity = dr/dx there [-], effort = x_i [m]; ``x_m``
    (stations,), ``elevation_m`` and ``slope`` (stations, tyres)."""
    stations = np.repeat(np.asarray(x_m, dtype=float)[:, None], len(tyre_names), axis=1)
    return encode_window(run_id, 0, tyre_names, elevation_m, slope, stations)


def status_message(**fields) -> String:
    return String(data=json.dumps(fields, sort_keys=True))


def decode_status(message: String) -> dict | None:
    try:
        data = json.loads(message.data)
    except (json.JSONDecodeError, TypeError):
        return None
    return data if isinstance(data, dict) and "node" in data and "state" in data else None


def hello_status(hello: Hello, **extra) -> String:
    """A vehicle's hello on the status topic (docs/protocol.md)."""
    return status_message(node="vehicle", state="hello", vehicle=hello.vehicle, run_id=hello.run_id,
                          scenario_hash=hello.scenario_hash, tyre_names=list(hello.tyre_names),
                          initial_loads_n=np.asarray(hello.initial_loads_n).tolist(), **extra)


def decode_hello(status: dict, scenario_hash: str) -> Hello | None:
    """The hello in a vehicle's status, or None if it is not a well-formed one; a hello without a scenario hash
    (an external vehicle) is taken as agreeing with ``scenario_hash``, one without ``initial_loads_n`` is a plan
    request (its loads None)."""
    try:
        names = tuple(str(name) for name in status["tyre_names"])
        loads = status.get("initial_loads_n")
        loads = None if loads is None else np.asarray(loads, dtype=float).reshape(-1)
        return Hello(str(status["run_id"]), str(status["vehicle"]), str(status.get("scenario_hash") or scenario_hash),
                     names, loads)
    except (KeyError, TypeError, ValueError):
        return None


class VehicleLinks:
    """The bridge's lockstep topics of each vehicle (docs/protocol.md): its deflection and road publishers and its
    loads subscription, which calls ``on_loads(vehicle, raw)``; with the QoS of msg_config/topics.yaml."""

    def __init__(self, node: Node, conventions: Conventions, tyre_names: dict[str, list[str]], on_loads):
        self.tyre_names = tyre_names
        self.deflection, self.road, self.loads = {}, {}, {}
        for name in tyre_names:
            spec = conventions.lockstep_topic("deflection", name)
            self.deflection[name] = node.create_publisher(JointState, spec.topic, ros_qos(conventions.qos(spec)))
            spec = conventions.lockstep_topic("road", name)
            self.road[name] = node.create_publisher(JointState, spec.topic, ros_qos(conventions.qos(spec)))
            spec = conventions.lockstep_topic("loads", name)
            self.loads[name] = node.create_subscription(JointState, spec.topic,
                                                        lambda raw, vehicle=name: on_loads(vehicle, raw),
                                                        ros_qos(conventions.qos(spec)), raw=True)

    def matched(self) -> bool:
        """Every vehicle's deflection topic has its subscriber and its loads topic its publisher."""
        return all(self.deflection[name].get_subscription_count() >= 1 and self.loads[name].get_publisher_count() >= 1
                   for name in self.tyre_names)

    def send(self, messages: list[Message], clock: MessageClock) -> None:
        """Publish the session's messages on their vehicles' deflection topics (:func:`encode_message`)."""
        for message in messages:
            self.deflection[message.vehicle].publish(encode_message(message, self.tyre_names[message.vehicle], clock))

    def publish_road(self, messages: dict[str, bytes]) -> None:
        """Publish each vehicle's road message (:func:`vbi.ros.handshake.run_road`) on its latched road topic."""
        for name, message in messages.items():
            self.road[name].publish(message)
