"""vehicle_node: the vehicle half of Figure 4 as a ROS 2 node, and the driver of the lockstep iteration.

It owns the vehicle and the road (``vehicle_sim``) and runs the same windowed coupler as ``vbi simulate``
(:class:`vbi.coupling.WindowedCoupler`), with a bridge endpoint that sends each window's tyre loads to the
bridge node and waits for the deflections. It publishes the committed samples of the vehicle's own streams, in
batches: body and axle accelerations (Imu) and tyre loads (JointState), decimated to ``sensors.sample_rate_hz``.
"""

from __future__ import annotations

if __name__ == "__main__":  # before the heavy imports: a signal during start-up is recorded, not a traceback
    from vbi_common.ros_env import catch_stop_signals

    catch_stop_signals()

import sys
import time
import uuid

import numpy as np
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from vbi.coupling import WindowedCoupler, crossing_windows, pipeline_part_steps
from vbi.ros.batch_serializer import BatchSerializer, CommittedBatch, publish_samples
from vbi.ros.common import NodeFailure, VbiNode, resolve_config_path, ros_qos, run_node, write_summary
from vbi.ros.lockstep import (
    RawJointState,
    WindowData,
    commit_message,
    decode_status,
    decode_window,
    encode_window,
    status_message,
)
from vbi.ros.parameters import declare_from_table
from vbi_common.conventions import LockstepKey, load_conventions
from vbi_common.crossing import check_time_step, crossing_step_count
from vbi_common.errors import InputError
from vbi_common.scenario import load_scenario, with_overrides
from vehicle_sim.crossing import prepare_crossings
from vehicle_sim.integrators import VehicleIntegrator
from vehicle_sim.models import vehicle_from_config
from vbi_common.conventions import GRAVITY_M_S2

#: The vehicle's Imu streams: (translation DOF, roll DOF, pitch DOF) by stream name.
STREAM_DOFS = {"body": ("z", "phi", "theta"), "front_axle": ("z1", "phi1", None), "rear_axle": ("z2", "phi2", None)}


class RosBridgeEndpoint:
    """The coupler's bridge endpoint over topics: each part of a window's loads is published as soon as the
    coupler has integrated it; ``receive`` spins until the bridge node's answer to that part is in. The bridge
    node solves concurrently (``concurrent``), so the coupler integrates the next iteration's parts ahead and both
    nodes stay busy; answers to parts integrated ahead of a converged iteration are ignored.

    Each iteration's last answer also carries the bridge's look-ahead: iteration 0 of the next window, solved as
    if this answer were committed. The request for iteration 1 of the next window (computed from that
    look-ahead) is therefore the commit of this one; only the last window is committed by a message of its own.
    Committed windows are handed to :meth:`defer` and published (in batches,
    :class:`~vbi.ros.batch_serializer.CommittedBatch`) while the bridge computes."""

    concurrent = True

    def __init__(self, node: VehicleNode):
        self.node = node
        self.window = 0
        self.sent: dict[int, int] = {}  # iteration of the current window -> parts sent
        self.answers: dict[int, list[WindowData]] = {}
        self.look_ahead: WindowData | None = None
        self.abandoned: tuple[int, int] | None = None  # (window, iteration): later iterations were integrated ahead
        self.committed = CommittedBatch()

    def defer(self, committed: tuple) -> None:
        """Keep a committed window (window, start, stop, response, deflection, rate) for the streams."""
        window, start, stop = committed[:3]
        self.committed.add(committed, stop - start + (window == 0))

    def run_deferred(self, force: bool = False) -> None:
        if self.committed.items and (force or self.committed.due()):
            started = time.monotonic()
            self.node.publish_streams(self.committed.take())
            self.node.stream_publish_s += time.monotonic() - started

    def send(self, window, iteration, part, start, tyre_x_m, tyre_loads_n):
        node = self.node
        if iteration == 0 and window > 0:
            return self._check_look_ahead(window, start, tyre_loads_n)
        if window != self.window:
            self.window, self.sent, self.answers = window, {}, {}
        key = LockstepKey(node.run_id, window, str(iteration), part)
        samples = tyre_x_m.shape[1]
        speeds = np.full((samples, tyre_x_m.shape[2]), node.plan.speed_m_s)
        node.request_pub.publish(encode_window(key, start * node.dt_ns, node.tyre_names, tyre_x_m[0], speeds,
                                                tyre_loads_n[0]))
        self.sent[iteration] = part + 1
        self.answers.setdefault(iteration, [])
        if part + 1 == len(node.coupler.parts(window)):
            self.run_deferred()

    def receive(self, window, iteration, part):
        node = self.node
        if iteration == 0 and window > 0:
            first, last = node.coupler.parts(window)[part]
            answer = self.look_ahead.rows(first, last + 1)
            return answer.position[None], answer.velocity[None]
        answers = self.answers[iteration]
        try:
            node.spin_until(lambda: len(answers) > part, node.step_timeout_s,
                            f"the bridge node's answer to window {window} iteration {iteration} part {part}",
                            progress=node.bridge_progress)
        except NodeFailure as failure:
            raise NodeFailure(f"lost the bridge node: {failure}") from None
        return answers[part].position[None], answers[part].velocity[None]

    def _check_look_ahead(self, window, start, tyre_loads_n):
        answer = self.look_ahead
        first = start - self.node.coupler.windows[window][0]
        rows = slice(first, first + tyre_loads_n.shape[1])
        if answer is None or not np.array_equal(answer.effort[rows], tyre_loads_n[0]):
            raise NodeFailure(f"the bridge node's look-ahead to window {window} is missing or was solved for other "
                              "loads than the committed ones (protocol mismatch)")

    def commit(self, window, iteration, start, stop):
        node = self.node
        self.abandoned = (window, iteration)
        if window == len(node.coupler.windows) - 1:
            node.request_pub.publish(commit_message(LockstepKey(node.run_id, window, "commit"), start * node.dt_ns,
                                                    start, stop))

    def on_response(self, raw: bytes) -> None:
        message = RawJointState.parse(raw)
        if message is None:
            return self.node.drop("malformed")
        key = LockstepKey.decode(message.frame_id)
        node = self.node
        if key is None:
            return node.drop("bad_key")
        if key.run_id != node.run_id:
            return node.drop("other_run")
        iteration = key.iteration
        if self.abandoned is not None and iteration is not None and key.window == self.abandoned[0] and \
                iteration > self.abandoned[1]:
            return None  # the answer to a part integrated ahead of the committed iteration
        answers = self.answers.get(iteration) if key.window == self.window else None
        if answers is None or key.part != len(answers) or key.part >= self.sent[iteration]:
            return node.drop("unexpected_window_or_iteration")
        windows = node.coupler.windows
        parts = node.coupler.parts(key.window)
        first, last = parts[key.part]
        samples = last - first + 1
        following = 0
        if key.part + 1 == len(parts) and key.window + 1 < len(windows):
            following = windows[key.window + 1][1] - windows[key.window + 1][0]
        data, reason = decode_window(message, samples + following, len(node.tyre_names))
        if data is None:
            return node.drop(reason)
        answers.append(data.rows(0, samples))
        if following:
            self.look_ahead = data.rows(samples - 1, samples + following)


class VehicleNode(VbiNode):
    label = "vehicle_node"

    def __init__(self):
        super().__init__("vehicle_node")
        scenario_path = declare_from_table(self, "vehicle_node", "scenario")
        speed = declare_from_table(self, "vehicle_node", "speed_m_s")
        road = declare_from_table(self, "vehicle_node", "road")
        seed = declare_from_table(self, "vehicle_node", "seed")
        window_steps = declare_from_table(self, "vehicle_node", "window_steps")
        parts = declare_from_table(self, "vehicle_node", "parts")
        min_part_steps = declare_from_table(self, "vehicle_node", "min_part_steps")
        self.run_id = declare_from_table(self, "vehicle_node", "run_id") or uuid.uuid4().hex[:12]
        self.step_timeout_s = declare_from_table(self, "vehicle_node", "step_timeout_s")
        self.hold_low_latency(declare_from_table(self, "vehicle_node", "low_latency"))
        self.startup_timeout_s = declare_from_table(self, "vehicle_node", "startup_timeout_s")
        method = declare_from_table(self, "vehicle_node", "integration_method")
        damping_scale = declare_from_table(self, "vehicle_node", "vehicle_damping_scale")
        self.real_time_factor = declare_from_table(self, "vehicle_node", "real_time_factor")
        self.summary_path = declare_from_table(self, "vehicle_node", "summary_path")
        self.wait_for_subscribers = declare_from_table(self, "vehicle_node", "wait_for_subscribers")
        if "/" in self.run_id:
            raise InputError(f"parameter run_id must not contain '/', got {self.run_id!r}")
        scenario = load_scenario(resolve_config_path(scenario_path))
        self.scenario_hash = scenario.content_hash()
        road_changes = {} if road == "scenario" else {"surface": road}
        if seed >= 0:
            road_changes["seed"] = seed
        solver = {} if window_steps < 0 else {"window_steps": window_steps}
        self.scenario = with_overrides(scenario, road=road_changes, solver=solver)
        self.vehicle = vehicle_from_config(self.scenario.vehicle, damping_scale)
        check_time_step(self.scenario.solver.time_step_s, [m.frequency_hz for m in self.vehicle.modal_analysis()],
                        "the vehicle")
        self.dt_ns = int(round(self.scenario.solver.time_step_s * 1e9))
        integrator = VehicleIntegrator(self.vehicle, self.scenario.solver.time_step_s, method)
        plans, self.half, self.tyre_x = prepare_crossings(
            self.scenario, integrator, np.array([speed]), [self.scenario.road.seed], self.scenario.road
        )
        self.plan = plans[0]
        self.own_steps = crossing_step_count(self.scenario, speed, self.vehicle.tyre_x_offsets_m)
        self.tyre_names = [tyre.name for tyre in self.vehicle.tyres]
        conventions = load_conventions()
        lockstep = conventions.lockstep
        qos = lambda spec: ros_qos(conventions.qos(spec))  # noqa: E731
        self.request_pub = self.create_publisher(JointState, lockstep.request.topic, qos(lockstep.request))
        self.status_pub = self.create_publisher(String, lockstep.status.topic, qos(lockstep.status))
        self.endpoint = RosBridgeEndpoint(self)
        self.response_sub = self.create_subscription(JointState, lockstep.response.topic, self.endpoint.on_response,
                                                     qos(lockstep.response), raw=True)
        self.create_subscription(String, lockstep.status.topic, self.on_status, qos(lockstep.status))
        self.stream_pubs = {}
        for name, dofs in STREAM_DOFS.items():
            if dofs[0] in self.vehicle.dof_names:
                spec = getattr(conventions.vehicle, name)
                template = Imu()
                template.header.frame_id = name
                template.orientation_covariance[0] = -1.0  # no orientation estimate
                serializer = BatchSerializer.for_template(
                    template, ["linear_acceleration.z", "angular_velocity.x", "angular_velocity.y"])
                self.stream_pubs[name] = (self.create_publisher(Imu, spec.topic, qos(spec)), spec.topic, serializer)
        spec = conventions.vehicle.tyre_loads
        template = JointState()
        template.header.frame_id = "deck"
        template.name = self.tyre_names
        tyres = len(self.tyre_names)
        template.position, template.velocity, template.effort = [0.0] * tyres, [0.0] * tyres, [0.0] * tyres
        fields = [f"{array}[{tyre}]" for array in ("position", "velocity", "effort") for tyre in range(tyres)]
        self.loads_pub = (self.create_publisher(JointState, spec.topic, qos(spec)), spec.topic,
                          BatchSerializer.for_template(template, fields))
        solver = self.scenario.solver
        windows = crossing_windows(self.tyre_x, solver.window_steps, self.scenario.bridge.length_m)
        self.part_steps = pipeline_part_steps(windows, parts, min_part_steps)
        self.coupler = WindowedCoupler(self.half, self.endpoint, self.tyre_x, solver.window_steps, solver.tolerance,
                                       solver.max_iterations, self.scenario.bridge.length_m, self.part_steps)
        self.bridge_state: dict | None = None
        self.recorder_topics: set[str] | None = None  # what a running recorder announced it records
        self.published: dict[str, int] = {}
        self.stream_publish_s = 0.0
        self.history = None
        self.contact_loss: dict | None = None
        self.state = "hello"

    def on_status(self, message: String) -> None:
        status = decode_status(message)
        if status is not None and status.get("node") == "recorder" and status.get("state") == "recording":
            self.recorder_topics = set(status.get("topics", []))
        if status is None or status.get("node") != "bridge":
            return
        if status.get("run_id") not in (None, self.run_id):
            return
        self.bridge_state = status

    def bridge_progress(self):
        """What the bridge node last reported: its state and how much it has published (see its heartbeat)."""
        status = self.bridge_state or {}
        return status.get("state"), status.get("progress")

    def _hello(self) -> None:
        vehicle, plan = self.vehicle, self.plan
        self.status_pub.publish(status_message(
            node="vehicle", state=self.state, run_id=self.run_id, scenario_hash=self.scenario_hash,
            speed_m_s=plan.speed_m_s, time_step_s=plan.time_step_s, step_count=plan.step_count,
            road=self.scenario.road.model_dump(mode="json"),
            own_step_count=self.own_steps, window_steps=self.scenario.solver.window_steps, part_steps=self.part_steps,
            tyre_names=self.tyre_names, tyre_y_m=plan.tyre_y_m.tolist(),
            tyre_x_offsets_m=vehicle.tyre_x_offsets_m.tolist(),
            static_tyre_loads_n=vehicle.static_tyre_loads_n.tolist(),
        ))

    def _bridge_is(self, *states: str) -> bool:
        status = self.bridge_state or {}
        if status.get("scenario_hash") not in (None, self.scenario_hash) or status.get("state") == "rejected":
            raise NodeFailure("the bridge node loaded a different scenario (hash mismatch)")
        if status.get("state") in ("failed", "interrupted"):
            raise NodeFailure(f"the bridge node {status['state']}: {status.get('reason', 'no reason given')}")
        return status.get("state") in states and status.get("run_id") == self.run_id

    def _matched(self) -> bool:
        return (
            self.request_pub.get_subscription_count() >= 1
            and self.response_sub.get_publisher_count() >= 1
            and self._bridge_is("accepted")
        )

    def _awaited_subscribers(self) -> tuple[list, str]:
        """The (publisher, subscriber count) pairs to wait for once the bridge accepted, and a line saying so:
        wait_for_subscribers per stream; with -1, one on each stream the recorder the bridge waited for announced,
        none without one."""
        streams = [(publisher, topic) for publisher, topic, _ in [*self.stream_pubs.values(), self.loads_pub]]
        if self.wait_for_subscribers >= 0:
            count = self.wait_for_subscribers
            awaited = [(publisher, count) for publisher, _ in streams] if count else []
            return awaited, f"waiting for {count} subscriber(s) per stream" if count else "not waiting for subscribers"
        if self.recorder_topics is None:
            return [], "no recorder: not waiting"
        awaited = [(publisher, 1) for publisher, topic in streams if topic in self.recorder_topics]
        return awaited, f"waiting for the recorder's subscriptions ({len(awaited)} topics)"

    def run(self) -> int:
        wall_start = time.monotonic()
        self._hello()
        self.spin_until(self._matched, self.startup_timeout_s, "the bridge node (handshake and matched endpoints)",
                        progress=self.bridge_progress)
        if self.wait_for_subscribers < 0 and self.bridge_state.get("recorder"):
            self.spin_until(lambda: self.recorder_topics is not None, self.startup_timeout_s,
                            "the status of the recorder the bridge node waited for")
        awaited, waiting = self._awaited_subscribers()
        self.get_logger().info(waiting)
        self.spin_until(lambda: all(p.get_subscription_count() >= count for p, count in awaited),
                        self.startup_timeout_s, "the stream subscribers")
        self.state = "running"
        started = time.monotonic()
        self.history = self.coupler.run(on_commit=lambda *committed: self.endpoint.defer(committed))
        self.endpoint.run_deferred(force=True)
        solve_wall_s = time.monotonic() - started
        self.request_pub.publish(commit_message(LockstepKey(self.run_id, len(self.coupler.windows), "finish"), 0, 0, 0))
        remaining = self.plan.step_count * self.plan.time_step_s / self.real_time_factor if self.real_time_factor else 0.0
        self.spin_until(lambda: self._bridge_is("finished"), self.step_timeout_s + remaining, "the bridge node to finish",
                        progress=self.bridge_progress)
        self.state = "finished"
        self.status_pub.publish(status_message(node="vehicle", state="finished", run_id=self.run_id,
                                               published=self.published, dropped=self.dropped))
        if not self.flush_publishers(self.flush_budget_s(self.step_timeout_s), skip=(self.request_pub,)):
            self.get_logger().warning("some subscribers did not acknowledge every sample before the timeout")
        summary = self.summary()
        write_summary(self.summary_path, {**summary, "solve_wall_s": solve_wall_s})
        self.get_logger().info(
            f"run {self.run_id} finished: {summary['windows']} window(s), {summary['iterations']} iterations, residual "
            f"{summary['residual']:.2e}, published {sum(self.published.values())} messages on {len(self.published)} "
            f"topics, wall time {time.monotonic() - wall_start:.1f} s (solve {solve_wall_s:.2f} s)")
        return 0

    def summary(self) -> dict:
        history = self.history
        return {
            "node": "vehicle", "state": self.state, "run_id": self.run_id, "speed_m_s": self.plan.speed_m_s,
            "iterations": history.iterations if history else None,
            "windows": history.windows if history else None,
            "max_window_iterations": history.max_window_iterations if history else None,
            "residual": history.max_residual if history else None,
            "published": self.published, "dropped": self.dropped, "stream_publish_s": self.stream_publish_s,
            "contact_loss": self.contact_loss,
        }

    def interrupted(self, number: int) -> int:
        self.endpoint.run_deferred(force=True)
        self.state = "interrupted"
        self.status_pub.publish(status_message(node="vehicle", state="interrupted", run_id=self.run_id,
                                               reason=f"signal {number}", published=self.published,
                                               dropped=self.dropped))
        self.flush_publishers(self.flush_budget_s(2.0), skip=(self.request_pub,))
        write_summary(self.summary_path, self.summary())
        return super().interrupted(number)

    def failed(self, reason: str) -> int:
        self.endpoint.run_deferred(force=True)
        self.state = "failed"
        self.status_pub.publish(status_message(node="vehicle", state="failed", run_id=self.run_id, reason=reason,
                                               published=self.published, dropped=self.dropped))
        write_summary(self.summary_path, {**self.summary(), "reason": reason})
        self.flush_publishers(self.flush_budget_s(1.0), skip=(self.request_pub,))
        return 1

    def _note_contact_loss(self, start: int, tyre_loads_n: np.ndarray) -> None:
        """Keep the first committed sample where a tyre load P = -N (positive upwards, eq 8) turns upward: the tyre
        has left the surface, which the linear model cannot represent."""
        upward = np.flatnonzero((tyre_loads_n > 0.0).any(axis=1))
        if self.contact_loss is None and upward.size:
            tyre = int(np.argmax(tyre_loads_n[upward[0]] > 0.0))
            self.contact_loss = {"tyre": self.tyre_names[tyre], "time_s": (start + int(upward[0])) * self.dt_ns / 1e9}

    def publish_streams(self, committed: list[tuple]) -> None:
        """Committed windows' samples at the sensor rate: Imu per body/axle, tyre loads with the contact
        displacement and velocity. ``committed``: (window, start, stop, response, deflection, rate) each."""
        parts = {"samples": [], "states": [], "accelerations": [], "contact": [], "contact_rate": [], "loads": []}
        for window, start, stop, response, deflection, rate in committed:
            self._note_contact_loss(start, response.tyre_loads_n[0])
            first = 0 if window == 0 else 1
            samples = np.arange(start + first, stop + 1)
            rows = first + np.flatnonzero((samples % self.scenario.sensor_decimation == 0) & (samples <= self.own_steps))
            parts["samples"].append(start + rows)
            parts["states"].append(response.states[0, rows])
            parts["accelerations"].append(response.accelerations[0, rows])
            parts["contact"].append(deflection[0, rows] + self.half.road_elevation_m[0, start + rows])
            parts["contact_rate"].append(rate[0, rows] + self.half.road_rate_m_s[0, start + rows])
            parts["loads"].append(-response.tyre_loads_n[0, rows])
        samples, states, accelerations, contact, contact_rate, loads = (np.concatenate(v) for v in parts.values())
        if samples.size == 0:
            return
        if not all(np.all(np.isfinite(values)) for values in (states, accelerations, contact, contact_rate, loads)):
            raise NodeFailure(f"non-finite vehicle response from sample {samples[0]}; nothing of it was published")
        times = samples * self.dt_ns
        n, names = self.vehicle.dof_count, self.vehicle.dof_names
        zeros = np.zeros(samples.size)
        streams = []
        for name, (publisher, topic, serializer) in self.stream_pubs.items():
            heave, roll, pitch = STREAM_DOFS[name]
            values = np.column_stack([
                accelerations[:, names.index(heave)] + GRAVITY_M_S2,
                states[:, n + names.index(roll)] if roll in names else zeros,
                states[:, n + names.index(pitch)] if pitch in names else zeros,
            ])
            streams.append((publisher, topic, serializer.serialize(times, values)))
        publisher, topic, serializer = self.loads_pub
        streams.append((publisher, topic, serializer.serialize(times, np.hstack([contact, contact_rate, loads]))))
        publish_samples(streams, self.published)


def main(args=None) -> int:
    return run_node(lambda: VehicleNode(), args, label="vehicle_node")


if __name__ == "__main__":
    sys.exit(main())
