"""bridge_node: the bridge half of Figure 4 as a ROS 2 node, the driver of the lockstep iteration, the clock
master and the virtual sensors.

It owns the deck's modal model (``bridge_sim``) and the traffic's kinematics (the scenario). Every vehicle of
the scenario joins with its hello on the status topic; once all have joined (and the awaited subscribers are
there) it runs the protocol's :class:`vbi.protocol.BridgeSession` over each vehicle's deflection and loads topics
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
from collections import deque

import numpy as np
from geometry_msgs.msg import TwistStamped, Vector3Stamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from bridge_sim.response import BridgeHalf, point_response
from vbi.coupling import build_crossing_model, static_envelope
from vbi.ground_truth import modal_ground_truth
from vbi.measurement import PointSensors, point_maxima, points_table
from vbi.protocol import BridgeSession, Finish, ProtocolError, check_hello, crossing_windows
from vbi.ros.batch_serializer import PUBLISH_SLICE_STEPS, BatchSerializer, CommittedBatch, publish_samples
from vbi.ros.common import (
    BUSY,
    RECORDER_DISCOVERY_S,
    NodeFailure,
    VbiNode,
    resolve_config_path,
    ros_qos,
    run_node,
    write_summary,
)
from vbi.ros.handshake import hello_road, hello_speed_m_s, run_road, traffic_records
from vbi.ros.lockstep import MessageClock, decode_hello, decode_message, decode_status, encode_message, status_message
from vbi.ros.parameters import declare_from_table
from vbi_common.choices import SENSOR_QUANTITIES
from vbi_common.constants import GRAVITY_M_S2
from vbi_common.conventions import load_conventions
from vbi_common.crossing import plan_traffic
from vbi_common.errors import VbiError
from vbi_common.node_parameters import check_suite_points
from vbi_common.scenario import Road, load_scenario, with_overrides

#: Message type and varying field of each sensor quantity (vertical, z up).
SENSOR_MESSAGES = {"displacement": (Vector3Stamped, "vector.z"), "velocity": (TwistStamped, "twist.linear.z"),
                   "acceleration": (Imu, "linear_acceleration.z")}


class BridgeNode(VbiNode):
    label = "bridge_node"

    def __init__(self):
        super().__init__("bridge_node")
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
        scenario = load_scenario(resolve_config_path(self.scenario_path))
        check_suite_points(len(scenario.sensor_points), self.scenario_path)
        self.scenario_hash = scenario.content_hash()
        self.scenario = scenario if self.window_steps < 0 else \
            with_overrides(scenario, solver={"window_steps": self.window_steps})
        self.crossing_model = build_crossing_model(self.scenario, self.bridge_model)
        self.model = self.crossing_model.modal_model
        self.points = self.scenario.sensor_points
        self.point_shapes = self.crossing_model.point_shapes
        self.vehicle_names = [entry.name for entry in self.scenario.vehicles(1.0)]
        self.tyre_names = {name: [tyre.name for tyre in vehicle.tyres]
                           for name, vehicle in zip(self.vehicle_names, self.crossing_model.vehicles)}
        self.run_id = self.expected_run_id or uuid.uuid4().hex[:12]
        self.conventions = load_conventions()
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
        self.clock_pub = self.create_publisher(Clock, self.conventions.clock.topic, qos(self.conventions.clock))
        self.clock_serializer = BatchSerializer.for_template(Clock(), [], stamp="clock")
        self.sensor_streams = {}
        for point in self.points:
            for quantity in SENSOR_QUANTITIES:
                spec = self.conventions.sensor(point.id, quantity)
                kind, field = SENSOR_MESSAGES[quantity]
                template = kind()
                template.header.frame_id = f"p{point.id}"
                if kind is Imu:
                    template.orientation_covariance[0] = -1.0  # no orientation or rate: an accelerometer
                    template.angular_velocity_covariance[0] = -1.0
                self.sensor_streams[(point.id, quantity)] = (
                    self.create_publisher(kind, spec.topic, qos(spec)), spec.topic,
                    BatchSerializer.for_template(template, [field]),
                )
        self.sensor_pubs = [publisher for publisher, _, _ in self.sensor_streams.values()]
        self.published: dict[str, int] = {}
        self.recorder_topics: set[str] | None = None  # what a running recorder announced it records
        self.awaited: list | None = []  # (publisher, subscribers) to wait for before accepting the run
        self.session: BridgeSession | None = None
        self.active: dict | None = None
        self.hellos: dict = {}
        self.road: dict | None = None  # the run's road record (handshake.run_road), fixed by the first valid hello
        self.rejected: dict[str, str] = {}  # vehicle -> the reason its last hello was rejected
        self.state = "waiting"
        self.done = False
        self.created = self.last_message = self.last_heartbeat = self.last_hello = time.monotonic()
        self.heartbeats = 0
        self.lockstep_started = self.lockstep_wall_s = None
        if self.scenario.traffic is not None:
            self._plan({})
        self._announce()

    # --- handshake -------------------------------------------------------------------------------------
    def _announce(self, state: str | None = None, **extra) -> None:
        """The bridge's status (docs/protocol.md): once the run is planned with its timing and traffic, once the
        road is fixed with its record."""
        joined = sorted(self.session.joined) if self.session is not None else []
        planned = {}
        if self.active is not None:
            plan = self.active["plan"]
            planned = {"time_step_s": self.scenario.solver.time_step_s, "start_time_s": plan.start_time_s,
                       "step_count": plan.step_count, "deck_length_m": self.scenario.bridge.length_m,
                       "traffic": traffic_records(plan)}
        if self.road is not None:
            planned["road"] = self.road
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
        if hello.vehicle not in self.vehicle_names:
            return self.drop("unknown_vehicle")
        if self.session is not None and hello.vehicle in self.session.joined:
            return None
        try:
            check_hello(hello, self.scenario_hash, tuple(self.tyre_names[hello.vehicle]))
            road = hello_road(hello.vehicle, status.get("road"), self.scenario.road, self.road)
            if self.session is None:
                self._plan(status)
            elif self.scenario.traffic is None and status.get("speed_m_s") != self.active["speed_m_s"]:
                raise ProtocolError(f"vehicle {hello.vehicle!r} gives speed_m_s {status.get('speed_m_s')!r}, the run "
                                    f"was planned at {self.active['speed_m_s']:g} m/s")
            if self.road is None:
                self._publish_road(road)
            if hello.initial_loads_n is not None:
                self.session.join(hello)
        except ProtocolError as error:
            return self._reject(hello.vehicle, str(error), status.get("instance"))
        self.rejected.pop(hello.vehicle, None)
        if hello.initial_loads_n is None:
            return self._announce()  # a plan request: the timing and the road are in this status
        self.hellos[hello.vehicle] = status
        self.get_logger().info(f"vehicle {hello.vehicle!r} joined ({len(self.session.joined)} of "
                               f"{len(self.vehicle_names)})")
        self._announce()
        if self.session.ready:
            self.state = "preparing"
            self.awaited = None  # decided in the main loop (_decide_wait)

    def _publish_road(self, road: Road) -> None:
        """Fix the run's road and publish each vehicle's road message on its latched road topic
        (:func:`vbi.ros.handshake.run_road`)."""
        try:
            messages, self.road = run_road(self.run_id, road, self.active["plan"], self.tyre_names,
                                           self.conventions.lockstep.road.topic)
        except VbiError as error:
            raise NodeFailure(f"the run's road: {error}") from None
        for name, message in messages.items():
            self.road_pubs[name].publish(message)
        self.get_logger().info(f"road: {road.surface}, seed {road.seed}, {self.road['station_count']} stations from "
                               f"x = {self.road['x_m'][0]:g} to {self.road['x_m'][1]:g} m")

    def _reject(self, vehicle: str, reason: str, instance) -> None:
        """Refuse a vehicle's hello in a status naming it and echoing the hello's ``instance`` (a rejection stays
        in the status topic's history: a later vehicle of that name must not take it for its own); the run goes
        on waiting (startup_timeout_s)."""
        self.drop("rejected_hello")
        if self.rejected.get(vehicle) != reason:
            self.get_logger().warning(f"rejected a hello: {reason}")
        self.rejected[vehicle] = reason
        self._announce(state="rejected", vehicle=vehicle, instance=instance, reason=reason)

    def _plan(self, hello: dict) -> None:
        """The session of the run: the traffic's kinematics (a single vehicle at the speed of its hello), the
        windows, the static envelope of the AF."""
        scenario = self.scenario
        speed = None
        if scenario.traffic is None:
            speed = hello_speed_m_s(hello.get("vehicle"), hello.get("speed_m_s"))
        motions = self.crossing_model.motions(speed)
        plan = plan_traffic(scenario, motions)
        tyre_x = plan.tyre_x_m()[None]
        windows = crossing_windows(tyre_x, scenario.solver.window_steps, scenario.bridge.length_m)
        self.active = {
            "plan": plan, "windows": windows, "clock": MessageClock(plan.start_time_s, scenario.solver.time_step_s),
            "tyre_names": self.tyre_names,
            "committed": CommittedBatch(), "pending": deque(), "static": static_envelope(self.crossing_model, motions),
            "sensors": PointSensors.for_run(scenario, plan.own_step_count, plan.step_count,
                                            self.gravity_in_acceleration),
            "wall_start": None, "answered": False, "speed_m_s": speed,
        }
        self.session = BridgeSession(
            self.run_id, self.scenario_hash, BridgeHalf(self.crossing_model.bridge_system, 1, tyre_x), tyre_x,
            plan.tyre_speed_m_s(), [motion.name for motion in motions], plan.tyre_slices, windows,
            scenario.solver.tolerance, scenario.solver.max_iterations,
            on_commit=lambda window, start, stop, solution: self.active["committed"].add(
                (window, solution), stop - start + (window == 0)), window_parts=self.window_parts,
            deck_length_m=scenario.bridge.length_m, tyre_names=self.tyre_names)
        self.get_logger().info(f"run {self.run_id}: {plan.step_count} steps, {len(windows)} window(s), "
                               f"{len(motions)} vehicle(s)")

    def _lockstep_matched(self) -> bool:
        """Every vehicle's deflection topic has its subscriber and its loads topic its publisher."""
        return all(self.deflection_pubs[name].get_subscription_count() >= 1 and
                   self.loads_subs[name].get_publisher_count() >= 1 for name in self.vehicle_names)

    def _decide_wait(self, now: float) -> None:
        """Decide what to wait for; with -1 and no recorder seen, not before RECORDER_DISCOVERY_S after this node
        started (a recorder started just before it may not be discovered yet)."""
        if self.wait_for_subscribers < 0 and self.recorder_topics is None and now - self.created < RECORDER_DISCOVERY_S:
            return
        self.awaited, waiting = self._awaited_subscribers()
        self.get_logger().info(waiting)

    def _awaited_subscribers(self) -> tuple[list, str]:
        """The (publisher, subscriber count) pairs to wait for before the run starts, and a line saying so:
        wait_for_subscribers per sensor topic and one on /clock; with -1, one on each topic a running recorder
        announced, none without one."""
        streams = [(publisher, topic) for publisher, topic, _ in self.sensor_streams.values()]
        streams.append((self.clock_pub, self.conventions.clock.topic))
        if self.wait_for_subscribers >= 0:
            count = self.wait_for_subscribers
            awaited = [(p, count if p is not self.clock_pub else min(count, 1)) for p, _ in streams] if count else []
            return awaited, f"waiting for {count} subscriber(s) per stream" if count else "not waiting for subscribers"
        if self.recorder_topics is None:
            return [], "no recorder: not waiting"
        awaited = [(publisher, 1) for publisher, topic in streams if topic in self.recorder_topics]
        return awaited, f"waiting for the recorder's subscriptions ({len(awaited)} topics)"

    def _subscribers_ready(self) -> bool:
        """Every awaited publisher has its subscribers."""
        return all(publisher.get_subscription_count() >= count for publisher, count in self.awaited)

    # --- lockstep --------------------------------------------------------------------------------------
    def _start(self) -> None:
        self.lockstep_started = time.monotonic()
        self.state = "accepted"
        self._announce(recorder=self.recorder_topics is not None, window_steps=self.scenario.solver.window_steps,
                       speed_m_s=self.active["speed_m_s"],
                       tyre_names=self.active["tyre_names"], gravity_m_s2=GRAVITY_M_S2,
                       bridge_acceleration_includes_gravity=self.gravity_in_acceleration,
                       ground_truth=modal_ground_truth(self.model, self.points, self.bridge_model))
        self._send(self.session.start())

    def on_loads(self, vehicle: str, raw: bytes) -> None:
        session = self.session
        if session is None or session.state == "joining":
            return self.drop("unexpected_window_or_iteration")
        tyres = len(self.active["tyre_names"][vehicle])
        message, reason = decode_message(raw, vehicle, tyres, ("loads",))
        if message is None:
            return self.drop(reason)
        dropped = sum(session.dropped.values())
        outgoing = session.on_loads(message)
        if sum(session.dropped.values()) > dropped or not (outgoing or session.state == "running"):
            return None
        self.last_message = time.monotonic()
        self.active["answered"] = True
        self._send(outgoing)

    def _send(self, messages: list) -> None:
        """Publish the session's messages; the committed samples are published after a window's commit, while the
        vehicles compute the next window."""
        run = self.active
        for message in messages:
            names = run["tyre_names"][message.vehicle]
            self.deflection_pubs[message.vehicle].publish(encode_message(message, names, run["clock"]))
        self._publish_committed()
        if messages and isinstance(messages[-1], Finish):
            self._finish()

    def _publish_committed(self, force: bool = False) -> bool:
        """Publish committed samples: the windows not yet published once the batch is due
        (:class:`CommittedBatch`), or when ``force``d, or paced to the wall clock; at most
        :data:`PUBLISH_SLICE_STEPS` steps per call unless ``force``d, so that the lockstep's next message is
        handled between slices. Returns whether samples are still pending."""
        batch, pending = self.active["committed"], self.active["pending"]
        if batch.items and (force or batch.due() or self.real_time_factor > 0):
            for window, result in batch.take():
                start, stop = self.active["windows"][window]
                first = 0 if window == 0 else 1
                pending.append((np.arange(start + first, stop + 1), result.modal_states[0, first:],
                                result.modal_forces[0, first:]))
        budget = None if force else PUBLISH_SLICE_STEPS
        while pending and (budget is None or budget > 0):
            samples, states, forces = pending[0]
            count = samples.size if budget is None else min(samples.size, budget)
            self._publish_samples(samples[:count], states[:count], forces[:count])
            if count == samples.size:
                pending.popleft()
            else:
                pending[0] = (samples[count:], states[count:], forces[count:])
            if budget is not None:
                budget -= count
        return bool(pending)

    def _publish_samples(self, samples: np.ndarray, modal_states: np.ndarray, modal_forces: np.ndarray) -> None:
        """Committed samples at the sensor rate: every point's displacement, velocity and acceleration (noise
        added if configured), then /clock, sample by sample."""
        run = self.active
        self._heartbeat()
        response = point_response(self.model, modal_states, modal_forces, self.point_shapes)
        measured = run["sensors"].observe(samples, response)
        if measured.samples.size == 0:
            return
        times = run["clock"].stamp_ns(measured.samples)
        measured.check_finite(times[0] / 1e9)
        streams = []
        for key, values in measured.values.items():
            self._heartbeat()
            publisher, topic, serializer = self.sensor_streams[key]
            streams.append((publisher, topic, serializer.serialize(times, values)))
        streams.append((self.clock_pub, self.conventions.clock.topic, self.clock_serializer.serialize(times, [])))
        publish_samples(streams, self.published, lambda sample: self._pace(int(times[sample])))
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
        run = self.active
        now = time.monotonic()
        if run["wall_start"] is None:
            run["wall_start"] = now - time_ns / 1e9 / self.real_time_factor
        delay = run["wall_start"] + time_ns / 1e9 / self.real_time_factor - now
        if delay > 0:
            time.sleep(delay)
        self.last_message = time.monotonic()

    def _finish(self) -> None:
        self.lockstep_wall_s = time.monotonic() - self.lockstep_started
        self._publish_committed(force=True)
        self.state = "finished"
        self._announce(published=self.published, dropped=self._dropped(), statistics=self._statistics())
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
        statistics = self.session.statistics if self.session is not None else None
        return {"windows": statistics.windows if statistics else 0,
                "iterations": statistics.iterations if statistics else 0,
                "max_window_iterations": statistics.max_window_iterations if statistics else 0,
                "residual": statistics.max_residual if statistics else 0.0,
                "superseded": statistics.superseded if statistics else 0,
                "lockstep_wall_s": self.lockstep_wall_s}

    def summary(self) -> dict:
        run = self.active or {}
        points = point_maxima(self.points, run["static"], run["sensors"].max_deflection_m) if run else []
        return {"node": "bridge", "state": self.state, "run_id": self.run_id, "speed_m_s": run.get("speed_m_s"),
                "vehicles": self.vehicle_names, "points": points, "published": self.published,
                "dropped": self._dropped(), "statistics": self._statistics()}

    def _dropped(self) -> dict:
        """Lockstep messages not used: those the codec refused and those the session refused, by reason."""
        dropped = dict(self.dropped)
        for reason, count in (self.session.dropped if self.session is not None else {}).items():
            dropped[reason] = dropped.get(reason, 0) + count
        return dropped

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
        if self.state == "preparing" and self.awaited is not None and self._subscribers_ready() and \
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
        limit = self.step_timeout_s if self.active["answered"] else self.startup_timeout_s
        if now - self.last_message > limit:
            raise NodeFailure(
                f"lost the vehicle node of {', '.join(self.session.missing)}: no answer for {limit:g} s "
                f"(run {self.run_id}, window {self.session.window}, iteration {self.session.iteration})")
        return BUSY if self._publish_committed() else None

    def _linger(self, seconds: float = 0.3) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spin_executor.spin_once(timeout_sec=0.05)

    def interrupted(self, number: int) -> int:
        if self.active is not None:
            self._publish_committed(force=True)
        self.state = "interrupted"
        self._announce(reason=f"signal {number}", published=self.published, dropped=self._dropped())
        self.flush_publishers(self.flush_budget_s(2.0))
        write_summary(self.summary_path, self.summary())
        return super().interrupted(number)

    def failed(self, reason: str) -> int:
        if self.active is not None:
            self._publish_committed(force=True)
        self.state = "failed"
        self._announce(reason=reason, published=self.published, dropped=self._dropped())
        write_summary(self.summary_path, {**self.summary(), "reason": reason})
        self.flush_publishers(self.flush_budget_s(1.0))
        return 1


def main(args=None) -> int:
    return run_node(lambda: BridgeNode(), args, label="bridge_node")


if __name__ == "__main__":
    sys.exit(main())
