"""vehicle_node: one vehicle of the scenario's traffic as a ROS 2 node, the vehicle half of Figure 4.

It owns its vehicle and the road surface (``vehicle_sim``; every vehicle node builds the same surface over all
wheel lines) and answers the bridge node with the protocol's :class:`vbi.protocol.VehicleClient`: each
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
from collections import deque

import numpy as np
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from vbi.protocol import VehicleClient, VehicleCommit
from vbi.ros.batch_serializer import PUBLISH_SLICE_STEPS, BatchSerializer, CommittedBatch, publish_samples
from vbi.ros.common import (
    NodeFailure,
    VbiNode,
    awaited_subscribers,
    resolve_config_path,
    ros_qos,
    run_node,
    write_summary,
)
from vbi.ros.lockstep import MessageClock, decode_message, decode_status, encode_message, hello_status, status_message
from vbi.ros.parameters import declare_from_table
from vbi_common.constants import GRAVITY_M_S2
from vbi_common.conventions import IMU_STREAM_DOFS, load_conventions, vehicle_streams
from vbi_common.crossing import check_time_step, plan_traffic, vehicle_motion
from vbi_common.errors import InputError
from vbi_common.scenario import load_scenario, with_overrides
from vehicle_sim.crossing import VehicleHalf, traffic_surface
from vehicle_sim.integrators import VehicleIntegrator
from vehicle_sim.models import vehicle_from_config

#: How often the hello is repeated until the bridge lists this vehicle as joined (s).
HELLO_INTERVAL_S = 0.5


class VehicleNode(VbiNode):
    label = "vehicle_node"

    def __init__(self):
        super().__init__("vehicle_node")
        scenario_path = declare_from_table(self, "vehicle_node", "scenario")
        name = declare_from_table(self, "vehicle_node", "vehicle")
        speed = declare_from_table(self, "vehicle_node", "speed_m_s")
        road = declare_from_table(self, "vehicle_node", "road")
        seed = declare_from_table(self, "vehicle_node", "seed")
        self.expected_run_id = declare_from_table(self, "vehicle_node", "run_id")
        self.step_timeout_s = declare_from_table(self, "vehicle_node", "step_timeout_s")
        self.hold_low_latency(declare_from_table(self, "vehicle_node", "low_latency"))
        self.pin_cpu(declare_from_table(self, "vehicle_node", "cpu"))
        self.startup_timeout_s = declare_from_table(self, "vehicle_node", "startup_timeout_s")
        method = declare_from_table(self, "vehicle_node", "integration_method")
        damping_scale = declare_from_table(self, "vehicle_node", "vehicle_damping_scale")
        self.real_time_factor = declare_from_table(self, "vehicle_node", "real_time_factor")
        self.summary_path = declare_from_table(self, "vehicle_node", "summary_path")
        self.wait_for_subscribers = declare_from_table(self, "vehicle_node", "wait_for_subscribers")
        if "/" in self.expected_run_id:
            raise InputError(f"parameter run_id must not contain '/', got {self.expected_run_id!r}")
        scenario = load_scenario(resolve_config_path(scenario_path))
        self.scenario_hash = scenario.content_hash()
        road_changes = {} if road == "scenario" else {"surface": road}
        if seed >= 0:
            road_changes["seed"] = seed
        self.scenario = with_overrides(scenario, road=road_changes)
        traffic = self.scenario.vehicles(speed)
        names = [entry.name for entry in traffic]
        if not name and len(names) > 1:
            raise InputError(f"parameter vehicle: the scenario's traffic has {len(names)} vehicles, name one of "
                             f"{', '.join(names)}")
        self.name = name or names[0]
        if self.name not in names:
            raise InputError(f"parameter vehicle: must be one of {', '.join(names)}, got {self.name!r}")
        self.index = names.index(self.name)
        vehicles = [vehicle_from_config(entry.vehicle, damping_scale) for entry in traffic]
        self.vehicle = vehicles[self.index]
        dt = self.scenario.solver.time_step_s
        check_time_step(dt, [m.frequency_hz for m in self.vehicle.modal_analysis()], f"vehicle {self.name!r}")
        motions = [vehicle_motion(self.scenario, entry, v.tyre_x_offsets_m, v.tyre_y_offsets_m)
                   for entry, v in zip(traffic, vehicles)]
        self.motion = motions[self.index]
        self.plan = plan_traffic(self.scenario, motions)
        surface = traffic_surface(self.scenario.road, self.plan, self.scenario.road.seed)
        self.half = VehicleHalf.on_surfaces(VehicleIntegrator(self.vehicle, dt, method), [self.plan], self.index,
                                            [surface])
        self.tyre_x = self.motion.tyre_x_m(self.plan.times_s)
        self.tyre_names = [tyre.name for tyre in self.vehicle.tyres]
        self.clock = MessageClock(self.plan.start_time_s, dt)
        conventions = load_conventions()
        lockstep = conventions.lockstep
        qos = lambda spec: ros_qos(conventions.qos(spec))  # noqa: E731
        self.status_pub = self.create_publisher(String, lockstep.status.topic, qos(lockstep.status))
        spec = conventions.lockstep_topic("loads", self.name)
        self.loads_pub = self.create_publisher(JointState, spec.topic, qos(spec))
        spec = conventions.lockstep_topic("deflection", self.name)
        self.deflection_sub = self.create_subscription(JointState, spec.topic, self.on_deflection, qos(spec), raw=True)
        self.create_subscription(String, lockstep.status.topic, self.on_status, qos(lockstep.status))
        self.streams = self._stream_publishers(conventions, qos)
        self.client: VehicleClient | None = None
        self.committed = CommittedBatch()
        self.pending: deque = deque()  # (stamps, values per stream) not yet published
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

    def _stream_publishers(self, conventions, qos) -> dict:
        """(publisher, topic, serializer) per stream of this vehicle (:func:`vehicle_streams`)."""
        streams = {}
        dofs = self.vehicle.dof_names
        for stream in vehicle_streams(dofs):
            spec = conventions.vehicle_stream(self.name, stream)
            if stream in IMU_STREAM_DOFS:
                template = Imu()
                template.header.frame_id = f"{self.name}/{stream}"
                template.orientation_covariance[0] = -1.0  # no orientation estimate
                fields = ["linear_acceleration.z", "angular_velocity.x", "angular_velocity.y"]
                kind = Imu
            else:
                names = list(dofs) if stream == "dofs" else self.tyre_names
                template = JointState()
                template.header.frame_id = self.name if stream == "dofs" else "deck"
                template.name = names
                template.position, template.velocity, template.effort = ([0.0] * len(names) for _ in range(3))
                fields = [f"{array}[{index}]" for array in ("position", "velocity", "effort")
                          for index in range(len(names))]
                kind = JointState
            streams[stream] = (self.create_publisher(kind, spec.topic, qos(spec)), spec.topic,
                               BatchSerializer.for_template(template, fields))
        return streams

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
                                    on_commit=self._on_commit)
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

    def _on_commit(self, commit: VehicleCommit) -> None:
        self.committed.add(commit, commit.samples.size)

    def _publish_committed(self, force: bool = False) -> bool:
        """Publish committed samples once the batch is due (or ``force``d), at most :data:`PUBLISH_SLICE_STEPS`
        solver steps per call unless ``force``d, so that the next deflection is answered between slices. Returns
        whether samples are still pending. Nothing goes out before the streams have their subscribers (run)."""
        if not self.streams_ready:
            return False
        if self.committed.items and (force or self.committed.due()):
            self.pending.append(self._stream_values(self.committed.take()))
        budget = None if force else PUBLISH_SLICE_STEPS // self.scenario.sensor_decimation + 1
        started = time.monotonic()
        while self.pending and (budget is None or budget > 0):
            times, values = self.pending[0]
            count = times.size if budget is None else min(times.size, budget)
            self._publish_values(times[:count], {stream: array[:count] for stream, array in values.items()})
            if count == times.size:
                self.pending.popleft()
            else:
                self.pending[0] = (times[count:], {stream: array[count:] for stream, array in values.items()})
            if budget is not None:
                budget -= count
        self.stream_publish_s += time.monotonic() - started
        return bool(self.pending)

    # --- main loop -------------------------------------------------------------------------------------
    def _joined(self) -> bool:
        status = self.bridge_state or {}
        return self.name in status.get("joined", []) or status.get("state") in ("accepted", "finished")

    def run(self) -> int:
        wall_start = time.monotonic()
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
        return 0

    def _wait_for_stream_subscribers(self) -> None:
        streams = [(publisher, topic) for publisher, topic, _ in self.streams.values()]
        awaited, waiting = awaited_subscribers(streams, self.wait_for_subscribers, self.recorder_topics)
        self.get_logger().info(waiting)
        self.spin_until(lambda: all(p.get_subscription_count() >= count for p, count in awaited),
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
        upward = np.flatnonzero((commit.tyre_loads_n > 0.0).any(axis=1))
        if self.contact_loss is None and upward.size:
            tyre = int(np.argmax(commit.tyre_loads_n[upward[0]] > 0.0))
            self.contact_loss = {"tyre": self.tyre_names[tyre],
                                 "time_s": self.clock.stamp_ns(int(commit.samples[upward[0]])) / 1e9}

    def _stream_values(self, committed: list[VehicleCommit]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Committed windows' samples at the sensor rate, per stream (samples, fields): Imu per body/axle, the DOFs,
        tyre loads with the contact displacement and velocity."""
        parts = {"samples": [], "states": [], "accelerations": [], "contact": [], "contact_rate": [], "loads": []}
        own_steps = self.plan.own_step_count
        for commit in committed:
            self._note_contact_loss(commit)
            samples = commit.samples
            rows = np.flatnonzero((samples % self.scenario.sensor_decimation == 0) & (samples <= own_steps))
            parts["samples"].append(samples[rows])
            parts["states"].append(commit.states[rows])
            parts["accelerations"].append(commit.accelerations[rows])
            parts["contact"].append(commit.contact_displacement_m[rows])
            parts["contact_rate"].append(commit.contact_velocity_m_s[rows])
            parts["loads"].append(-commit.tyre_loads_n[rows])
        samples, states, accelerations, contact, contact_rate, loads = (np.concatenate(v) for v in parts.values())
        if samples.size and not all(np.all(np.isfinite(values))
                                    for values in (states, accelerations, contact, contact_rate, loads)):
            raise NodeFailure(f"non-finite vehicle response from sample {samples[0]}; nothing of it was published")
        n, names = self.vehicle.dof_count, self.vehicle.dof_names
        zeros = np.zeros(samples.size)
        values = {}
        for stream in self.streams:
            if stream in IMU_STREAM_DOFS:
                heave, roll, pitch = IMU_STREAM_DOFS[stream]
                values[stream] = np.column_stack([
                    accelerations[:, names.index(heave)] + GRAVITY_M_S2,
                    states[:, n + names.index(roll)] if roll in names else zeros,
                    states[:, n + names.index(pitch)] if pitch in names else zeros,
                ])
            elif stream == "dofs":
                values[stream] = np.hstack([states[:, :n], states[:, n:], accelerations])
            else:
                values[stream] = np.hstack([contact, contact_rate, loads])
        return self.clock.stamp_ns(samples), values

    def _publish_values(self, times: np.ndarray, values: dict[str, np.ndarray]) -> None:
        if times.size == 0:
            return
        streams = [(publisher, topic, serializer.serialize(times, values[stream]))
                   for stream, (publisher, topic, serializer) in self.streams.items()]
        publish_samples(streams, self.published)


def main(args=None) -> int:
    return run_node(lambda: VehicleNode(), args, label="vehicle_node")


if __name__ == "__main__":
    sys.exit(main())
