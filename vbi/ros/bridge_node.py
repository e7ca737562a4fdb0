"""bridge_node: the bridge half of Figure 4 as a ROS 2 node, the clock master and the virtual sensors.

It owns the deck's modal model (``bridge_sim``). After the vehicle node's hello (same scenario hash) it answers
every lockstep request (tyre loads and positions for a window) with the deflection and its rate under each tyre,
followed by the look-ahead of the next window (:mod:`vbi.ros.lockstep`); when a window is committed (by the
request for the next window's iteration 1, or by an explicit commit for the last one) it advances its modal
state and publishes the committed samples, in batches: ``/clock`` and, per sensor point, displacement
(Vector3Stamped), velocity (TwistStamped) and acceleration (Imu), decimated to ``sensors.sample_rate_hz``. Only
committed data is ever published.
"""

from __future__ import annotations

if __name__ == "__main__":  # before the heavy imports: a signal during start-up is recorded, not a traceback
    from vbi_common.ros_env import catch_stop_signals

    catch_stop_signals()

import sys
import time

import numpy as np
from geometry_msgs.msg import TwistStamped, Vector3Stamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from bridge_sim.modal import bridge_modal_model
from bridge_sim.response import BridgeHalf, BridgeSystem, BridgeWindow, point_response, static_deflection_envelope
from vbi.coupling import crossing_windows, part_bounds
from vbi.ground_truth import modal_ground_truth
from vbi.ros.batch_serializer import BatchSerializer, CommittedBatch, publish_samples
from vbi.ros.common import (
    NodeFailure,
    NodeInterrupted,
    VbiNode,
    resolve_config_path,
    ros_qos,
    run_node,
    stop_requested,
    write_summary,
)
from vbi.ros.lockstep import (
    RawJointState,
    decode_commit,
    decode_status,
    decode_window,
    encode_window,
    status_message,
)
from vbi.ros.parameters import declare_from_table
from vbi_common.conventions import SENSOR_QUANTITIES, LockstepKey, load_conventions
from vbi_common.crossing import check_time_step, plan_crossing
from vbi_common.node_parameters import check_suite_points
from vbi_common.scenario import load_scenario
from vbi_common.conventions import GRAVITY_M_S2


#: Message type and varying field of each sensor quantity (vertical, z up).
#: With wait_for_subscribers -1, how long after its start the node looks for a recorder's status before it
#: concludes there is none (discovery on this machine takes up to ~2 s).
RECORDER_DISCOVERY_S = 3.0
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
        self.gravity_in_acceleration = declare_from_table(self, "bridge_node", "accelerometer_includes_gravity")
        self.summary_path = declare_from_table(self, "bridge_node", "summary_path")
        self.expected_run_id = declare_from_table(self, "bridge_node", "run_id")
        self.scenario = load_scenario(resolve_config_path(self.scenario_path))
        check_suite_points(len(self.scenario.sensor_points), self.scenario_path)
        self.scenario_hash = self.scenario.content_hash()
        self.model = bridge_modal_model(self.scenario.bridge, self.bridge_model)
        check_time_step(self.scenario.solver.time_step_s, self.model.modal_frequencies_hz, "the bridge")
        self.points = self.scenario.sensor_points
        self.point_shapes = self.model.shapes([p.x_m for p in self.points], [p.y_m for p in self.points])
        self.conventions = load_conventions()
        lockstep = self.conventions.lockstep
        qos = lambda spec: ros_qos(self.conventions.qos(spec))  # noqa: E731
        self.response_pub = self.create_publisher(JointState, lockstep.response.topic, qos(lockstep.response))
        self.status_pub = self.create_publisher(String, lockstep.status.topic, qos(lockstep.status))
        self.create_subscription(JointState, lockstep.request.topic, self.on_request, qos(lockstep.request), raw=True)
        self.create_subscription(String, lockstep.status.topic, self.on_status, qos(lockstep.status))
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
        self.awaited: list = []  # (publisher, subscribers) to wait for before accepting the run
        self.active = None
        self.state = "waiting"
        self.done = False
        self.created = self.last_message = self.last_heartbeat = time.monotonic()
        self.heartbeats = 0
        self._announce()

    # --- handshake -------------------------------------------------------------------------------------
    def _announce(self, **extra) -> None:
        self.status_pub.publish(status_message(node="bridge", state=self.state, scenario_hash=self.scenario_hash, **extra))

    def on_status(self, message: String) -> None:
        status = decode_status(message)
        if status is not None and status.get("node") == "recorder" and status.get("state") == "recording":
            if self.recorder_topics is None:
                self.get_logger().info(f"a recorder records {len(status.get('topics', []))} topics")
            self.recorder_topics = set(status.get("topics", []))
        if status is None or status.get("node") != "vehicle":
            return
        if self.active is not None and status.get("run_id") == self.active["run_id"] and \
                status.get("state") in ("failed", "interrupted"):
            raise NodeFailure(f"the vehicle node {status['state']}: {status.get('reason', 'no reason given')}")
        if status.get("state") != "hello":
            return
        if self.expected_run_id and status.get("run_id") != self.expected_run_id:
            return self.drop("other_run")
        if self.active is not None:
            if status.get("run_id") != self.active["run_id"]:
                self.drop("other_run")
            return
        if status.get("scenario_hash") != self.scenario_hash:
            self.state = "rejected"
            self._announce(run_id=status.get("run_id"), reason="scenario hash differs: the two nodes loaded different scenarios")
            raise NodeFailure("the vehicle node loaded a different scenario (hash mismatch)")
        self._start_run(status)

    def _start_run(self, hello: dict) -> None:
        tyre_y = np.asarray(hello["tyre_y_m"], dtype=float)
        dt = self.scenario.solver.time_step_s
        system = BridgeSystem(self.model, dt, tyre_y)
        steps = int(hello["step_count"])
        tyre_x_offsets = np.asarray(hello["tyre_x_offsets_m"], dtype=float)
        speed = float(hello["speed_m_s"])
        expected_x = plan_crossing(self.scenario, speed, tyre_x_offsets, tyre_y, steps).tyre_x_m()[None]
        static = static_deflection_envelope(
            self.model, self.point_shapes, tyre_x_offsets, tyre_y,
            np.asarray(hello["static_tyre_loads_n"]),
        )
        decimation = self.scenario.sensor_decimation
        published_samples = steps // decimation + 1
        windows = crossing_windows(expected_x, int(hello["window_steps"]), self.scenario.bridge.length_m)
        part_steps = int(hello["part_steps"])
        touching = ((expected_x[0] >= 0.0) & (expected_x[0] <= self.model.length_m)).any(axis=1)
        on_deck = np.concatenate([[0], np.cumsum(touching)])  # on_deck[k]: samples before k with a tyre on deck
        self.active = {
            "run_id": hello["run_id"],
            "tyres": len(hello["tyre_names"]),
            "tyre_names": list(hello["tyre_names"]),
            "speed_m_s": speed,
            "own_steps": int(hello["own_step_count"]),
            "windows": windows,
            "parts": [part_bounds(stop - start + 1, part_steps) for start, stop in windows],
            # whether a tyre touches the deck in window w + 1 after its first sample (w's look-ahead)
            "look_ahead_on_deck": [bool(on_deck[end + 1] > on_deck[first + 1]) for first, end in windows[1:]],
            "half": BridgeHalf(system, 1, expected_x),
            "expected_x": expected_x,
            "answered": None,
            "solutions": {},  # iteration -> answered parts, of the uncommitted window
            "idle": True,  # the last answer ended an iteration
            "next_window": 0,
            "committed": CommittedBatch(),
            "static": static,
            "max_down": np.full(len(self.points), -np.inf),
            "noise": self._noise(published_samples),
            "wall_start": None,
            "dt_ns": int(round(dt * 1e9)),
        }
        self.state = "preparing"
        self.get_logger().info(f"run {hello['run_id']}: {steps} steps, {len(self.active['windows'])} window(s)")
        self.awaited = None  # decided in the main loop (_decide_wait)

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

    def _noise(self, count: int) -> dict:
        noise = self.scenario.sensors.noise
        if noise is None:
            return {}
        sigma_scale = np.sqrt(self.scenario.sensors.sample_rate_hz / 2.0)
        series = {}
        for point in self.points:
            for index, quantity in enumerate(SENSOR_QUANTITIES):
                spec = getattr(noise, quantity)
                generator = np.random.default_rng([noise.seed, point.id, index])
                series[(point.id, quantity)] = spec.bias + spec.density * sigma_scale * generator.standard_normal(count)
        return series

    # --- lockstep --------------------------------------------------------------------------------------
    def on_request(self, raw: bytes) -> None:
        message = RawJointState.parse(raw)
        if message is None:
            return self.drop("malformed")
        key = LockstepKey.decode(message.frame_id)
        run = self.active
        if key is None:
            return self.drop("bad_key")
        if run is None or key.run_id != run["run_id"]:
            return self.drop("other_run")
        self.last_message = time.monotonic()
        if key.step == "commit":
            return self._explicit_commit(message, key)
        if key.step == "finish":
            return self._finish()
        if key.iteration is None:
            return self.drop("unexpected_window_or_iteration")
        commits = self._commits(key)
        if not (commits or self._accepts(key)):
            return self.drop("unexpected_window_or_iteration")
        parts = run["parts"][key.window]
        start, stop = run["windows"][key.window]
        first, last = parts[key.part]
        data, reason = decode_window(message, last - first + 1, run["tyres"])
        if data is None:
            return self.drop(reason)
        if commits:
            self._commit(key.window - 1)
        solutions = run["solutions"]
        if key.part == 0:
            run["solutions"] = solutions = {kept: parts for kept, parts in solutions.items() if kept == key.iteration - 1}
            solutions[key.iteration] = []
        done = solutions[key.iteration]
        initial = done[-1].final_state if done else None
        final = key.part + 1 == len(parts)
        if final:
            result, deflection, rate, answered_loads = self._solve_with_look_ahead(key.window, start + first, stop, data,
                                                                                   initial)
        else:
            result = run["half"].solve(data.position[None], data.velocity[None], data.effort[None], start + first,
                                       initial_state=initial)
            deflection, rate, answered_loads = result.deflection_m[0], result.deflection_rate_m_s[0], data.effort
        self.response_pub.publish(encode_window(key, (start + first) * run["dt_ns"], run["tyre_names"], deflection,
                                                 rate, answered_loads))
        done.append(result.window(0, last - first + 1))
        run["answered"], run["idle"] = (key.window, key.iteration, key.part), final
        if final:
            self._publish_committed()
        self.last_message = time.monotonic()

    def _complete_iteration(self) -> int | None:
        """The newest iteration >= 1 of the uncommitted window whose every part is answered: the one the vehicle
        commits (iterations after it were integrated ahead and are incomplete)."""
        run = self.active
        count = len(run["parts"][run["next_window"]]) if run["next_window"] < len(run["windows"]) else 0
        complete = [iteration for iteration, done in run["solutions"].items() if iteration >= 1 and len(done) == count]
        return max(complete, default=None)

    def _commits(self, key: LockstepKey) -> bool:
        """Whether ``key`` is part 0 of iteration 1 of the next window, which commits the current one."""
        run = self.active
        window = run["next_window"]
        return (key.window, key.iteration, key.part) == (window + 1, 1, 0) and window + 1 < len(run["windows"]) and \
            self._complete_iteration() is not None

    def _accepts(self, key: LockstepKey) -> bool:
        """Whether ``key`` is the next part of a live iteration of the uncommitted window: parts come in order, and
        part k of iteration i only after part k of iteration i - 1 was answered (the vehicle integrated it from
        that answer; iteration 0 of a later window is the previous window's look-ahead)."""
        run = self.active
        window, iteration, part = key.window, key.iteration, key.part
        if window != run["next_window"] or window >= len(run["windows"]):
            return False
        solutions = run["solutions"]
        if part != len(solutions.get(iteration, [])) or part >= len(run["parts"][window]):
            return False
        if solutions and iteration < max(solutions):
            return False
        if iteration == 0:
            return window == 0
        previous = solutions.get(iteration - 1)
        return len(previous) > part if previous is not None else (iteration == 1 and window > 0)

    def _solve_with_look_ahead(self, window: int, start: int, stop: int, data, initial_state):
        """The window's answer and, unless it is the last window, the look-ahead: iteration 0 of the next window
        as if this answer were committed, i.e. with the loads held at this window's last sample (what the vehicle
        would send) and the crossing plan's tyre positions. Both in one solve over the two windows (the hold
        makes the load piecewise linear across them); when no tyre touches the deck in the next window (the
        free-vibration tail) the look-ahead's deflections under the tyres are zero and only this window is
        solved. It travels with the answer, so a window that converges at its first iteration costs one round
        trip; it is never committed (a window commits an iteration >= 1). ``data`` is the iteration's last part
        (samples start..stop), solved from ``initial_state`` (the previous part's end; None: the committed state).
        Returns the solution and the answer's deflection, rate and loads rows (the part's samples, then the
        look-ahead's after the shared one)."""
        run = self.active
        loads, speeds, tyre_x = data.effort, data.velocity, data.position
        if window + 1 == len(run["windows"]):
            result = run["half"].solve(tyre_x[None], speeds[None], loads[None], start, initial_state=initial_state)
            return result, result.deflection_m[0], result.deflection_rate_m_s[0], loads
        end = run["windows"][window + 1][1]
        extra = end - stop
        loads = np.concatenate([loads, np.repeat(loads[-1:], extra, axis=0)])
        if not run["look_ahead_on_deck"][window]:
            result = run["half"].solve(tyre_x[None], speeds[None], data.effort[None], start, initial_state=initial_state)
            idle = np.zeros((extra, run["tyres"]))
            return (result, np.concatenate([result.deflection_m[0], idle]),
                    np.concatenate([result.deflection_rate_m_s[0], idle]), loads)
        speeds = np.concatenate([speeds, np.full((extra, run["tyres"]), run["speed_m_s"])])
        tyre_x = np.concatenate([tyre_x, run["expected_x"][0, stop + 1 : end + 1]])
        result = run["half"].solve(tyre_x[None], speeds[None], loads[None], start, initial_state=initial_state)
        return result, result.deflection_m[0], result.deflection_rate_m_s[0], loads

    def _commit(self, window: int) -> None:
        """Accept the complete iteration of ``window``: advance the modal state, queue its samples for the streams."""
        run = self.active
        solution = BridgeWindow.joined(run["solutions"][self._complete_iteration()])
        run["half"].commit(solution)
        start, stop = run["windows"][window]
        run["committed"].add((window, solution), stop - start + (window == 0))
        run["next_window"] = window + 1
        run["solutions"] = {}  # the next window's iteration 0 was answered with this one (the look-ahead)

    def _explicit_commit(self, message: RawJointState, key: LockstepKey) -> None:
        run = self.active
        _, bounds = decode_commit(message)
        if run["next_window"] != key.window or self._complete_iteration() is None:
            return self.drop("unexpected_window_or_iteration")
        if bounds != run["windows"][key.window]:
            return self.drop("wrong_size")
        self._commit(key.window)
        self._publish_committed(force=run["next_window"] == len(run["windows"]))

    def _publish_committed(self, force: bool = False) -> None:
        """Publish the committed windows not yet published once the batch is due (:class:`CommittedBatch`), or when
        ``force``d, or paced to the wall clock. Called after each answer, so that the streams are written while the
        vehicle computes, and from the main loop, for the batch's age limit."""
        batch = self.active["committed"]
        if not batch.items or not (force or batch.due() or self.real_time_factor > 0):
            return
        run = self.active
        samples, states, forces = [], [], []
        for window, result in batch.take():
            start, stop = run["windows"][window]
            first = 0 if window == 0 else 1
            samples.append(np.arange(start + first, stop + 1))
            states.append(result.modal_states[0, first:])
            forces.append(result.modal_forces[0, first:])
        self._publish_samples(np.concatenate(samples), np.concatenate(states), np.concatenate(forces))

    def _publish_samples(self, samples: np.ndarray, modal_states: np.ndarray, modal_forces: np.ndarray) -> None:
        """Committed samples at the sensor rate: every point's displacement, velocity and acceleration (noise
        added if configured), then /clock, sample by sample."""
        run = self.active
        self._heartbeat()
        response = point_response(self.model, modal_states, modal_forces, self.point_shapes)
        own = samples <= run["own_steps"]
        if np.any(own):
            run["max_down"] = np.maximum(run["max_down"], np.max(-response.displacement_m[own], axis=0))
        decimation = self.scenario.sensor_decimation
        chosen = own & (samples % decimation == 0)
        if not np.any(chosen):
            return
        rows = np.flatnonzero(chosen)
        times = samples[chosen] * run["dt_ns"]
        index = samples[chosen] // decimation
        gravity = GRAVITY_M_S2 if self.gravity_in_acceleration else 0.0
        series = {"displacement": response.displacement_m[rows], "velocity": response.velocity_m_s[rows],
                  "acceleration": response.acceleration_m_s2[rows]}
        streams = []
        for column, point in enumerate(self.points):
            for quantity in SENSOR_QUANTITIES:
                values = series[quantity][:, column]
                noise = run["noise"].get((point.id, quantity))
                if noise is not None:
                    values = values + noise[index]
                if quantity == "acceleration":
                    values = values + gravity
                self._heartbeat()
                if not np.all(np.isfinite(values)):
                    raise NodeFailure(f"non-finite {quantity} at point {point.id} from t = {times[0] / 1e9:g} s; "
                                      "nothing of it was published")
                publisher, topic, serializer = self.sensor_streams[(point.id, quantity)]
                streams.append((publisher, topic, serializer.serialize(times, values)))
        streams.append((self.clock_pub, self.conventions.clock.topic, self.clock_serializer.serialize(times, [])))
        publish_samples(streams, self.published, lambda sample: self._pace(int(times[sample])))
        self.last_message = time.monotonic()

    def _heartbeat(self) -> None:
        """While preparing and publishing committed samples for long (many topics, slow subscribers), say so every
        0.5 s on the status topic with a growing count: the peers' waits restart on progress instead of timing
        out."""
        now = time.monotonic()
        if now - self.last_heartbeat < 0.5:
            return
        self.last_heartbeat = now
        self.heartbeats += 1
        self._announce(run_id=self.active["run_id"], progress=self.heartbeats)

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
        run = self.active
        if run["next_window"] != len(run["windows"]):
            return self.drop("unexpected_window_or_iteration")
        self.state = "finished"
        self._announce(run_id=run["run_id"], published=self.published, dropped=self.dropped)
        if not self.flush_publishers(self.flush_budget_s(self.step_timeout_s)):
            self.get_logger().warning("some subscribers did not acknowledge every sample before the timeout")
        summary = self.summary()
        write_summary(self.summary_path, summary)
        self.get_logger().info("\n".join([
            f"run {run['run_id']} finished: published {sum(self.published.values())} messages on "
            f"{len(self.published)} topics", *points_table(summary["points"])]))
        self.done = True

    def summary(self) -> dict:
        run = self.active or {}
        points = []
        if run:
            for index, point in enumerate(self.points):
                static, dynamic = float(run["static"][index]), float(run["max_down"][index])
                points.append({"id": point.id, "x_m": point.x_m, "y_m": point.y_m, "max_static_deflection_m": static,
                               "max_dynamic_deflection_m": dynamic, "amplification_factor": dynamic / static})
        return {"node": "bridge", "state": self.state, "run_id": run.get("run_id"), "speed_m_s": run.get("speed_m_s"),
                "points": points, "published": self.published, "dropped": self.dropped}

    # --- main loop -------------------------------------------------------------------------------------
    def run(self) -> int:
        started = time.monotonic()
        next_log = started + 2.0
        while not self.done:
            self.spin_executor.spin_once(timeout_sec=0.05)
            if stop_requested():
                raise NodeInterrupted(f"signal {stop_requested()}")
            now = time.monotonic()
            if self.state in ("waiting", "preparing") and now > next_log:
                waited = "the vehicle node" if self.state == "waiting" else "the recorder's subscriptions"
                self.get_logger().info(f"waiting for {waited}")
                next_log = now + 5.0
            if self.state == "preparing" and self.awaited is None:
                self._decide_wait(now)
            if self.state == "preparing" and self.awaited is not None and self._subscribers_ready():
                self.state = "accepted"
                self.last_message = now
                self._announce(run_id=self.active["run_id"], recorder=self.recorder_topics is not None,
                               ground_truth=modal_ground_truth(self.model, self.points, self.bridge_model))
            if self.state in ("waiting", "preparing") and now - started > self.startup_timeout_s:
                waited = "vehicle node" if self.state == "waiting" else "subscriber on every awaited stream"
                raise NodeFailure(f"no {waited} within startup_timeout_s = {self.startup_timeout_s:g} s")
            if self.active is not None and self.active["idle"]:
                self._publish_committed()
            started_run = self.active is not None and self.active["answered"] is not None
            limit = self.step_timeout_s if started_run else self.startup_timeout_s
            if self.state == "accepted" and now - self.last_message > limit:
                raise NodeFailure(
                    f"lost the vehicle node: no lockstep message for {limit:g} s "
                    f"(run {self.active['run_id']}, window {self.active['next_window']})"
                )
        self._linger()
        return 0

    def _linger(self, seconds: float = 0.3) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spin_executor.spin_once(timeout_sec=0.05)

    def interrupted(self, number: int) -> int:
        if self.active is not None:
            self._publish_committed(force=True)
        self.state = "interrupted"
        self._announce(run_id=(self.active or {}).get("run_id"), reason=f"signal {number}",
                       published=self.published, dropped=self.dropped)
        self.flush_publishers(self.flush_budget_s(2.0))
        write_summary(self.summary_path, self.summary())
        return super().interrupted(number)

    def failed(self, reason: str) -> int:
        if self.active is not None:
            self._publish_committed(force=True)
        self.state = "failed"
        self._announce(run_id=(self.active or {}).get("run_id"), reason=reason, published=self.published,
                       dropped=self.dropped)
        write_summary(self.summary_path, {**self.summary(), "reason": reason})
        self.flush_publishers(self.flush_budget_s(1.0))
        return 1


def points_table(points: list[dict]) -> list[str]:
    """The per-point lines of a summary, as ``vbi run`` prints them: static and dynamic maxima (mm, down), AF."""
    lines = [f"{'point':>5}  {'x_m':>7}  {'y_m':>6}  {'static_mm':>9}  {'dynamic_mm':>10}  {'AF':>7}"]
    for point in points:
        lines.append(f"{point['id']:>5}  {point['x_m']:>7.2f}  {point['y_m']:>6.2f}  "
                     f"{1e3 * point['max_static_deflection_m']:>9.4f}  {1e3 * point['max_dynamic_deflection_m']:>10.4f}  "
                     f"{point['amplification_factor']:>7.4f}")
    return lines


def main(args=None) -> int:
    return run_node(lambda: BridgeNode(), args, label="bridge_node")


if __name__ == "__main__":
    sys.exit(main())
