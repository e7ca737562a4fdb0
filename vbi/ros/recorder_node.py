"""recorder_node: records the configured topics, as serialised CDR, into an MCAP log in the ROS 2 profile.

By default it records every committed stream of the suite (/clock, every sensor point's three topics, each
vehicle's streams) and no lockstep traffic. It listens to the lockstep status topic: when the bridge and every
vehicle node of the scenario report ``finished`` and every topic has delivered the count they published, it
closes the log and exits 0. On SIGINT/SIGTERM or any failure it still closes the log, so the file is always valid. It
announces the topics it records on the status topic (transient local), so that producers started by hand wait
for its subscriptions before they publish.
"""

from __future__ import annotations

if __name__ == "__main__":  # before the heavy imports: a signal during start-up is recorded, not a traceback
    from vbi.ros.ros_env import catch_stop_signals

    catch_stop_signals()

import os
import sys
import time
from pathlib import Path

from std_msgs.msg import String

from vbi.ground_truth import GROUND_TRUTH, RUN, SCENARIO, SOFTWARE, json_record, scenario_record, software_record
from vbi.ros.common import (
    NodeFailure,
    VbiNode,
    message_class,
    resolve_config_path,
    ros_qos,
    run_node,
    scenario_vehicle_streams,
    stop_requested,
    write_summary,
)
from vbi.ros.lockstep import decode_status, status_message
from vbi.ros.mcap_log import McapLog
from vbi.ros.parameters import declare_from_table
from vbi_common.conventions import TopicSpec, load_conventions
from vbi_common.errors import InputError
from vbi_common.files import OutputLock, check_output_file, incomplete_path, recording_path
from vbi_common.node_parameters import check_suite_points
from vbi_common.scenario import load_scenario

#: Longest wait at exit for the producers to acknowledge the recorder's last status (they are waiting for it).
_ACK_FLUSH_S = 2.0


class RecorderNode(VbiNode):
    label = "recorder_node"

    def __init__(self):
        super().__init__("recorder_node")
        self.output = declare_from_table(self, "recorder_node", "output")
        scenario_path = declare_from_table(self, "recorder_node", "scenario")
        topics = declare_from_table(self, "recorder_node", "topics")
        chunk_size = declare_from_table(self, "recorder_node", "chunk_size_bytes")
        self.finish_timeout_s = declare_from_table(self, "recorder_node", "finish_timeout_s")
        self.idle_timeout_s = declare_from_table(self, "recorder_node", "idle_timeout_s")
        self.summary_path = declare_from_table(self, "recorder_node", "summary_path")
        overwrite = declare_from_table(self, "recorder_node", "overwrite")
        output = Path(self.output)
        check_output_file(output, ".mcap", "parameter output")
        conventions = load_conventions()
        scenario = load_scenario(resolve_config_path(scenario_path))
        check_suite_points(len(scenario.sensor_points), scenario_path)
        streams = scenario_vehicle_streams(scenario)
        self.producers = {"bridge", *(f"vehicle/{name}" for name in streams)}
        default_topics = conventions.recorded_topics([p.id for p in scenario.sensor_points], streams)
        known = {spec.topic: spec for spec in default_topics}
        known[conventions.lockstep.status.topic] = conventions.lockstep.status
        for name in streams:
            for kind in ("deflection", "loads"):
                spec = conventions.lockstep_topic(kind, name)
                known[spec.topic] = spec
        wanted = [topic for topic in topics if topic]
        unknown = [topic for topic in wanted if topic not in known]
        if unknown:
            raise InputError(f"parameter topics: not topics of the suite: {', '.join(unknown)}")
        self.specs: list[TopicSpec] = [known[t] for t in wanted] if wanted else default_topics
        self.output_path = output
        self.output_lock = OutputLock(output, "parameter output")
        if output.exists() and not overwrite:
            self.output_lock.release()
            raise InputError(f"parameter output: {output} already holds a log; choose another path, or set "
                             "overwrite:=true to replace it with this run's log once the run finishes")
        self.log = McapLog(recording_path(output), chunk_size_bytes=chunk_size)
        self.log.add_metadata(SCENARIO, scenario_record(scenario))
        self.log.add_metadata(SOFTWARE, software_record())
        self.recorded_metadata: set[str] = set()
        for spec in self.specs:
            qos = conventions.qos(spec)
            self.log.add_channel(spec.topic, spec.type, qos)
            self.create_subscription(message_class(spec.type), spec.topic, self._writer(spec.topic), ros_qos(qos),
                                     raw=True)
        status = conventions.lockstep.status
        self.create_subscription(String, status.topic, self.on_status, ros_qos(conventions.qos(status)))
        # transient local: producers started later see it too, and wait for these subscriptions
        self.status_pub = self.create_publisher(String, status.topic, ros_qos(conventions.qos(status)))
        self.finished: dict[str, dict] = {}
        self._announce()
        self.last_activity = time.monotonic()
        self.state = "recording"
        self.final_path: Path | None = None
        self.get_logger().info(f"recording {len(self.specs)} topics to {self.log.path}; renamed to {output} when "
                               f"complete, to {incomplete_path(output)} if the run does not finish")

    def _writer(self, topic: str):
        def write(data: bytes) -> None:
            self.log.write(topic, data, time.time_ns())
            self.last_activity = time.monotonic()
        return write

    def on_status(self, message: String) -> None:
        status = decode_status(message)
        if status is None:
            return
        self.last_activity = time.monotonic()
        self._record_metadata(status)
        if status["state"] in ("finished", "failed", "interrupted"):
            producer = status["node"] if status["node"] != "vehicle" else f"vehicle/{status.get('vehicle')}"
            known = producer in self.finished
            self.finished[producer] = status
            if not known:
                self._announce()

    def _announce(self) -> None:
        """The recorder's status: the topics it records and, in ``ended``, the producers whose end status it has
        (``bridge``, ``vehicle/NAME``), so that a producer stays alive until its end status is recorded."""
        self.status_pub.publish(status_message(node="recorder", state="recording", ended=sorted(self.finished),
                                               topics=[spec.topic for spec in self.specs]))

    def _record_metadata(self, status: dict) -> None:
        """The run's parameters (the vehicle's hello) and the bridge state's modal ground truth (the bridge's
        acceptance), each written once as an MCAP Metadata record."""
        if status["node"] == "bridge" and status["state"] == "accepted" and RUN not in self.recorded_metadata:
            keys = ("run_id", "vehicles", "traffic", "speed_m_s", "road", "window_steps", "time_step_s",
                    "start_time_s", "step_count", "tyre_names", "gravity_m_s2", "bridge_acceleration_includes_gravity")
            record = {key: status.get(key) for key in keys}
            road = status.get("road")
            if isinstance(road, dict) and isinstance(road.get("road"), dict):
                # the road section as run (surface, seed, class, ...), as in every log; where its samples went apart
                record["road"] = road["road"]
                record["road_samples"] = {key: value for key, value in road.items() if key != "road"}
            self.log.add_metadata(RUN, json_record(record))
            self.recorded_metadata.add(RUN)
        if status["node"] == "bridge" and "ground_truth" in status and GROUND_TRUTH not in self.recorded_metadata:
            self.log.add_metadata(GROUND_TRUTH, json_record(status["ground_truth"]))
            self.recorded_metadata.add(GROUND_TRUTH)

    def _counts_reached(self) -> bool:
        expected: dict[str, int] = {}
        for status in self.finished.values():
            expected.update(status.get("published", {}))
        counts = self.log.message_counts
        return all(counts.get(topic, 0) >= count for topic, count in expected.items() if topic in counts)

    def run(self) -> int:
        """Record until every producer finished and everything they published arrived; on a producer's failure,
        interruption or a signal to this node, drain what is still in flight, then close."""
        return self.spin_loop(self._step, stop_on_signal=False)

    def _step(self, now: float):
        """One turn of the main loop: the exit code once the log can close, else None (:meth:`VbiNode.spin_loop`)."""
        both = self.producers <= set(self.finished)
        clean = both and all(s["state"] == "finished" for s in self.finished.values())
        if clean and self._counts_reached():
            self.state = "finished"
            return 0
        failing = any(s["state"] != "finished" for s in self.finished.values()) or stop_requested()
        if both or failing or self.finished:
            quiet = now - self.last_activity
            if clean or not failing:
                # all finished (or one finished and another's final status never came): wait for the counts
                if quiet > self.finish_timeout_s:
                    return self._final_code(clean)
            elif (self._counts_reached() and (both or quiet > 1.0)) or quiet > 2.0:
                return self._final_code(clean)
        elif self.idle_timeout_s and now - self.last_activity > self.idle_timeout_s:
            raise NodeFailure(f"no message for idle_timeout_s = {self.idle_timeout_s:g} s")
        return None

    def _final_code(self, clean: bool) -> int:
        if stop_requested():
            self.state = "interrupted"
            return 128 + stop_requested()
        if clean:
            raise NodeFailure("the nodes finished but some published messages never arrived")
        reported = ", ".join(f"{node} {s['state']}" for node, s in sorted(self.finished.items()))
        self.state = "closed"
        print(f"recorder_node: the run did not finish ({reported or 'a producer vanished'}); the log holds "
              "every committed sample that arrived", file=sys.stderr)
        return 1

    def failed(self, reason: str) -> int:
        self.state = "failed"
        return 1

    def close(self) -> None:
        """Close the log and give it its name: the output path if the run finished and every message arrived,
        else the incomplete path (an existing output is never replaced by an incomplete log)."""
        self.log.close()
        complete = self.state == "finished"
        self.final_path = self.output_path if complete else incomplete_path(self.output_path)
        os.replace(self.log.path, self.final_path)
        self.output_lock.release()
        total = sum(self.log.message_counts.values())
        what = "complete log" if complete else "incomplete log (the run did not finish)"
        self.get_logger().info(f"recorded {total} messages on {len(self.log.message_counts)} topics; closed the {what} "
                               f"{self.final_path}")
        write_summary(self.summary_path, {"node": "recorder", "state": self.state, "output": str(self.final_path),
                                          "complete": complete, "messages": total,
                                          "per_topic": self.log.message_counts})
        self.flush_publishers(_ACK_FLUSH_S)  # the last "ended" reaches the producers that wait for it


def main(args=None) -> int:
    return run_node(lambda: RecorderNode(), args, label="recorder_node")


if __name__ == "__main__":
    sys.exit(main())
