"""vehicle_node: one vehicle of the scenario's traffic as a ROS 2 node, the vehicle half of Figure 4.

It owns its vehicle and the road surface (``vehicle_sim``; every vehicle node builds the same surface over all
wheel lines) and answers the bridge node with the protocol's :class:`vbi.vehicle_client.VehicleClient`: each
deflection under its tyres with its tyre loads, until the bridge commits (docs/protocol.md). It publishes the
committed samples of its own streams under ``/vehicle/NAME/``, in batches: body and axle accelerations (Imu,
vehicles with those DOFs), its DOFs (JointState: q, q', q'') and tyre loads (JointState), decimated to
``sensors.sample_rate_hz``.
"""

from __future__ import annotations

if __name__ == "__main__":  # before the heavy imports: a signal during start-up is recorded, not a traceback
    from vbi.ros.ros_env import catch_stop_signals

    catch_stop_signals()

import sys
import time
import uuid

import numpy as np
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from vbi.measurement import NonFiniteMeasurement, VehicleSamples
from vbi.ros.batch_serializer import PUBLISH_SLICE_STEPS
from vbi.ros.common import (
    NodeFailure,
    PublishQueue,
    VbiNode,
    awaited_subscribers,
    resolve_config_path,
    ros_qos,
    run_node,
    subscribers_ready,
    write_summary,
)
from vbi.ros.lockstep import MessageClock, decode_message, decode_status, encode_message, hello_status, status_message
from vbi.ros.parameters import declare_from_table
from vbi.ros.streams import SampleStreams
from vbi.traffic_model import build_traffic_model, first_contact_loss
from vbi.vehicle_client import VehicleClient, VehicleCommit
from vbi_common.conventions import IMU_STREAM_DOFS, load_conventions, vehicle_streams
from vbi_common.crossing import plan_traffic
from vbi_common.errors import InputError
from vbi_common.scenario import load_scenario, with_overrides
from vehicle_sim.crossing import traffic_surface

#: How often the hello is repeated until the bridge lists this vehicle as joined (s).
HELLO_INTERVAL_S = 0.5


def stream_template(stream: str, vehicle: str, dof_names, tyre_names: list[str]) -> tuple:
    """A stream's message template and its varying fields: an Imu per body or axle (vertical acceleration, roll
    and pitch rates; no orientation estimate), a JointState of the DOFs or of the tyres (q, q', q'' or u, u', N)."""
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


class VehicleNode(VbiNode):
    label = "vehicle_node"

    def __init__(self):
        super().__init__("vehicle_node")
        settings = self._declare_parameters()
        if "/" in self.expected_run_id:
            raise InputError(f"parameter run_id must not contain '/', got {self.expected_run_id!r}")
        scenario = load_scenario(resolve_config_path(settings["scenario"]))
        self.scenario_hash = scenario.content_hash()
        road_changes = {} if settings["road"] == "scenario" else {"surface": settings["road"]}
        if settings["seed"] >= 0:
            road_changes["seed"] = settings["seed"]
        self.scenario = with_overrides(scenario, road=road_changes)
        self._build_vehicle(settings)
        self.clock = MessageClock(self.plan.start_time_s, self.plan.time_step_s)
        self._create_topics()
        self.client: VehicleClient | None = None
        self.queue = PublishQueue(self._commit_rows, self._publish_rows,
                                  PUBLISH_SLICE_STEPS // self.scenario.sensor_decimation + 1)
        self.bridge_state: dict | None = None
        self.recorder_topics: set[str] | None = None  # what a running recorder announced it records
        self.bridge_saw_recorder: bool | None = None  # the bridge's word on a recorder, in its accepted status
        self.streams_ready = False  # the streams have the subscribers they wait for: committed samples may go out
        self.published: dict[str, int] = {}
        self.stream_publish_s = 0.0
        self.contact_loss: dict | None = None
        self.last_message = time.monotonic()
        self.instance = uuid.uuid4().hex  # names this node's hellos: a rejection echoes it
        self.state = "hello"

    def _declare_parameters(self) -> dict:
        """The node's parameters (docs/nodes.md), in the order of the table: the node's settings as attributes,
        those that choose the vehicle and its road returned."""
        settings = {name: declare_from_table(self, "vehicle_node", name)
                    for name in ("scenario", "vehicle", "speed_m_s", "road", "seed")}
        self.expected_run_id = declare_from_table(self, "vehicle_node", "run_id")
        self.step_timeout_s = declare_from_table(self, "vehicle_node", "step_timeout_s")
        self.hold_low_latency(declare_from_table(self, "vehicle_node", "low_latency"))
        self.pin_cpu(declare_from_table(self, "vehicle_node", "cpu"))
        self.startup_timeout_s = declare_from_table(self, "vehicle_node", "startup_timeout_s")
        for name in ("integration_method", "vehicle_damping_scale"):
            settings[name] = declare_from_table(self, "vehicle_node", name)
        self.real_time_factor = declare_from_table(self, "vehicle_node", "real_time_factor")
        self.summary_path = declare_from_table(self, "vehicle_node", "summary_path")
        self.wait_for_subscribers = declare_from_table(self, "vehicle_node", "wait_for_subscribers")
        return settings

    def _build_vehicle(self, settings: dict) -> None:
        """This node's vehicle of the traffic, the traffic's plan and its vehicle half on the run's road."""
        name, speed = settings["vehicle"], settings["speed_m_s"]
        traffic = self.scenario.vehicles(speed)
        names = [entry.name for entry in traffic]
        if not name and len(names) > 1:
            raise InputError(f"parameter vehicle: the scenario's traffic has {len(names)} vehicles, name one of "
                             f"{', '.join(names)}")
        self.name = name or names[0]
        if self.name not in names:
            raise InputError(f"parameter vehicle: must be one of {', '.join(names)}, got {self.name!r}")
        self.index = names.index(self.name)
        model = build_traffic_model(self.scenario, settings["vehicle_damping_scale"], settings["integration_method"])
        self.vehicle = model.vehicles[self.index]
        motions = model.motions(speed)
        self.motion = motions[self.index]
        self.plan = plan_traffic(self.scenario, motions)
        surface = traffic_surface(self.scenario.road, self.plan, self.scenario.road.seed)
        self.half = model.vehicle_half(self.index, self.plan, surface)
        self.tyre_x = self.motion.tyre_x_m(self.plan.times_s)
        self.tyre_names = [tyre.name for tyre in self.vehicle.tyres]

    def _create_topics(self) -> None:
        """The status topic, this vehicle's loads and deflection topics, its streams (:func:`vehicle_streams`)."""
        conventions = load_conventions()
        lockstep = conventions.lockstep
        qos = lambda spec: ros_qos(conventions.qos(spec))  # noqa: E731
        self.status_pub = self.create_publisher(String, lockstep.status.topic, qos(lockstep.status))
        spec = conventions.lockstep_topic("loads", self.name)
        self.loads_pub = self.create_publisher(JointState, spec.topic, qos(spec))
        spec = conventions.lockstep_topic("deflection", self.name)
        self.deflection_sub = self.create_subscription(JointState, spec.topic, self.on_deflection, qos(spec), raw=True)
        self.create_subscription(String, lockstep.status.topic, self.on_status, qos(lockstep.status))
        self.streams = SampleStreams(self)
        for stream in vehicle_streams(self.vehicle.dof_names):
            spec = conventions.vehicle_stream(self.name, stream)
            self.streams.add(stream, *stream_template(stream, self.name, self.vehicle.dof_names, self.tyre_names),
                             spec.topic, qos(spec))

    # --- wiring ----------------------------------------------------------------------------------------
    def on_status(self, message: String) -> None:
        status = decode_status(message)
        if status is None:
            return
        if status.get("node") == "recorder" and status.get("state") == "recording":
            self.recorder_topics = set(status.get("topics", []))
            self.recorder_ended = set(status.get("ended", []))
        if status.get("node") != "bridge" or status.get("scenario_hash") not in (None, self.scenario_hash):
            if status.get("node") == "bridge" and self.client is None:
                raise NodeFailure("the bridge node loaded a different scenario (hash mismatch)")
            return
        if self.expected_run_id and status.get("run_id") != self.expected_run_id:
            return
        if self.client is not None and status.get("run_id") != self.client.run_id:
            return
        if status.get("state") == "rejected":  # a hello refused: this node's cannot change, another's is not ours
            if status.get("vehicle") == self.name and status.get("instance") == self.instance:
                raise NodeFailure(f"the bridge node rejected this vehicle: {status.get('reason', 'no reason given')}")
            return
        self.bridge_state = status
        self.bridge_saw_recorder = status.get("recorder", self.bridge_saw_recorder)
        self.last_message = time.monotonic()
        if status.get("state") in ("failed", "interrupted"):
            raise NodeFailure(f"the bridge node {status['state']}: {status.get('reason', 'no reason given')}")
        if self.client is None and status.get("run_id"):
            self._join(str(status["run_id"]))

    def _join(self, run_id: str) -> None:
        self.client = VehicleClient(run_id, self.name, self.scenario_hash, self.half, self.tyre_names, self.tyre_x,
                                    np.full(len(self.tyre_names), self.motion.tyre_speed_m_s), keep_history=False,
                                    on_commit=lambda commit: self.queue.add(commit, commit.samples.size))
        self.get_logger().info(f"joining run {run_id} as vehicle {self.name!r}")

    def _hello(self) -> None:
        self.status_pub.publish(hello_status(self.client.hello(), speed_m_s=self.motion.speed_m_s,
                                             road=self.scenario.road.model_dump(mode="json"), instance=self.instance))

    def bridge_progress(self):
        """What the bridge node last reported: its state and how much it has published (see its heartbeat)."""
        status = self.bridge_state or {}
        return status.get("state"), status.get("progress")

    def on_deflection(self, raw: bytes) -> None:
        if self.client is None:
            return self.drop("unexpected_window_or_iteration")
        message, reason = decode_message(raw, self.name, len(self.tyre_names), ("deflection", "commit", "finish"))
        if message is None:
            return self.drop(reason)
        self.last_message = time.monotonic()
        for answer in self.client.handle(message):
            self.loads_pub.publish(encode_message(answer, self.tyre_names, self.clock))
        self._publish_committed()

    def _publish_committed(self, force: bool = False) -> bool:
        """Publish committed samples (:class:`PublishQueue`) once the batch is due (or ``force``d), at most
        :data:`PUBLISH_SLICE_STEPS` solver steps per call unless ``force``d, so that the next deflection is answered
        between slices. Returns whether samples are still pending. Nothing goes out before the streams have their
        subscribers (run)."""
        return self.queue.publish(force=force) if self.streams_ready else False

    # --- main loop -------------------------------------------------------------------------------------
    def _joined(self) -> bool:
        status = self.bridge_state or {}
        return self.name in status.get("joined", []) or status.get("state") in ("accepted", "finished")

    def run(self) -> int:
        wall_start = time.monotonic()
        self._join_run()
        self.state = "running"
        started = time.monotonic()
        remaining = (self.plan.step_count * self.plan.time_step_s / self.real_time_factor
                     if self.real_time_factor else 0.0)
        try:
            self.spin_until(lambda: self.client.state == "finished", self.step_timeout_s + remaining,
                            "the bridge node's next deflection", progress=self._lockstep_progress,
                            idle=self._publish_committed)
        except NodeFailure as failure:
            raise NodeFailure(f"lost the bridge node: {failure}") from None
        self._publish_committed(force=True)
        solve_wall_s = time.monotonic() - started
        # the bridge still publishes (and flushes) its last samples: a recorder busy with them acknowledges this
        # node's streams late, so its own flush waits for the bridge's end
        self.spin_until(lambda: (self.bridge_state or {}).get("state") == "finished", self.step_timeout_s + remaining,
                        "the bridge node to finish", progress=self.bridge_progress)
        self._finish(wall_start, solve_wall_s)
        return 0

    def _join_run(self) -> None:
        """Wait for the bridge's status, hello until it accepts this vehicle, and wait for the stream subscribers
        (before the hello with wait_for_subscribers >= 0, after it with -1)."""
        self.spin_until(lambda: self.client is not None, self.startup_timeout_s, "the bridge node's status")
        if self.wait_for_subscribers >= 0:
            self._wait_for_stream_subscribers()
        last_hello = 0.0

        def joined() -> bool:
            nonlocal last_hello
            if not self._joined() and time.monotonic() - last_hello > HELLO_INTERVAL_S:
                last_hello = time.monotonic()
                self._hello()
            return self._joined()

        self.spin_until(joined, self.startup_timeout_s, "the bridge node to accept this vehicle",
                        progress=self.bridge_progress)
        if self.wait_for_subscribers < 0:
            # whether a recorder runs is the bridge's word (it looks for one for RECORDER_DISCOVERY_S from its own
            # start, while the vehicles join), in its accepted status; the answers go out meanwhile, the streams wait
            self.spin_until(lambda: self.bridge_saw_recorder is not None, self.startup_timeout_s,
                            "the bridge node to start the run", progress=self.bridge_progress)
            if self.bridge_saw_recorder:
                self.spin_until(lambda: self.recorder_topics is not None, self.startup_timeout_s,
                                "the recorder's status")
            self._wait_for_stream_subscribers()

    def _finish(self, wall_start: float, solve_wall_s: float) -> None:
        """The finished status, the flush, the summary."""
        self.state = "finished"
        self.status_pub.publish(status_message(node="vehicle", vehicle=self.name, state="finished",
                                               run_id=self.client.run_id, published=self.published,
                                               dropped=self.dropped_with(self.client)))
        if not self.flush_publishers(self.final_flush_s(), skip=(self.loads_pub,)):
            self.get_logger().warning("some subscribers did not acknowledge every sample before the timeout")
        self.wait_until_recorded(f"vehicle/{self.name}", self.step_timeout_s)
        summary = self.summary()
        write_summary(self.summary_path, {**summary, "solve_wall_s": solve_wall_s})
        self.get_logger().info(
            f"run {self.client.run_id} finished: vehicle {self.name!r}, {summary['windows']} window(s), published "
            f"{sum(self.published.values())} messages on {len(self.published)} topics, wall time "
            f"{time.monotonic() - wall_start:.1f} s (lockstep {solve_wall_s:.2f} s)")

    def _wait_for_stream_subscribers(self) -> None:
        awaited, waiting = awaited_subscribers(self.streams.topics(), self.wait_for_subscribers, self.recorder_topics)
        self.get_logger().info(waiting)
        self.spin_until(lambda: subscribers_ready(awaited),
                        self.startup_timeout_s, "the stream subscribers")
        self.streams_ready = True

    def _lockstep_progress(self):
        """Progress that restarts the wait: every lockstep message, and the bridge's heartbeats."""
        return self.last_message, self.bridge_progress()

    def summary(self) -> dict:
        client = self.client
        return {
            "node": "vehicle", "vehicle": self.name, "state": self.state, "run_id": client.run_id if client else None,
            "speed_m_s": self.motion.speed_m_s, "windows": client.windows_committed if client else None,
            "published": self.published, "dropped": self.dropped_with(client),
            "stream_publish_s": self.stream_publish_s,
            "contact_loss": self.contact_loss,
        }

    def _final_status(self, state: str, reason: str) -> None:
        self._publish_committed(force=True)
        self.state = state
        self.status_pub.publish(status_message(node="vehicle", vehicle=self.name, state=state,
                                               run_id=self.client.run_id if self.client else None, reason=reason,
                                               published=self.published, dropped=self.dropped_with(self.client)))

    def interrupted(self, number: int) -> int:
        self._final_status("interrupted", f"signal {number}")
        self.flush_publishers(self.flush_budget_s(2.0), skip=(self.loads_pub,))
        write_summary(self.summary_path, self.summary())
        return super().interrupted(number)

    def failed(self, reason: str) -> int:
        self._final_status("failed", reason)
        write_summary(self.summary_path, {**self.summary(), "reason": reason})
        self.flush_publishers(self.flush_budget_s(1.0), skip=(self.loads_pub,))
        return 1

    # --- streams ---------------------------------------------------------------------------------------
    def _note_contact_loss(self, commit: VehicleCommit) -> None:
        """Keep the first committed sample where a tyre load P = -N (positive upwards, eq 8) turns upward: the tyre
        has left the surface, which the linear model cannot represent."""
        lost = first_contact_loss(commit.tyre_loads_n)
        if self.contact_loss is None and lost is not None:
            row, tyre = lost
            self.contact_loss = {"tyre": self.tyre_names[tyre],
                                 "time_s": self.clock.stamp_ns(int(commit.samples[row])) / 1e9}

    def _commit_rows(self, commits: list[VehicleCommit]) -> list[dict]:
        """Committed windows' samples at the sensor rate: their stamps and the values of every stream
        (:class:`vbi.measurement.VehicleSamples`)."""
        for commit in commits:
            self._note_contact_loss(commit)
        try:
            taken = VehicleSamples.of_commits(commits, self.plan.own_step_count, self.scenario.sensor_decimation)
        except NonFiniteMeasurement as error:  # a NodeFailure as any lost lockstep (run: "lost the bridge node")
            raise NodeFailure(str(error)) from None
        return [{"times": self.clock.stamp_ns(taken.samples),
                 **taken.stream_values(self.streams.streams, self.vehicle.dof_names)}]

    def _publish_rows(self, rows: dict) -> None:
        if rows["times"].size == 0:
            return
        started = time.monotonic()
        self.streams.publish(rows["times"], rows.__getitem__, self.published)
        self.stream_publish_s += time.monotonic() - started


def main(args=None) -> int:
    return run_node(lambda: VehicleNode(), args, label="vehicle_node")


if __name__ == "__main__":
    sys.exit(main())
