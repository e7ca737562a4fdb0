"""The lockstep messages' CDR codec against rclpy's own serializer and deserializer."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from vbi.ros.batch_serializer import padding_mask
from vbi.ros.lockstep import RawJointState, commit_message, decode_commit, decode_window, encode_window
from vbi_common.conventions import LockstepKey

TYRES = ["front_left", "front_right", "rear_left", "rear_right"]
CASES = [  # key, names, values per array
    (LockstepKey("0123456789ab", 0, "0"), TYRES, 8),
    (LockstepKey("0123456789ab", 4711, "12"), TYRES, 4 * 5199),
    (LockstepKey("r", 3, "1"), ["a", "bc", "def"], 3),
    (LockstepKey("run", 12, "commit"), ["start_sample", "stop_sample"], 2),
]


def _message(key: LockstepKey, names, values: list[np.ndarray], time_ns: int) -> JointState:
    message = JointState(name=names)
    message.header.frame_id = key.encode()
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(time_ns, 1_000_000_000)
    message.position, message.velocity, message.effort = (array.tolist() for array in values)
    return message


@pytest.mark.parametrize("key, names, size", CASES)
def test_encoded_windows_are_what_rclpy_serialises(key, names, size):
    generator = np.random.default_rng(size)
    values = [generator.standard_normal(size) for _ in range(3)]
    time_ns = 5_197_000_000 + size
    encoded = encode_window(key, time_ns, names, *values)
    reference = _message(key, names, values, time_ns)
    assert deserialize_message(encoded, JointState) == reference
    expected = serialize_message(reference)
    assert len(encoded) == len(expected)
    if size < 100:  # the padding probe flips every byte in turn
        ignored = padding_mask(reference)
        ours, theirs = np.frombuffer(encoded, np.uint8), np.frombuffer(expected, np.uint8)
        assert np.array_equal(ours[~ignored], theirs[~ignored])


@pytest.mark.parametrize("key, names, size", CASES)
def test_rclpy_serialised_windows_are_read_in_place(key, names, size):
    generator = np.random.default_rng(size + 1)
    values = [generator.standard_normal(size) for _ in range(3)]
    parsed = RawJointState.parse(serialize_message(_message(key, names, values, 123_456_789_012)))
    assert parsed.frame_id == key.encode() and parsed.names == names and parsed.time_ns == 123_456_789_012
    for read, written in zip((parsed.position, parsed.velocity, parsed.effort), values):
        assert np.array_equal(read, written)


def test_windows_decode_to_their_arrays_and_commits_to_their_bounds():
    key = LockstepKey("abc", 2, "3")
    loads = -np.arange(12.0).reshape(3, 4)
    data, reason = decode_window(RawJointState.parse(encode_window(key, 7, TYRES, loads + 1, loads + 2, loads)), 3, 4)
    assert reason == "" and data.key == key and data.time_ns == 7 and np.array_equal(data.effort, loads)
    assert decode_window(RawJointState.parse(encode_window(key, 7, TYRES, loads, loads, loads)), 4, 4)[1] == "wrong_size"
    loads[1, 2] = np.nan
    assert decode_window(RawJointState.parse(encode_window(key, 7, TYRES, loads, loads, loads)), 3, 4)[1] == "not_finite"
    commit = RawJointState.parse(commit_message(LockstepKey("abc", 2, "commit"), 0, 100, 150))
    assert decode_commit(commit) == (LockstepKey("abc", 2, "commit"), (100, 150))


def test_empty_arrays_and_malformed_bytes():
    empty = JointState(name=["x"])
    empty.header.frame_id = "abc/0/0"
    parsed = RawJointState.parse(serialize_message(empty))
    assert parsed.names == ["x"] and parsed.position.size == parsed.velocity.size == parsed.effort.size == 0
    good = encode_window(LockstepKey("abc", 0, "1"), 0, TYRES, np.ones(8), np.ones(8), np.ones(8))
    for bad in (b"", good[:40], good[:-8], b"\x00\x07" + good[2:], good[:12] + b"\xff\xff\xff\x7f" + good[16:]):
        assert RawJointState.parse(bad) is None


def test_lockstep_keys_name_run_window_iteration_and_part():
    key = LockstepKey("abc", 12, "3", 4)
    assert key.encode() == "abc/12/3/4" and LockstepKey.decode("abc/12/3/4") == key and key.iteration == 3
    assert LockstepKey.decode("abc/2/commit/0") == LockstepKey("abc", 2, "commit") and \
        LockstepKey("abc", 2, "commit").iteration is None
    for bad in ("abc/12/3", "abc/12/3/4/5", "/1/1/0", "abc/x/1/0", "abc/1/1/-1", "abc/1/other/0", "abc/1/1/p"):
        assert LockstepKey.decode(bad) is None, bad
