"""replay_node: publishes an MCAP log back onto its topics, for users without rosbag2.

Every channel of the log gets a publisher of its recorded type and QoS (from ``offered_qos_profiles``); the
messages go out as recorded (the serialised bytes, so a replayed stream is message-for-message the original),
in simulation time: ordered and paced by their header stamps divided by ``rate`` (0: as fast as possible), not
by the log times, which are the recorder's receive times (wall clock: a crossing is published faster than real
time, and each producer publishes its streams in batches). A message without a stamp (a status) goes out after
the stamped message before it in the log; a log without stamped topics is paced by its log times. The selected
messages are held in memory to order them. A recorded ``/clock`` is replayed like any other topic. SIGINT or
SIGTERM stops the replay within 50 ms, even during a long wait between paced messages: the node flushes, logs
how many messages it replayed and exits 128 + signal.
"""

from __future__ import annotations

if __name__ == "__main__":  # before the heavy imports: a signal during start-up is recorded, not a traceback
    from vbi.ros.ros_env import catch_stop_signals

    catch_stop_signals()

import sys
import time
from pathlib import Path

from vbi.ros.common import VbiNode, declare, message_class, ros_qos, run_node
from vbi.ros.mcap_log import channels, read_messages, stamp_ns, stamped_topics
from vbi_common.conventions import QosProfile
from vbi_common.errors import InputError
from vbi_common.input_files import read_yaml

_DEFAULT_QOS = QosProfile(history="keep_all", depth=0, reliability="reliable", durability="volatile")
_CHECK_S = 0.05
_STOP_FLUSH_S = 2.0


def recorded_qos(metadata: dict) -> QosProfile:
    """The first offered QoS profile of a channel (rosbag2's YAML), or reliable keep-all."""
    try:
        profiles = read_yaml(metadata.get("offered_qos_profiles", "")) or []
        first = profiles[0]
        fields = {key: first[key] for key in ("history", "depth", "reliability", "durability", "liveliness")}
        return QosProfile(**{key: str(value).lower() if key != "depth" else int(value)
                             for key, value in fields.items()})
    except Exception:  # noqa: BLE001 - any unreadable or foreign QoS description falls back to the default
        return _DEFAULT_QOS


def replay_schedule(path: str | Path, topics: list[str]) -> list[tuple[int, str, bytes]]:
    """(time ns, topic, CDR bytes) of every message of ``topics`` in the order of replay: by header stamp
    (simulation time; equal stamps in log order), a message without a stamp at the stamp of the stamped message
    before it in the log (the first stamp if none is); by log time if no topic is stamped."""
    stamped = stamped_topics(path) & set(topics)
    entries, last = [], None
    for topic, _, log_time, data in read_messages(path, topics):
        if not stamped:
            entries.append((log_time, topic, data))
            continue
        if topic in stamped:
            last = stamp_ns(data)
        entries.append((last, topic, data))
    first = next((time for time, _, _ in entries if time is not None), 0)
    entries = [(first if time is None else time, topic, data) for time, topic, data in entries]
    entries.sort(key=lambda entry: entry[0])  # stable: equal times keep their log order
    return entries


class ReplayNode(VbiNode):
    label = "replay_node"

    def __init__(self):
        super().__init__("replay_node")
        self.input = declare(self, "input", "bags/paper_three_span_20ms.mcap", "MCAP log to publish")
        self.rate = declare(self, "rate", 1.0, "playback speed (1: as recorded; 0: as fast as possible)", 0.0, 1000.0)
        topics = declare(self, "topics", [""], "topics to publish (empty: all)")
        self.wait_for_subscribers = declare(self, "wait_for_subscribers", 0,
                                            "start when every topic has this many subscribers", 0, 100)
        self.startup_timeout_s = declare(self, "startup_timeout_s", 30.0, "longest wait for subscribers", 0.1, 3600.0)
        path = Path(self.input)
        if not path.is_file():
            raise InputError(f"parameter input: {self.input!r} is not a file")
        try:
            recorded = channels(path)
        except Exception as error:  # noqa: BLE001 - any unreadable file is a bad input
            raise InputError(f"parameter input: {self.input!r} is not a readable MCAP log ({error})") from None
        wanted = [t for t in topics if t] or sorted(recorded)
        missing = [t for t in wanted if t not in recorded]
        if missing:
            raise InputError(f"parameter topics: not in the log: {', '.join(missing)}")
        self.publishers_by_topic = {}
        for topic in wanted:
            type_name, metadata = recorded[topic]
            self.publishers_by_topic[topic] = self.create_publisher(
                message_class(type_name), topic, ros_qos(recorded_qos(metadata))
            )
        self.path = path
        self.published = 0

    def _wait_until(self, moment: float) -> None:
        """Sleep until time.monotonic() reaches moment, in slices that check for a stop request."""
        while (remaining := moment - time.monotonic()) > 0:
            self.check_stop()
            time.sleep(min(remaining, _CHECK_S))

    def _finish(self, timeout_s: float, how: str) -> None:
        """Wait up to timeout_s for subscribers to acknowledge, then log the count."""
        if not self.flush_publishers(timeout_s):
            self.get_logger().warning("some subscribers did not acknowledge every replayed message")
        self.get_logger().info(f"replayed {self.published} messages from {self.path}{how}")

    def run(self) -> int:
        if self.wait_for_subscribers:
            self.spin_until(
                lambda: all(p.get_subscription_count() >= self.wait_for_subscribers
                            for p in self.publishers_by_topic.values()),
                self.startup_timeout_s, f"{self.wait_for_subscribers} subscriber(s) on every replayed topic",
            )
        topics = len(self.publishers_by_topic)
        self.get_logger().info(f"replaying {topics} topics from {self.path} at rate {self.rate:g}")
        schedule = replay_schedule(self.path, list(self.publishers_by_topic))
        start, first = time.monotonic(), schedule[0][0] if schedule else 0
        for moment, topic, data in schedule:
            self.check_stop()
            if self.rate > 0:
                self._wait_until(start + (moment - first) / 1e9 / self.rate)
            self.publishers_by_topic[topic].publish(data)
            self.published += 1
        self._finish(self.startup_timeout_s, "")
        return 0

    def interrupted(self, number: int) -> int:
        self._finish(_STOP_FLUSH_S, f" (stopped by signal {number})")
        return super().interrupted(number)


def main(args=None) -> int:
    return run_node(lambda: ReplayNode(), args, label="replay_node")


if __name__ == "__main__":
    sys.exit(main())
