"""Serialise many messages of one fixed layout at once, for the sensor and vehicle streams.

A stream's messages differ only in a few numbers (the stamp, one or a few float64 fields); their frame id, array
lengths and every other field are fixed. rclpy itself serialises a template message (so the CDR layout, alignment
and encapsulation are rclpy's own, not re-implemented here); the byte offset of each varying field is found by
serialising the template again with that field changed, and the alignment padding (bytes rclpy's deserializer
ignores, which the serializer leaves uninitialised) is set to zero so that equal samples give equal bytes. A
window's samples are then written into copies of the template with numpy, and each message is published as its
serialised bytes (``publish_raw`` on the publisher's handle, :func:`publish_samples`): a fraction of the cost of
building and converting a Python message per sample.
"""

from __future__ import annotations

import contextlib
import copy
import os
import sys
import time
from dataclasses import dataclass
from functools import reduce

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message

_FLOAT_PROBE = 1.2345678901234567e-300
_INT_PROBE = 0x5A3C_71E9


def _set_field(message, path: str, value) -> None:
    *parents, name = path.split(".")
    target = reduce(getattr, parents, message)
    if "[" in name:
        name, index = name[:-1].split("[")
        getattr(target, name)[int(index)] = value
    else:
        setattr(target, name, value)


def _offset(template, path: str, probe, size: int, padding: np.ndarray) -> int:
    """Byte offset of a field in the template's serialisation: the one place where the probe value appears,
    every other byte (but the uninitialised padding) unchanged."""
    base = np.frombuffer(serialize_message(template), dtype=np.uint8)
    probed = copy.deepcopy(template)
    try:
        _set_field(probed, path, probe)
    except (AttributeError, IndexError) as error:
        raise ValueError(f"the template has no field {path}: {error}") from None
    changed = serialize_message(probed)
    if len(changed) != base.size:
        raise ValueError(f"field {path} changes the message size: not a fixed-layout field")
    pattern = np.array([probe], dtype="<f8" if isinstance(probe, float) else "<u4").tobytes()
    offset = changed.find(pattern)
    differs = (base != np.frombuffer(changed, dtype=np.uint8)) & ~padding
    differs[offset : offset + size] = False
    if offset < 0 or changed.find(pattern, offset + 1) >= 0 or differs.any():
        raise ValueError(f"cannot locate field {path} in the serialised template")
    return offset


@contextlib.contextmanager
def _quiet_native_stderr():
    """Silence what the native deserializer prints about the deliberately corrupted probes."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as sink:
            os.dup2(sink.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def padding_mask(template) -> np.ndarray:
    """True at the bytes of the template's serialisation that its deserialisation ignores (alignment padding,
    string terminators): each byte is flipped in turn and the message read back."""
    data = bytearray(serialize_message(template))
    mask = np.zeros(len(data), dtype=bool)
    with _quiet_native_stderr():
        for index in range(4, len(data)):  # after the 4-byte encapsulation header
            original = data[index]
            data[index] = original ^ 0xFF
            try:
                mask[index] = deserialize_message(bytes(data), type(template)) == template
            except Exception:  # noqa: BLE001 - a corrupted length or string: certainly not padding
                mask[index] = False
            data[index] = original
    return mask


@dataclass(frozen=True)
class BatchSerializer:
    """Serialises messages like ``template`` with a header stamp and the named float64 fields varying."""

    template: bytes
    stamp_offsets: tuple[int, int]
    field_offsets: tuple[int, ...]

    @classmethod
    def for_template(cls, template, float_fields: list[str], stamp: str = "header.stamp") -> BatchSerializer:
        """``stamp`` names the template's builtin_interfaces/Time; ``float_fields`` are dotted paths such as
        'vector.z' or 'position[2]' (array entries of a template whose arrays already have their final length)."""
        padding = padding_mask(template)
        seconds = _offset(template, f"{stamp}.sec", _INT_PROBE, 4, padding)
        nanoseconds = _offset(template, f"{stamp}.nanosec", _INT_PROBE, 4, padding)
        fields = tuple(_offset(template, path, _FLOAT_PROBE, 8, padding) for path in float_fields)
        data = np.frombuffer(serialize_message(template), dtype=np.uint8).copy()
        data[padding] = 0
        return cls(data.tobytes(), (seconds, nanoseconds), fields)

    def serialize(self, time_ns: np.ndarray, values: np.ndarray) -> list[bytes]:
        """One serialised message per sample: stamps (samples,) in ns, values (samples, fields)."""
        time_ns = np.asarray(time_ns, dtype=np.int64)
        values = np.asarray(values, dtype="<f8").reshape(time_ns.size, len(self.field_offsets))
        size = len(self.template)
        records = np.tile(np.frombuffer(self.template, dtype=np.uint8), (time_ns.size, 1))
        seconds, nanoseconds = np.divmod(time_ns, 1_000_000_000)
        for offset, column in zip(self.stamp_offsets, (seconds, nanoseconds)):
            records[:, offset : offset + 4] = column.astype("<u4").view(np.uint8).reshape(-1, 4)
        for offset, column in zip(self.field_offsets, values.T):
            records[:, offset : offset + 8] = np.ascontiguousarray(column).view(np.uint8).reshape(-1, 8)
        flat = records.tobytes()
        return [flat[start : start + size] for start in range(0, len(flat), size)]


#: Committed steps gathered before a node publishes its streams, and the longest (wall clock) a committed sample
#: waits when the steps come slowly.
PUBLISH_BATCH_STEPS = 50
PUBLISH_BATCH_AGE_S = 0.1
#: Most solver steps of committed samples published at once while the lockstep runs: a big window's samples go
#: out in slices between lockstep messages instead of holding the next answer behind them.
PUBLISH_SLICE_STEPS = 250


class CommittedBatch:
    """Committed windows waiting to be published: due once they hold PUBLISH_BATCH_STEPS steps or the oldest has
    waited PUBLISH_BATCH_AGE_S, so that short windows do not each pay the per-call cost of publishing."""

    def __init__(self):
        self.items: list = []
        self.steps = 0
        self.since = 0.0

    def add(self, item, steps: int) -> None:
        if not self.items:
            self.since = time.monotonic()
        self.items.append(item)
        self.steps += steps

    def due(self) -> bool:
        return bool(self.items) and (
            self.steps >= PUBLISH_BATCH_STEPS or time.monotonic() - self.since > PUBLISH_BATCH_AGE_S
        )

    def take(self) -> list:
        items, self.items, self.steps = self.items, [], 0
        return items


def publish_samples(streams: list[tuple], published: dict[str, int], before_sample=None) -> None:
    """Publish serialised streams (publisher, topic, messages) sample by sample across the streams, count them per
    topic in ``published``; ``before_sample(index)`` runs before each sample (pacing).

    The bytes go straight to each publisher's handle (``publish_raw``, what ``Publisher.publish`` calls for bytes
    after its type checks and destruction guard), about half the cost per message (bench/README.md), for
    thousands of messages per committed batch, from the node's one thread."""
    raw = [(publisher.handle.publish_raw, messages) for publisher, _, messages in streams]
    for sample in range(len(streams[0][2]) if streams else 0):
        if before_sample is not None:
            before_sample(sample)
        for publish, messages in raw:
            publish(messages[sample])
    for _, topic, messages in streams:
        published[topic] = published.get(topic, 0) + len(messages)
