"""A node's sample streams: one publisher per stream of committed samples (the bridge's sensors and /clock, a
vehicle's Imu and JointState streams), each with the :class:`BatchSerializer` of its fixed-layout message, published
sample by sample across the streams (:func:`publish_samples`); the streams' messages as msg_config/topics.yaml
names them (:meth:`SampleStreams.of_sensor_points`, :meth:`SampleStreams.of_vehicle`)."""

from __future__ import annotations

from collections.abc import Callable, Hashable

import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from vbi.ros.batch_serializer import BatchSerializer, publish_samples
from vbi.ros.common import message_class, ros_qos
from vbi_common.choices import SENSOR_QUANTITIES
from vbi_common.conventions import IMU_STREAM_DOFS, Conventions, vehicle_streams

#: The varying field of each sensor message type of msg_config/topics.yaml (vertical, z up).
SENSOR_FIELDS = {"geometry_msgs/msg/Vector3Stamped": "vector.z", "geometry_msgs/msg/TwistStamped": "twist.linear.z",
                 "sensor_msgs/msg/Imu": "linear_acceleration.z"}


def sensor_template(type_name: str, frame_id: str):
    """A sensor message of type ``type_name`` with its frame id; an Imu has no orientation or rate (an
    accelerometer)."""
    template = message_class(type_name)()
    template.header.frame_id = frame_id
    if isinstance(template, Imu):
        template.orientation_covariance[0] = -1.0
        template.angular_velocity_covariance[0] = -1.0
    return template


def stream_template(stream: str, vehicle: str, dof_names, tyre_names: list[str]) -> tuple:
    """A vehicle stream's message template and its varying fields: an Imu per body or axle (vertical acceleration,
    roll and pitch rates; no orientation estimate), a JointState of the DOFs or of the tyres (q, q', q'' or u, u',
    N)."""
    if stream in IMU_STREAM_DOFS:
        template = Imu()
        template.header.frame_id = f"{vehicle}/{stream}"
        template.orientation_covariance[0] = -1.0
        return template, ["linear_acceleration.z", "angular_velocity.x", "angular_velocity.y"]
    names = list(dof_names) if stream == "dofs" else tyre_names
    template = JointState()
    template.header.frame_id = vehicle if stream == "dofs" else "deck"
    template.name = names
    template.position, template.velocity, template.effort = ([0.0] * len(names) for _ in range(3))
    return template, [f"{array}[{index}]" for array in ("position", "velocity", "effort")
                      for index in range(len(names))]


class SampleStreams:
    """Streams by key: (publisher, topic, serializer) each, in the order they were added."""

    def __init__(self, node: Node):
        self.node = node
        self.streams: dict[Hashable, tuple] = {}

    @classmethod
    def of_sensor_points(cls, node: Node, conventions: Conventions, points) -> SampleStreams:
        """The bridge's streams: per sensor point of ``points`` and quantity, keyed (point id, quantity), the sensor
        message of msg_config/topics.yaml; then ``"clock"``."""
        streams = cls(node)
        for point_id in (point.id for point in points):
            for quantity in SENSOR_QUANTITIES:
                spec = conventions.sensor(point_id, quantity)
                streams.add((point_id, quantity), sensor_template(spec.type, f"p{point_id}"),
                            [SENSOR_FIELDS[spec.type]], spec.topic, ros_qos(conventions.qos(spec)))
        streams.add("clock", Clock(), [], conventions.clock.topic, ros_qos(conventions.qos(conventions.clock)),
                    stamp="clock")
        return streams

    @classmethod
    def of_vehicle(cls, node: Node, conventions: Conventions, vehicle: str, dof_names,
                   tyre_names: list[str]) -> SampleStreams:
        """A vehicle's streams (:func:`vbi_common.conventions.vehicle_streams`) under ``/vehicle/NAME/``."""
        streams = cls(node)
        for stream in vehicle_streams(dof_names):
            spec = conventions.vehicle_stream(vehicle, stream)
            streams.add(stream, *stream_template(stream, vehicle, dof_names, tyre_names), spec.topic,
                        ros_qos(conventions.qos(spec)))
        return streams

    def add(self, key: Hashable, template, fields: list[str], topic: str, qos: QoSProfile,
            stamp: str = "header.stamp") -> None:
        """A stream of messages like ``template`` with its stamp (``stamp``) and the float64 ``fields`` varying."""
        publisher = self.node.create_publisher(type(template), topic, qos)
        self.streams[key] = (publisher, topic, BatchSerializer.for_template(template, fields, stamp=stamp))

    def publisher(self, key: Hashable):
        """The publisher of stream ``key``."""
        return self.streams[key][0]

    def topics(self) -> list[tuple]:
        """(publisher, topic) of every stream."""
        return [(publisher, topic) for publisher, topic, _ in self.streams.values()]

    def publish(self, times_ns: np.ndarray, values: Callable[[Hashable], np.ndarray], published: dict[str, int],
                before_sample=None, before_stream=None) -> None:
        """Publish one message per stamp on every stream: ``values(key)`` (samples, fields) each, then sample by
        sample across the streams; count them per topic in ``published``. ``before_stream()`` runs before each
        stream is serialised, ``before_sample(index)`` before each sample is published (pacing)."""
        serialized = []
        for key, (publisher, topic, serializer) in self.streams.items():
            if before_stream is not None:
                before_stream()
            serialized.append((publisher, topic, serializer.serialize(times_ns, values(key))))
        publish_samples(serialized, published, before_sample)
