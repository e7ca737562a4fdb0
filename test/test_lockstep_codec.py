"""The lockstep messages' CDR codec against rclpy's own serializer and deserializer."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from vbi.protocol import Commit, Deflection, Finish, Loads
from vbi.ros.batch_serializer import padding_mask
from vbi.ros.lockstep import MessageClock, RawJointState, decode_message, encode_message, encode_window
from vbi_common.conventions import LockstepKey

TYRES = ["front_left", "front_right", "rear_left", "rear_right"]
CASES = [  # key, names, values per array
    (LockstepKey("0123456789ab", 0, 0, 0, "deflection"), TYRES, 8),
    (LockstepKey("0123456789ab", 4711, 12, 4711, "loads"), TYRES, 4 * 5199),
    (LockstepKey("r", 3, 1, 30, "commit"), ["a", "bc", "def"], 3),
    (LockstepKey("run", 12, 0, 0, "finish"), ["windows"], 1),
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


def test_protocol_messages_round_trip_through_their_bytes():
    clock = MessageClock(0.5, 0.001)
    loads = -np.arange(12.0).reshape(3, 4)
    messages = [
        Deflection("abc", "truck", 2, 3, 100, loads + 1, loads + 2, loads),
        Loads("abc", "truck", 2, 3, 100, loads + 1, loads + 2, loads),
        Commit("abc", "truck", 2, 4, 100, 102, loads + 1, loads + 2),
        Finish("abc", "truck", 7),
    ]
    for message in messages:
        raw = encode_message(message, TYRES if not isinstance(message, Finish) else [], clock)
        decoded, reason = decode_message(raw, "truck", 4, LockstepKey.KINDS)
        assert reason == "" and type(decoded) is type(message)
        for name, value in vars(message).items():
            assert np.array_equal(getattr(decoded, name), value), name
        if not isinstance(message, Finish):
            assert RawJointState.parse(raw).time_ns == 500_000_000 + 100 * 1_000_000
    raw = encode_message(messages[1], TYRES, clock)
    assert decode_message(raw, "truck", 3, ("loads",))[1] == "wrong_size"
    assert decode_message(raw, "truck", 4, ("deflection",))[1] == "bad_key"
    loads[1, 2] = np.nan
    bad = encode_message(Loads("abc", "truck", 2, 3, 100, loads, loads, loads), TYRES, clock)
    assert decode_message(bad, "truck", 4, ("loads",))[1] == "not_finite"
    assert decode_message(b"\x00\x01junk", "truck", 4, ("loads",))[1] == "malformed"


def test_empty_arrays_and_malformed_bytes():
    empty = JointState(name=["x"])
    empty.header.frame_id = "abc/0/0/0/loads"
    parsed = RawJointState.parse(serialize_message(empty))
    assert parsed.names == ["x"] and parsed.position.size == parsed.velocity.size == parsed.effort.size == 0
    good = encode_window(LockstepKey("abc", 0, 1, 0, "loads"), 0, TYRES, np.ones(8), np.ones(8), np.ones(8))
    for bad in (b"", good[:40], good[:-8], b"\x00\x07" + good[2:], good[:12] + b"\xff\xff\xff\x7f" + good[16:]):
        assert RawJointState.parse(bad) is None


def test_lockstep_keys_name_run_window_iteration_start_and_kind():
    key = LockstepKey("abc", 12, 3, 4100, "loads")
    assert key.encode() == "abc/12/3/4100/loads" and LockstepKey.decode("abc/12/3/4100/loads") == key
    for bad in ("abc/12/3/4", "abc/12/3/4/loads/5", "/1/1/0/loads", "abc/x/1/0/loads", "abc/1/1/-1/loads",
                "abc/1/1/0/other", "abc/1/p/0/commit"):
        assert LockstepKey.decode(bad) is None, bad
