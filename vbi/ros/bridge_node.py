"""bridge_node: the bridge half of Figure 4 as a ROS 2 node, the driver of the lockstep iteration, the clock
master and the virtual sensors.

It owns the deck's modal model (``bridge_sim``) and the traffic's kinematics (the scenario). Every vehicle of
the scenario joins with its hello on the status topic; once all have joined (and the awaited subscribers are
there) it runs the protocol's :class:`vbi.bridge_session.BridgeSession` over each vehicle's deflection and loads topics
(docs/protocol.md). Committed windows are published in batches: ``/clock`` and, per sensor point, displacement
(Vector3Stamped), velocity (TwistStamped) and acceleration (Imu), decimated to ``sensors.sample_rate_hz``. Only
committed data is ever published.
"""

from __future__ import annotations

if __name__ == "__main__":  # before the heavy imports: a signal during start-up is recorded, not a traceback
    from vbi.ros.ros_env import catch_stop_signals

    catch_stop_signals()

import sys
import time
import uuid

from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from bridge_sim.response import point_response
from vbi.bridge_run import BridgeHandshake, BridgeRun, plan_bridge_run, run_statistics
from vbi.bridge_session import BridgeCommit, BridgeSession
from vbi.coupling import build_crossing_model
from vbi.ground_truth import modal_ground_truth
from vbi.measurement import points_table
from vbi.protocol import Finish, ProtocolError
from vbi.ros.batch_serializer import PUBLISH_SLICE_STEPS
from vbi.ros.common import (
    BUSY,
    RECORDER_DISCOVERY_S,
    NodeFailure,
    PublishQueue,
    VbiNode,
    awaited_subscribers,
    message_class,
    resolve_config_path,
    ros_qos,
    run_node,
    subscribers_ready,
    write_summary,
)
from vbi.ros.handshake import run_road
from vbi.ros.lockstep import MessageClock, decode_hello, decode_message, decode_status, encode_message, status_message
from vbi.ros.parameters import declare_from_table
from vbi.ros.streams import SampleStreams
from vbi_common.choices import SENSOR_QUANTITIES
from vbi_common.constants import GRAVITY_M_S2
from vbi_common.conventions import load_conventions
from vbi_common.errors import VbiError
from vbi_common.node_parameters import check_suite_points
from vbi_common.scenario import Road, load_scenario, with_overrides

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


class BridgeNode(VbiNode):
    label = "bridge_node"

    def __init__(self):
        super().__init__("bridge_node")
        self._declare_parameters()
        scenario = load_scenario(resolve_config_path(self.scenario_path))
        check_suite_points(len(scenario.sensor_points), self.scenario_path)
        self.scenario_hash = scenario.content_hash()
        self.scenario = scenario if self.window_steps < 0 else \
            with_overrides(scenario, solver={"window_steps": self.window_steps})
        self.crossing_model = build_crossing_model(self.scenario, self.bridge_model)
        self.model = self.crossing_model.modal_model
        self.points = self.scenario.sensor_points
        self.vehicle_names = [entry.name for entry in self.scenario.vehicles(1.0)]
        self.tyre_names = {name: [tyre.name for tyre in vehicle.tyres]
                           for name, vehicle in zip(self.vehicle_names, self.crossing_model.vehicles)}
        self.run_id = self.expected_run_id or uuid.uuid4().hex[:12]
        self.conventions = load_conventions()
        self._create_lockstep_topics()
        self._create_sensor_streams()
        self.queue = PublishQueue(self._commit_rows, self._publish_rows, PUBLISH_SLICE_STEPS)
        self.published: dict[str, int] = {}
        self.recorder_topics: set[str] | None = None  # what a running recorder announced it records
        self.awaited: list | None = []  # (publisher, subscribers) to wait for before accepting the run
        self.handshake = BridgeHandshake(self.scenario, self.scenario_hash, self.vehicle_names, self.tyre_names,
                                         self._plan, self._publish_road)
        self.clock: MessageClock | None = None
        self.wall_start: float | None = None  # the wall time of t = 0 when paced (real_time_factor)
        self.state = "waiting"
        self.done = False
        self.created = self.last_message = self.last_heartbeat = self.last_hello = time.monotonic()
        self.heartbeats = 0
        self.lockstep_started = self.lockstep_wall_s = None
        if self.scenario.traffic is not None:
            self.handshake.plan_traffic()
        self._announce()

    def _declare_parameters(self) -> None:
        """The node's parameters (docs/nodes.md), in the order of the table."""
        self.scenario_path = declare_from_table(self, "bridge_node", "scenario")
        self.bridge_model = declare_from_table(self, "bridge_node", "bridge_model")
        self.real_time_factor = declare_from_table(self, "bridge_node", "real_time_factor")
        self.step_timeout_s = declare_from_table(self, "bridge_node", "step_timeout_s")
        self.startup_timeout_s = declare_from_table(self, "bridge_node", "startup_timeout_s")
        self.wait_for_subscribers = declare_from_table(self, "bridge_node", "wait_for_subscribers")
        self.hold_low_latency(declare_from_table(self, "bridge_node", "low_latency"))
        self.pin_cpu(declare_from_table(self, "bridge_node", "cpu"))
        self.gravity_in_acceleration = declare_from_table(self, "bridge_node", "accelerometer_includes_gravity")
        self.summary_path = declare_from_table(self, "bridge_node", "summary_path")
        self.expected_run_id = declare_from_table(self, "bridge_node", "run_id")
        self.window_steps = declare_from_table(self, "bridge_node", "window_steps")
        self.window_parts = declare_from_table(self, "bridge_node", "window_parts")

    def _create_lockstep_topics(self) -> None:
        """The status topic, each vehicle's deflection, road and loads topics."""
        lockstep = self.conventions.lockstep
        qos = lambda spec: ros_qos(self.conventions.qos(spec))  # noqa: E731
        self.status_pub = self.create_publisher(String, lockstep.status.topic, qos(lockstep.status))
        self.create_subscription(String, lockstep.status.topic, self.on_status, qos(lockstep.status))
        self.deflection_pubs, self.loads_subs, self.road_pubs = {}, {}, {}
        for name in self.vehicle_names:
            spec = self.conventions.lockstep_topic("deflection", name)
            self.deflection_pubs[name] = self.create_publisher(JointState, spec.topic, qos(spec))
            spec = self.conventions.lockstep_topic("road", name)
            self.road_pubs[name] = self.create_publisher(JointState, spec.topic, qos(spec))
            spec = self.conventions.lockstep_topic("loads", name)
            self.loads_subs[name] = self.create_subscription(
                JointState, spec.topic, lambda raw, vehicle=name: self.on_loads(vehicle, raw), qos(spec), raw=True)

    def _create_sensor_streams(self) -> None:
        """A stream per (point id, quantity), the message types of msg_config/topics.yaml, then /clock."""
        qos = lambda spec: ros_qos(self.conventions.qos(spec))  # noqa: E731
        self.streams = SampleStreams(self)
        for point in self.points:
            for quantity in SENSOR_QUANTITIES:
                spec = self.conventions.sensor(point.id, quantity)
                self.streams.add((point.id, quantity), sensor_template(spec.type, f"p{point.id}"),
                                 [SENSOR_FIELDS[spec.type]], spec.topic, qos(spec))
        self.streams.add("clock", Clock(), [], self.conventions.clock.topic, qos(self.conventions.clock), stamp="clock")
        self.clock_pub = self.streams.streams["clock"][0]

    @property
    def active(self) -> BridgeRun | None:
        """The run, once planned (:class:`vbi.bridge_run.BridgeHandshake`)."""
        return self.handshake.run

    @property
    def session(self) -> BridgeSession | None:
        """The protocol's session of the run, once planned."""
        return self.active.session if self.active is not None else None

    # --- handshake -------------------------------------------------------------------------------------
    def _announce(self, state: str | None = None, **extra) -> None:
        """The bridge's status (docs/protocol.md): once the run is planned with its timing and traffic, once the
        road is fixed with its record."""
        joined = sorted(self.session.joined) if self.session is not None else []
        planned = self.active.planned_record(self.scenario.bridge.length_m) if self.active is not None else {}
        if self.handshake.road is not None:
            planned["road"] = self.handshake.road
        self.status_pub.publish(status_message(
            node="bridge", state=state or self.state, run_id=self.run_id, scenario_hash=self.scenario_hash,
            vehicles=self.vehicle_names, joined=joined, step_timeout_s=self.step_timeout_s,
            startup_timeout_s=self.startup_timeout_s, **planned, **extra))

    def on_status(self, message: String) -> None:
        status = decode_status(message)
        if status is None:
            return
        if status.get("node") == "recorder" and status.get("state") == "recording":
            if self.recorder_topics is None:
                self.get_logger().info(f"a recorder records {len(status.get('topics', []))} topics")
            self.recorder_topics = set(status.get("topics", []))
        if status.get("node") != "vehicle" or status.get("run_id") != self.run_id:
            return
        vehicle = status.get("vehicle")
        if status.get("state") in ("failed", "interrupted") and vehicle in self.vehicle_names:
            reason = f"vehicle {vehicle!r} {status['state']}: {status.get('reason', 'no reason given')}"
            if self.session is not None and vehicle in self.session.joined:
                raise NodeFailure(reason)
            self.get_logger().warning(f"{reason} (not joined: still waiting for a valid hello of it)")
        if status.get("state") == "hello" and self.state == "waiting":
            self._hello(status)

    def _hello(self, status: dict) -> None:
        """A vehicle's hello: dropped if malformed or of an unknown vehicle, rejected (a status naming the vehicle;
        the bridge goes on waiting) if it does not fit the run; else it fixes the plan and the road if not yet
        fixed, and joins the vehicle unless it is a plan request (no initial_loads_n)."""
        hello = decode_hello(status, self.scenario_hash)
        if hello is None or hello.run_id != self.run_id:
            return self.drop("malformed" if hello is None else "other_run")
        try:
            outcome = self.handshake.admit(hello, status)
        except ProtocolError as error:
            return self._reject(hello.vehicle, str(error), status.get("instance"))
        if outcome == "unknown_vehicle":
            return self.drop("unknown_vehicle")
        if outcome != "joined":
            return self._announce() if outcome == "plan_request" else None  # a plan request: timing and road
        self.get_logger().info(f"vehicle {hello.vehicle!r} joined ({len(self.session.joined)} of "
                               f"{len(self.vehicle_names)})")
        self._announce()
        if self.session.ready:
            self.state = "preparing"
            self.awaited = None  # decided in the main loop (_decide_wait)

    def _publish_road(self, road: Road) -> dict:
        """Publish each vehicle's road message of the run's road on its latched road topic
        (:func:`vbi.ros.handshake.run_road`); the road's record."""
        try:
            messages, record = run_road(self.run_id, road, self.active.plan, self.tyre_names,
                                        self.conventions.lockstep.road.topic)
        except VbiError as error:
            raise NodeFailure(f"the run's road: {error}") from None
        for name, message in messages.items():
            self.road_pubs[name].publish(message)
        self.get_logger().info(f"road: {road.surface}, seed {road.seed}, {record['station_count']} stations from "
                               f"x = {record['x_m'][0]:g} to {record['x_m'][1]:g} m")
        return record

    def _reject(self, vehicle: str, reason: str, instance) -> None:
        """Refuse a vehicle's hello in a status naming it and echoing the hello's ``instance`` (a rejection stays
        in the status topic's history: a later vehicle of that name must not take it for its own); the run goes
        on waiting (startup_timeout_s)."""
        self.drop("rejected_hello")
        if self.handshake.reject(vehicle, reason):
            self.get_logger().warning(f"rejected a hello: {reason}")
        self._announce(state="rejected", vehicle=vehicle, instance=instance, reason=reason)

    def _plan(self, speed_m_s: float | None) -> BridgeRun:
        """The run (:func:`vbi.bridge_run.plan_bridge_run`) and its clock."""
        run = plan_bridge_run(
            self.crossing_model, speed_m_s, self.run_id, self.scenario_hash, self.tyre_names, self.window_parts,
            self.gravity_in_acceleration,
            on_commit=lambda commit: self.queue.add(commit, commit.samples.size))
        self.clock = MessageClock(run.plan.start_time_s, run.plan.time_step_s)
        self.get_logger().info(f"run {self.run_id}: {run.plan.step_count} steps, {len(run.windows)} window(s), "
                               f"{len(run.plan.vehicles)} vehicle(s)")
        return run

    def _lockstep_matched(self) -> bool:
        """Every vehicle's deflection topic has its subscriber and its loads topic its publisher."""
        return all(self.deflection_pubs[name].get_subscription_count() >= 1 and
                   self.loads_subs[name].get_publisher_count() >= 1 for name in self.vehicle_names)

    def _decide_wait(self, now: float) -> None:
        """Decide what to wait for; with -1 and no recorder seen, not before RECORDER_DISCOVERY_S after this node
        started (a recorder started just before it may not be discovered yet)."""
        if self.wait_for_subscribers < 0 and self.recorder_topics is None and now - self.created < RECORDER_DISCOVERY_S:
            return
        self.awaited, waiting = awaited_subscribers(self.streams.topics(), self.wait_for_subscribers,
                                                    self.recorder_topics, at_most_one=self.clock_pub)
        self.get_logger().info(waiting)

    # --- lockstep --------------------------------------------------------------------------------------
    def _start(self) -> None:
        self.lockstep_started = time.monotonic()
        self.state = "accepted"
        self._announce(recorder=self.recorder_topics is not None, window_steps=self.scenario.solver.window_steps,
                       speed_m_s=self.active.speed_m_s, tyre_names=self.tyre_names, gravity_m_s2=GRAVITY_M_S2,
                       bridge_acceleration_includes_gravity=self.gravity_in_acceleration,
                       ground_truth=modal_ground_truth(self.model, self.points, self.bridge_model))
        self._send(self.session.start())

    def on_loads(self, vehicle: str, raw: bytes) -> None:
        session = self.session
        if session is None or session.state == "joining":
            return self.drop("unexpected_window_or_iteration")
        tyres = len(self.tyre_names[vehicle])
        message, reason = decode_message(raw, vehicle, tyres, ("loads",))
        if message is None:
            return self.drop(reason)
        dropped = sum(session.dropped.values())
        outgoing = session.on_loads(message)
        if sum(session.dropped.values()) > dropped or not (outgoing or session.state == "running"):
            return None
        self.last_message = time.monotonic()
        self.active.answered = True
        self._send(outgoing)

    def _send(self, messages: list) -> None:
        """Publish the session's messages; the committed samples are published after a window's commit, while the
        vehicles compute the next window."""
        for message in messages:
            names = self.tyre_names[message.vehicle]
            self.deflection_pubs[message.vehicle].publish(encode_message(message, names, self.clock))
        self._publish_committed()
        if messages and isinstance(messages[-1], Finish):
            self._finish()

    def _publish_committed(self, force: bool = False) -> bool:
        """Publish committed samples (:class:`PublishQueue`): once the batch is due, or when ``force``d, or paced to
        the wall clock. Returns whether samples are still pending."""
        return self.queue.publish(force=force, eager=self.real_time_factor > 0)

    @staticmethod
    def _commit_rows(commits: list[BridgeCommit]) -> list[dict]:
        """The new samples of committed windows."""
        return [{"samples": commit.samples, "states": commit.modal_states, "forces": commit.modal_forces}
                for commit in commits]

    def _publish_rows(self, rows: dict) -> None:
        """Committed samples at the sensor rate (:meth:`vbi.measurement.PointSensors.observe`): every point's
        displacement, velocity and acceleration, then /clock, sample by sample."""
        self._heartbeat()
        response = point_response(self.model, rows["states"], rows["forces"], self.crossing_model.point_shapes)
        measured = self.active.sensors.observe(rows["samples"], response)
        if measured.samples.size == 0:
            return
        times = self.clock.stamp_ns(measured.samples)
        measured.check_finite(times[0] / 1e9)
        self.streams.publish(times, lambda key: measured.values.get(key, []), self.published,
                             before_sample=lambda sample: self._pace(int(times[sample])), before_stream=self._heartbeat)
        self.last_message = time.monotonic()

    def _heartbeat(self) -> None:
        """From the last vehicle's hello to the end, while waiting (for subscribers, for the vehicles' answers) and
        while publishing committed samples for long (many topics, slow subscribers), say so every 0.5 s on the
        status topic with a growing count: the peers' waits restart on progress instead of timing out, and a
        vehicle's own timeout only detects a bridge that is gone."""
        now = time.monotonic()
        if now - self.last_heartbeat < 0.5:
            return
        self.last_heartbeat = now
        self.heartbeats += 1
        self._announce(progress=self.heartbeats)

    def _pace(self, time_ns: int) -> None:
        self._heartbeat()
        if self.real_time_factor <= 0:
            return
        now = time.monotonic()
        if self.wall_start is None:
            self.wall_start = now - time_ns / 1e9 / self.real_time_factor
        delay = self.wall_start + time_ns / 1e9 / self.real_time_factor - now
        if delay > 0:
            time.sleep(delay)
        self.last_message = time.monotonic()

    def _finish(self) -> None:
        self.lockstep_wall_s = time.monotonic() - self.lockstep_started
        self._publish_committed(force=True)
        self.state = "finished"
        self._announce(published=self.published, dropped=self.dropped_with(self.session), statistics=self._statistics())
        if not self.flush_publishers(self.final_flush_s()):
            self.get_logger().warning("some subscribers did not acknowledge every sample before the timeout")
        summary = self.summary()
        write_summary(self.summary_path, summary)
        statistics = summary["statistics"]
        self.get_logger().info("\n".join([
            f"run {self.run_id} finished: {statistics['windows']} window(s), {statistics['iterations']} iterations, "
            f"residual {statistics['residual']:.2e}, published {sum(self.published.values())} messages on "
            f"{len(self.published)} topics, wall time {time.monotonic() - self.created:.1f} s",
            *points_table(summary["points"])]))
        self.done = True

    def _statistics(self) -> dict:
        return run_statistics(self.session.statistics if self.session is not None else None, self.lockstep_wall_s)

    def summary(self) -> dict:
        run = self.active
        return {"node": "bridge", "state": self.state, "run_id": self.run_id,
                "speed_m_s": run.speed_m_s if run is not None else None, "vehicles": self.vehicle_names,
                "points": run.points(self.points) if run is not None else [], "published": self.published,
                "dropped": self.dropped_with(self.session), "statistics": self._statistics()}

    # --- main loop -------------------------------------------------------------------------------------
    def run(self) -> int:
        self.next_log = self.created + 2.0
        self.spin_loop(self._step)
        self._linger()
        return 0

    def _step(self, now: float):
        """One turn of the main loop: the handshake's announcements and waits, the start, slices of committed samples,
        and the timeouts (:meth:`VbiNode.spin_loop`)."""
        if self.done:
            return True
        if self.state == "waiting" and now - self.last_hello > 0.5:
            self.last_hello = now
            self._announce()
        if self.state in ("waiting", "preparing") and now > self.next_log:
            waited = self.session.missing if self.session is not None else self.vehicle_names
            waited = f"the vehicle node of {', '.join(waited)}" if self.state == "waiting" else \
                "the awaited subscriptions"
            self.get_logger().info(f"waiting for {waited}")
            self.next_log = now + 5.0
        if self.state == "preparing" and self.awaited is None:
            self._decide_wait(now)
        if self.state == "preparing" and self.awaited is not None and subscribers_ready(self.awaited) and \
                self._lockstep_matched():
            self.last_message = now
            self._start()
        if self.state in ("waiting", "preparing") and now - self.created > self.startup_timeout_s:
            waited = self.session.missing if self.session is not None else self.vehicle_names
            waited = f"vehicle node of {', '.join(waited)} joined" if self.state == "waiting" else \
                "subscriber on every awaited stream"
            raise NodeFailure(f"no {waited} within startup_timeout_s = {self.startup_timeout_s:g} s")
        if self.state in ("preparing", "accepted"):
            self._heartbeat()
        if self.state != "accepted" or self.done:
            return True if self.done else None
        limit = self.step_timeout_s if self.active.answered else self.startup_timeout_s
        if now - self.last_message > limit:
            raise NodeFailure(
                f"lost the vehicle node of {', '.join(self.session.missing)}: no answer for {limit:g} s "
                f"(run {self.run_id}, window {self.session.window}, iteration {self.session.iteration})")
        return BUSY if self._publish_committed() else None

    def _linger(self, seconds: float = 0.3) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spin_executor.spin_once(timeout_sec=0.05)

    def _final_status(self, state: str, reason: str) -> None:
        """Publish what was committed, then the final status of an interrupted or failed run."""
        if self.active is not None:
            self._publish_committed(force=True)
        self.state = state
        self._announce(reason=reason, published=self.published, dropped=self.dropped_with(self.session))

    def interrupted(self, number: int) -> int:
        self._final_status("interrupted", f"signal {number}")
        self.flush_publishers(self.flush_budget_s(2.0))
        write_summary(self.summary_path, self.summary())
        return super().interrupted(number)

    def failed(self, reason: str) -> int:
        self._final_status("failed", reason)
        write_summary(self.summary_path, {**self.summary(), "reason": reason})
        self.flush_publishers(self.flush_budget_s(1.0))
        return 1


def main(args=None) -> int:
    return run_node(lambda: BridgeNode(), args, label="bridge_node")


if __name__ == "__main__":
    sys.exit(main())
