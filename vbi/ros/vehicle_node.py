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
from functools import partial

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from vbi.measurement import NonFiniteMeasurement, VehicleSamples
from vbi.node_timing import Pacer, Ticker
from vbi.ros.batch_serializer import PUBLISH_SLICE_STEPS
from vbi.ros.common import NodeFailure, ProducerNode, resolve_config_path, run_node, topic_qos, write_summary
from vbi.ros.lockstep import MessageClock, decode_message, decode_status, encode_message, hello_status, status_message
from vbi.ros.parameters import declare_table
from vbi.ros.publishing import PublishQueue, awaited_subscribers, subscribers_ready
from vbi.ros.streams import SampleStreams
from vbi.traffic_model import build_traffic_model, first_contact_loss
from vbi.vehicle_client import VehicleClient, VehicleCommit
from vbi_common.conventions import load_conventions
from vbi_common.crossing import plan_traffic
from vbi_common.errors import InputError
from vbi_common.scenario import load_scenario, with_overrides
from vehicle_sim.crossing import traffic_surface

#: How often the hello is repeated until the bridge lists this vehicle as joined (s).
HELLO_INTERVAL_S = 0.5


class VehicleNode(ProducerNode):
    label = "vehicle_node"

    def __init__(self):
        super().__init__("vehicle_node")
        settings = self.take_parameters(declare_table(self, "vehicle_node"))
        if "/" in self.parameters.run_id:
            raise InputError(f"parameter run_id must not contain '/', got {self.parameters.run_id!r}")
        scenario = load_scenario(resolve_config_path(settings.scenario))
        self.scenario_hash = scenario.content_hash()
        road_changes = {} if settings.road == "scenario" else {"surface": settings.road}
        if settings.seed >= 0:
            road_changes["seed"] = settings.seed
        self.scenario = with_overrides(scenario, road=road_changes)
        self._build_vehicle(settings)
        self.clock = MessageClock(self.plan.start_time_s, self.plan.time_step_s)
        self._create_topics()
        self.client: VehicleClient | None = None
        self.queue = PublishQueue(self._commit_rows, self._publish_rows,
                                  PUBLISH_SLICE_STEPS // self.scenario.sensor_decimation + 1)
        self.bridge_state: dict | None = None
        self.bridge_saw_recorder: bool | None = None  # the bridge's word on a recorder, in its accepted status
        self.streams_ready = False  # until the stream subscribers are there (_wait_for_stream_subscribers)
        self.stream_publish_s = 0.0
        self.contact_loss: dict | None = None
        self.last_message = time.monotonic()
        self.instance = uuid.uuid4().hex  # names this node's hellos: a rejection echoes it
        self.state = "hello"

    def _build_vehicle(self, settings) -> None:
        """This node's vehicle of the traffic, the traffic's plan and its vehicle half on the run's road."""
        name, speed = settings.vehicle, settings.speed_m_s
        traffic = self.scenario.vehicles(speed)
        names = [entry.name for entry in traffic]
        if not name and len(names) > 1:
            raise InputError(f"parameter vehicle: the scenario's traffic has {len(names)} vehicles, name one of "
                             f"{', '.join(names)}")
        self.name = name or names[0]
        if self.name not in names:
            raise InputError(f"parameter vehicle: must be one of {', '.join(names)}, got {self.name!r}")
        self.index = names.index(self.name)
        model = build_traffic_model(self.scenario, settings.vehicle_damping_scale, settings.integration_method)
        self.vehicle = model.vehicles[self.index]
        motions = model.motions(speed)
        self.motion = motions[self.index]
        self.plan = plan_traffic(self.scenario, motions)
        surface = traffic_surface(self.scenario.road, self.plan, self.scenario.road.seed)
        self.half = model.vehicle_half(self.index, self.plan, surface)
        self.tyre_x = self.motion.tyre_x_m(self.plan.times_s)
        self.tyre_names = [tyre.name for tyre in self.vehicle.tyres]

    def _create_topics(self) -> None:
        """The status topic, this vehicle's loads and deflection topics, its streams."""
        conventions = load_conventions()
        lockstep = conventions.lockstep
        qos = partial(topic_qos, conventions)
        self.status_pub = self.create_publisher(String, lockstep.status.topic, qos(lockstep.status))
        spec = conventions.lockstep_topic("loads", self.name)
        self.loads_pub = self.create_publisher(JointState, spec.topic, qos(spec))
        self.flush_skip = (self.loads_pub,)  # the lockstep's answers are not waited for at the end
        spec = conventions.lockstep_topic("deflection", self.name)
        self.deflection_sub = self.create_subscription(JointState, spec.topic, self.on_deflection, qos(spec), raw=True)
        self.create_subscription(String, lockstep.status.topic, self.on_status, qos(lockstep.status))
        self.streams = SampleStreams.of_vehicle(self, conventions, self.name, self.vehicle.dof_names, self.tyre_names)

    # --- wiring ----------------------------------------------------------------------------------------
    def on_status(self, message: String) -> None:
        status = decode_status(message)
        if status is None:
            return
        self.note_recorder(status)
        if status.get("node") != "bridge" or status.get("scenario_hash") not in (None, self.scenario_hash):
            if status.get("node") == "bridge" and self.client is None:
                raise NodeFailure("the bridge node loaded a different scenario (hash mismatch)")
            return
        if self.parameters.run_id and status.get("run_id") != self.parameters.run_id:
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
        self.publish_committed()

    # --- main loop -------------------------------------------------------------------------------------
    def _joined(self) -> bool:
        status = self.bridge_state or {}
        return self.name in status.get("joined", []) or status.get("state") in ("accepted", "finished")

    def run(self) -> int:
        wall_start = time.monotonic()
        self._join_run()
        self.state = "running"
        started = time.monotonic()
        timeout_s = self.parameters.step_timeout_s + \
            Pacer(self.parameters.real_time_factor).wall_duration_s(self.plan.step_count * self.plan.time_step_s)
        try:
            self.spin_until(lambda: self.client.state == "finished", timeout_s,
                            "the bridge node's next deflection", progress=self._lockstep_progress,
                            idle=self.publish_committed)
        except NodeFailure as failure:
            raise NodeFailure(f"lost the bridge node: {failure}") from None
        self.publish_committed(force=True)
        solve_wall_s = time.monotonic() - started
        # the bridge still publishes (and flushes) its last samples: a recorder busy with them acknowledges this
        # node's streams late, so its own flush waits for the bridge's end
        self.spin_until(lambda: (self.bridge_state or {}).get("state") == "finished", timeout_s,
                        "the bridge node to finish", progress=self.bridge_progress)
        self._finish(wall_start, solve_wall_s)
        return 0

    def _join_run(self) -> None:
        """Wait for the bridge's status, hello until it accepts this vehicle, and wait for the stream subscribers
        (before the hello with wait_for_subscribers >= 0, after it with -1)."""
        self.spin_until(lambda: self.client is not None, self.parameters.startup_timeout_s, "the bridge node's status")
        if self.parameters.wait_for_subscribers >= 0:
            self._wait_for_stream_subscribers()
        hello = Ticker(HELLO_INTERVAL_S)

        def joined() -> bool:
            if not self._joined() and hello.due(time.monotonic()):
                self._hello()
            return self._joined()

        self.spin_until(joined, self.parameters.startup_timeout_s, "the bridge node to accept this vehicle",
                        progress=self.bridge_progress)
        if self.parameters.wait_for_subscribers < 0:
            # whether a recorder runs is the bridge's word (it looks for one for RECORDER_DISCOVERY_S from its own
            # start, while the vehicles join), in its accepted status; the answers go out meanwhile, the streams wait
            self.spin_until(lambda: self.bridge_saw_recorder is not None, self.parameters.startup_timeout_s,
                            "the bridge node to start the run", progress=self.bridge_progress)
            if self.bridge_saw_recorder:
                self.spin_until(lambda: self.recorder_topics is not None, self.parameters.startup_timeout_s,
                                "the recorder's status")
            self._wait_for_stream_subscribers()

    def _finish(self, wall_start: float, solve_wall_s: float) -> None:
        """The finished status, the flush, the summary."""
        self.state = "finished"
        self.status_pub.publish(status_message(node="vehicle", vehicle=self.name, state="finished",
                                               run_id=self.client.run_id, published=self.published,
                                               dropped=self.dropped_with(self.client)))
        if not self.flush_publishers(self.final_flush_s(self.parameters.step_timeout_s), skip=self.flush_skip):
            self.get_logger().warning("some subscribers did not acknowledge every sample before the timeout")
        self.wait_until_recorded(f"vehicle/{self.name}", self.parameters.step_timeout_s)
        summary = self.summary()
        write_summary(self.summary_path, {**summary, "solve_wall_s": solve_wall_s})
        self.get_logger().info(
            f"run {self.client.run_id} finished: vehicle {self.name!r}, {summary['windows']} window(s), published "
            f"{sum(self.published.values())} messages on {len(self.published)} topics, wall time "
            f"{time.monotonic() - wall_start:.1f} s (lockstep {solve_wall_s:.2f} s)")

    def _wait_for_stream_subscribers(self) -> None:
        awaited, waiting = awaited_subscribers(self.streams.topics(), self.parameters.wait_for_subscribers,
                                               self.recorder_topics)
        self.get_logger().info(waiting)
        self.spin_until(lambda: subscribers_ready(awaited), self.parameters.startup_timeout_s, "the stream subscribers")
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

    def final_status(self, state: str, reason: str) -> None:
        self.publish_committed(force=True)
        self.state = state
        self.status_pub.publish(status_message(node="vehicle", vehicle=self.name, state=state,
                                               run_id=self.client.run_id if self.client else None, reason=reason,
                                               published=self.published, dropped=self.dropped_with(self.client)))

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
