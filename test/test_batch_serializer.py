"""The batch serializer against rclpy's own serialisation, byte for byte, and back through its deserializer."""

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped, Vector3Stamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from vbi.ros.batch_serializer import BatchSerializer, padding_mask
from vbi.ros.common import stamp


def _imu(frame: str) -> Imu:
    message = Imu()
    message.header.frame_id = frame
    message.orientation_covariance[0] = -1.0
    return message


def _loads() -> JointState:
    message = JointState()
    message.header.frame_id = "deck"
    message.name = ["front_left", "front_right", "rear_left", "rear_right"]
    message.position, message.velocity, message.effort = [0.0] * 4, [0.0] * 4, [0.0] * 4
    return message


CASES = [
    (Vector3Stamped, lambda: Vector3Stamped(), ["vector.z"], "header.stamp", "p1"),
    (TwistStamped, lambda: TwistStamped(), ["twist.linear.z"], "header.stamp", "p12"),
    (Imu, lambda: _imu("front_axle"), ["linear_acceleration.z", "angular_velocity.x", "angular_velocity.y"],
     "header.stamp", None),
    (JointState, _loads, [f"{array}[{i}]" for array in ("position", "velocity", "effort") for i in range(4)],
     "header.stamp", None),
    (Clock, lambda: Clock(), [], "clock", None),
]


@pytest.mark.parametrize("kind, make, fields, stamp_path, frame", CASES, ids=[case[0].__name__ for case in CASES])
def test_batch_equals_rclpy_serialisation(kind, make, fields, stamp_path, frame):
    template = make()
    if frame is not None:
        template.header.frame_id = frame
    serializer = BatchSerializer.for_template(template, fields, stamp_path)
    generator = np.random.default_rng(7)
    times = np.array([0, 1, 999_999_999, 1_000_000_000, 5_196_000_000, 86_400_123_456_789])
    shape = (times.size, len(fields))
    values = generator.standard_normal(shape) * 10.0 ** generator.integers(-9, 6, shape)
    batch = serializer.serialize(times, values)
    padding = padding_mask(template)
    assert padding.sum() < 0.1 * padding.size  # alignment and string terminators only
    for time_ns, row, data in zip(times, values, batch):
        expected = make()
        if frame is not None:
            expected.header.frame_id = frame
        *parents, name = stamp_path.split(".")
        holder = expected
        for part in parents:
            holder = getattr(holder, part)
        setattr(holder, name, stamp(int(time_ns)))
        for path, value in zip(fields, row):
            *parents, name = path.split(".")
            target = expected
            for part in parents:
                target = getattr(target, part)
            if "[" in name:
                name, index = name[:-1].split("[")
                getattr(target, name)[int(index)] = float(value)
            else:
                setattr(target, name, float(value))
        reference = np.frombuffer(serialize_message(expected), dtype=np.uint8)
        ours = np.frombuffer(data, dtype=np.uint8)
        assert ours.size == reference.size and np.array_equal(ours[~padding], reference[~padding])
        assert not ours[padding].any()
        assert deserialize_message(data, kind) == expected


def test_a_field_not_in_the_layout_is_refused():
    with pytest.raises(ValueError, match="vector.w"):
        BatchSerializer.for_template(Vector3Stamped(), ["vector.w"])
