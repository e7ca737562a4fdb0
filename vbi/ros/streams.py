"""A node's sample streams: one publisher per stream of committed samples (the bridge's sensors and /clock, a
vehicle's Imu and JointState streams), each with the :class:`BatchSerializer` of its fixed-layout message, published
sample by sample across the streams (:func:`publish_samples`)."""

from __future__ import annotations

from collections.abc import Callable, Hashable

import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSProfile

from vbi.ros.batch_serializer import BatchSerializer, publish_samples


class SampleStreams:
    """Streams by key: (publisher, topic, serializer) each, in the order they were added."""

    def __init__(self, node: Node):
        self.node = node
        self.streams: dict[Hashable, tuple] = {}

    def add(self, key: Hashable, template, fields: list[str], topic: str, qos: QoSProfile,
            stamp: str = "header.stamp") -> None:
        """A stream of messages like ``template`` with its stamp (``stamp``) and the float64 ``fields`` varying."""
        publisher = self.node.create_publisher(type(template), topic, qos)
        self.streams[key] = (publisher, topic, BatchSerializer.for_template(template, fields, stamp=stamp))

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
