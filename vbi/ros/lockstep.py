"""Lockstep messages between the vehicle node and the bridge node (the two halves of Figure 4).

Both directions use ``sensor_msgs/JointState`` with one "joint" per tyre and the window's samples flattened
sample-major into the arrays; ``header.stamp`` is the simulation time of the window's first sample and
``header.frame_id`` the key ``run_id/window/iteration`` (:class:`vbi_common.conventions.LockstepKey`).

* request, iteration i: position = tyre x [m], velocity = tyre dx/dt [m/s], effort = tyre load P [N, up];
  a request for iteration 1 of window w + 1 also commits window w (it was computed from the look-ahead below);
* response, iteration i: position = deck deflection under the tyre [m, up], velocity = its rate as the tyre
  sees it [m/s], effort = the loads it answers [N]; unless w is the last window the arrays run on over window
  w + 1 (whose first sample is w's last) with the loads held at their value at w's last sample: the
  look-ahead, iteration 0 of window w + 1 as if this answer were committed;
* request ``commit`` (the last window only): name = (start_sample, stop_sample), position = (start, stop),
  velocity = effort = 0.

The handshake and run state travel as JSON in ``std_msgs/String`` on the status topic.
"""

from __future__ import annotations

import array
import json
from dataclasses import dataclass

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from vbi.ros.common import NANOSECONDS
from vbi_common.conventions import LockstepKey


def _float_array(values: np.ndarray) -> array.array:
    data = array.array("d")
    data.frombytes(np.ascontiguousarray(values, dtype=float).tobytes())
    return data


def window_message(key: LockstepKey, time_ns: int, tyre_names: list[str], position, velocity, effort) -> JointState:
    message = JointState(name=tyre_names)
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(int(time_ns), NANOSECONDS)
    message.header.frame_id = key.encode()
    message.position = _float_array(position)
    message.velocity = _float_array(velocity)
    message.effort = _float_array(effort)
    return message


def commit_message(key: LockstepKey, time_ns: int, start: int, stop: int) -> JointState:
    return window_message(key, time_ns, ["start_sample", "stop_sample"], [start, stop], [0.0, 0.0], [0.0, 0.0])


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


def decode_window(message: JointState, samples: int, tyres: int) -> tuple[WindowData | None, str]:
    """The window's arrays, or None and the reason to drop it (bad key, wrong sizes, non-finite values)."""
    key = LockstepKey.decode(message.header.frame_id)
    if key is None:
        return None, "bad_key"
    expected = samples * tyres
    if len(message.name) != tyres or any(
        len(values) != expected for values in (message.position, message.velocity, message.effort)
    ):
        return None, "wrong_size"
    arrays = [np.frombuffer(values, dtype=float).reshape(samples, tyres) for values in
              (message.position, message.velocity, message.effort)]  # read-only views of the message's buffers
    if not all(np.isfinite(values).all() for values in arrays):
        return None, "not_finite"
    time_ns = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
    return WindowData(key, time_ns, *arrays), ""


def decode_commit(message: JointState) -> tuple[LockstepKey | None, tuple[int, int] | None]:
    key = LockstepKey.decode(message.header.frame_id)
    if key is None or key.step != "commit" or len(message.position) != 2:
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
