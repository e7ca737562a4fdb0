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
from functools import partial

from std_msgs.msg import String

from vbi.bridge_run import (
    BridgeHandshake,
    BridgeRun,
    bridge_crossing_model,
    finish_report,
    lost_vehicles_reason,
    plan_bridge_run,
    run_statistics,
    startup_texts,
)
from vbi.node_timing import Pacer, Ticker, Wait
from vbi.protocol import Finish, ProtocolError
from vbi.ros.batch_serializer import PUBLISH_SLICE_STEPS
from vbi.ros.common import (
    BUSY,
    RECORDER_DISCOVERY_S,
    NodeFailure,
    ProducerNode,
    resolve_config_path,
    run_node,
    topic_qos,
    write_summary,
)
from vbi.ros.handshake import run_road
from vbi.ros.lockstep import MessageClock, VehicleLinks, decode_hello, decode_message, decode_status, status_message
from vbi.ros.parameters import declare_table
from vbi.ros.publishing import PublishQueue, awaited_subscribers, subscribers_ready
from vbi.ros.streams import SampleStreams
from vbi_common.conventions import load_conventions
from vbi_common.errors import VbiError
from vbi_common.scenario import Road


class BridgeNode(ProducerNode):
    label = "bridge_node"

    def __init__(self):
        super().__init__("bridge_node")
        parameters = self.take_parameters(declare_table(self, "bridge_node"))
        self.crossing_model, self.scenario_hash = bridge_crossing_model(
            resolve_config_path(parameters.scenario), parameters.scenario, parameters.bridge_model,
            parameters.window_steps)
        self.scenario = self.crossing_model.scenario
        self.handshake = BridgeHandshake.of_model(self.crossing_model, self.scenario_hash, self._plan,
                                                  self._publish_road)
        self.vehicle_names, self.tyre_names = self.handshake.vehicle_names, self.handshake.tyre_names
        self.run_id = self.parameters.run_id or uuid.uuid4().hex[:12]
        self.conventions = load_conventions()
        lockstep, qos = self.conventions.lockstep, partial(topic_qos, self.conventions)
        self.status_pub = self.create_publisher(String, lockstep.status.topic, qos(lockstep.status))
        self.create_subscription(String, lockstep.status.topic, self.on_status, qos(lockstep.status))
        self.links = VehicleLinks(self, self.conventions, self.tyre_names, self.on_loads)  # each vehicle's topics
        self.streams = SampleStreams.of_sensor_points(self, self.conventions, self.scenario.sensor_points)
        self.queue = PublishQueue(BridgeRun.commit_rows, self._publish_rows, PUBLISH_SLICE_STEPS)
        self.awaited: list | None = []  # (publisher, subscribers) to wait for before accepting the run
        self.clock: MessageClock | None = None
        self.pacer = Pacer(self.parameters.real_time_factor)
        self.eager_publish = self.pacer.paced
        self.state = "waiting"
        self.done = False
        self.created = self.last_message = time.monotonic()
        self.startup = Wait(self.parameters.startup_timeout_s, self.created)
        self.heartbeat, self.repeat_status = Ticker(0.5, self.created), Ticker(0.5, self.created)
        self.lockstep_started = self.lockstep_wall_s = None
        if self.scenario.traffic is not None:
            self.handshake.plan_traffic()
        self._announce()

    # --- handshake -------------------------------------------------------------------------------------
    def _announce(self, state: str | None = None, **extra) -> None:
        """The bridge's status (docs/protocol.md): once the run is planned with its timing and traffic, once the
        road is fixed with its record."""
        self.status_pub.publish(status_message(
            node="bridge", state=state or self.state, run_id=self.run_id, scenario_hash=self.scenario_hash,
            vehicles=self.vehicle_names, step_timeout_s=self.parameters.step_timeout_s,
            startup_timeout_s=self.parameters.startup_timeout_s,
            **self.handshake.status_record(self.scenario.bridge.length_m), **extra))

    def on_status(self, message: String) -> None:
        status = decode_status(message)
        if status is None:
            return
        if self.note_recorder(status):
            self.get_logger().info(f"a recorder records {len(self.recorder_topics)} topics")
        if status.get("node") != "vehicle" or status.get("run_id") != self.run_id:
            return
        stopped = self.handshake.stopped_vehicle(status)
        if stopped is not None and stopped[1]:
            raise NodeFailure(stopped[0])
        if stopped is not None:
            self.get_logger().warning(f"{stopped[0]} (not joined: still waiting for a valid hello of it)")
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
        self.get_logger().info(f"vehicle {hello.vehicle!r} joined ({len(self.handshake.session.joined)} of "
                               f"{len(self.vehicle_names)})")
        self._announce()
        if self.handshake.session.ready:
            self.state = "preparing"
            self.awaited = None  # decided in the main loop (_decide_wait)

    def _publish_road(self, road: Road) -> dict:
        """Publish each vehicle's road message of the run's road on its latched road topic
        (:func:`vbi.ros.handshake.run_road`); the road's record."""
        try:
            messages, record = run_road(self.run_id, road, self.handshake.run.plan, self.tyre_names,
                                        self.conventions.lockstep.road.topic)
        except VbiError as error:
            raise NodeFailure(f"the run's road: {error}") from None
        self.links.publish_road(messages)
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
            self.crossing_model, speed_m_s, self.run_id, self.scenario_hash, self.tyre_names,
            self.parameters.window_parts, self.parameters.accelerometer_includes_gravity,
            on_commit=lambda commit: self.queue.add(commit, commit.samples.size))
        self.clock = MessageClock(run.plan.start_time_s, run.plan.time_step_s)
        self.get_logger().info(f"run {self.run_id}: {run.plan.step_count} steps, {len(run.windows)} window(s), "
                               f"{len(run.plan.vehicles)} vehicle(s)")
        return run

    def _decide_wait(self, now: float) -> None:
        """Decide what to wait for; with -1 and no recorder seen, not before RECORDER_DISCOVERY_S after this node
        started (a recorder started just before it may not be discovered yet)."""
        wait_for = self.parameters.wait_for_subscribers
        if wait_for < 0 and self.recorder_topics is None and now - self.created < RECORDER_DISCOVERY_S:
            return
        self.awaited, waiting = awaited_subscribers(self.streams.topics(), wait_for,
                                                    self.recorder_topics, at_most_one=self.streams.publisher("clock"))
        self.get_logger().info(waiting)

    # --- lockstep --------------------------------------------------------------------------------------
    def _start(self) -> None:
        self.lockstep_started = time.monotonic()
        self.state = "accepted"
        self._announce(recorder=self.recorder_topics is not None, tyre_names=self.tyre_names,
                       **self.handshake.run.accepted_record(self.parameters.accelerometer_includes_gravity))
        self._send(self.handshake.session.start())

    def on_loads(self, vehicle: str, raw: bytes) -> None:
        session = self.handshake.session
        if session is None or session.state == "joining":
            return self.drop("unexpected_window_or_iteration")
        tyres = len(self.tyre_names[vehicle])
        message, reason = decode_message(raw, vehicle, tyres, ("loads",))
        if message is None:
            return self.drop(reason)
        outgoing = self.handshake.run.on_loads(message)
        if outgoing is not None:
            self.last_message = time.monotonic()
            self._send(outgoing)

    def _send(self, messages: list) -> None:
        """Publish the session's messages; the committed samples are published after a window's commit, while the
        vehicles compute the next window."""
        self.links.send(messages, self.clock)
        self.publish_committed()
        if messages and isinstance(messages[-1], Finish):
            self._finish()

    def _publish_rows(self, rows: dict) -> None:
        """Committed samples at the sensor rate (:meth:`vbi.measurement.PointSensors.observe`): every point's
        displacement, velocity and acceleration, then /clock, sample by sample."""
        self._heartbeat()
        measured = self.handshake.run.measure(rows)
        if measured.samples.size == 0:
            return
        times = self.clock.stamp_ns(measured.samples)
        measured.check_finite(times[0] / 1e9)
        self.streams.publish(times, lambda key: measured.values.get(key, []), self.published,
                             before_sample=lambda sample: self._pace(int(times[sample])), before_stream=self._heartbeat)
        self.last_message = time.monotonic()

    def _heartbeat(self) -> None:
        """Every 0.5 s from the last vehicle's hello to the end, a status with a growing ``progress``: the peers'
        waits restart on it instead of timing out (docs/protocol.md, "Timeouts")."""
        if self.heartbeat.due(time.monotonic()):
            self._announce(progress=self.heartbeat.count)

    def _pace(self, time_ns: int) -> None:
        """Publish at the wall clock's pace (:class:`vbi.node_timing.Pacer`), heartbeats meanwhile."""
        self._heartbeat()
        if not self.pacer.paced:
            return
        delay = self.pacer.delay_s(time_ns, time.monotonic())
        if delay > 0:
            time.sleep(delay)
        self.last_message = time.monotonic()

    def _finish(self) -> None:
        self.lockstep_wall_s = time.monotonic() - self.lockstep_started
        self.publish_committed(force=True)
        self.state = "finished"
        summary = self.summary()
        self._announce(published=summary["published"], dropped=summary["dropped"], statistics=summary["statistics"])
        if not self.flush_publishers(self.final_flush_s(self.parameters.step_timeout_s)):
            self.get_logger().warning("some subscribers did not acknowledge every sample before the timeout")
        write_summary(self.summary_path, summary)
        self.get_logger().info(finish_report(summary, time.monotonic() - self.created))
        self.done = True

    def summary(self) -> dict:
        return {"node": "bridge", "state": self.state, "run_id": self.run_id,
                **self.handshake.summary_record(self.scenario.sensor_points), "published": self.published,
                "dropped": self.dropped_with(self.handshake.session),
                "statistics": run_statistics(self.handshake.session, self.lockstep_wall_s)}

    # --- main loop -------------------------------------------------------------------------------------
    def run(self) -> int:
        self.spin_loop(self._step)
        self.spin_for(0.3)
        return 0

    def _step(self, now: float):
        """One turn of the main loop: the handshake's announcements and waits, the start, slices of committed samples,
        and the timeouts (:meth:`VbiNode.spin_loop`)."""
        if self.done:
            return True
        if self.state in ("waiting", "preparing"):
            self._prepare(now)
        if self.state in ("preparing", "accepted"):
            self._heartbeat()
        if self.state != "accepted" or self.done:
            return True if self.done else None
        limit = self.parameters.step_timeout_s if self.handshake.run.answered else self.parameters.startup_timeout_s
        if now - self.last_message > limit:
            raise NodeFailure(lost_vehicles_reason(self.handshake.session, self.run_id, limit))
        return BUSY if self.publish_committed() else None

    def _prepare(self, now: float) -> None:
        """The handshake's repeated status, what it waits for, the start once the vehicles have joined and the
        awaited subscribers are there, and the startup timeout."""
        if self.state == "waiting" and self.repeat_status.due(now):
            self._announce()
        awaited, timed_out = startup_texts(self.state, self.handshake.missing())
        if self.startup.report_due(now):
            self.get_logger().info(f"waiting for {awaited}")
        if self.state == "preparing" and self.awaited is None:
            self._decide_wait(now)
        if self.state == "preparing" and self.awaited is not None and subscribers_ready(self.awaited) and \
                self.links.matched():
            self.last_message = now
            return self._start()
        if self.startup.expired(now):
            raise NodeFailure(f"no {timed_out} within startup_timeout_s = {self.parameters.startup_timeout_s:g} s")

    def final_status(self, state: str, reason: str) -> None:
        if self.handshake.run is not None:
            self.publish_committed(force=True)
        self.state = state
        self._announce(reason=reason, published=self.published, dropped=self.dropped_with(self.handshake.session))


def main(args=None) -> int:
    return run_node(lambda: BridgeNode(), args, label="bridge_node")


if __name__ == "__main__":
    sys.exit(main())
