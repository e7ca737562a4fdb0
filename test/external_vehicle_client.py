"""A vehicle written from docs/protocol.md only (rclpy, std_msgs, sensor_msgs, numpy, scipy): constant tyre loads, or
a sprung mass (--mass-kg > 0: a quarter car integrated exactly for a contact input linear between samples) on the
road the bridge publishes. It answers every deflection with its tyre loads (N, positive up) and tyre positions;
exit 0 on finish, 1 on failure, timeout or a signal (after its `interrupted` status); --output: the committed
tyre loads (samples x tyres, .npy)."""

import argparse
import json
import signal
import sys
import time
import uuid
from collections import Counter

import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from scipy.linalg import expm
from sensor_msgs.msg import JointState
from std_msgs.msg import String

G_M_S2 = 9.81  # the project's g (msg_config/vehicles/README.md)
STATUS = "/vbi/lockstep/status"
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)


class Dynamics:
    """m z'' = k (u - z) + c (u' - z') (z up from static equilibrium), P = -(m g + k (u - z) + c (u' - z')); without a
    mass the loads are constant. x' = A x + B w, w = [u, u'], stepped by the first-order-hold exact solution."""

    def __init__(self, args, dt):
        self.loads_n, self.mass = args.loads_n, args.mass_kg
        if self.mass > 0:
            m, k, c = args.mass_kg, args.stiffness_n_m, args.damping_n_s_m
            a, b = np.array([[0.0, 1.0], [-k / m, -c / m]]), np.array([[0.0, 0.0], [k / m, c / m]])
            self.c, self.d, self.c_over_k = np.array([[-k, -c]]), np.array([[k, c]]), c / k
            augmented = np.zeros((6, 6))
            augmented[:2, :2], augmented[:2, 2:4], augmented[2:4, 4:] = a * dt, b * dt, np.eye(2)
            exponential = expm(augmented)
            self.phi, self.gamma1, self.gamma2 = exponential[:2, :2], exponential[:2, 2:4], exponential[:2, 4:]

    def at_rest(self, u, rate):
        """The state at rest under a contact input held constant: k z = k u + c u', z' = 0."""
        return np.zeros(2) if self.mass <= 0 else np.array([u[0] + self.c_over_k * rate[0], 0.0])

    def run(self, state, u, rate):
        """States' last row and loads (samples, tyres) from ``state`` at the first sample under contact input."""
        if self.mass <= 0:
            return state, np.tile(self.loads_n, (len(u), 1))
        w, states = np.hstack([u, rate]), [state]
        for j in range(len(w) - 1):
            states.append(self.phi @ states[-1] + self.gamma1 @ w[j] + self.gamma2 @ (w[j + 1] - w[j]))
        states = np.array(states)
        return states[-1], -(self.mass * G_M_S2 + states @ self.c.T + w @ self.d.T)


class ExternalVehicle(Node):
    def __init__(self, args):
        super().__init__(f"external_vehicle_{args.vehicle}")
        self.args, self.name, self.tyres = args, args.vehicle, args.tyres.split(",")
        one_tyre = len(self.tyres) == 1 or args.mass_kg <= 0
        if not len(self.tyres) == args.loads_n.size == args.x_offsets_m.size or not one_tyre:
            raise SystemExit("--tyres, --loads-n, --x-offsets-m: one value per tyre (a sprung mass has one tyre)")
        self.run_id, self.status, self.road, self.ready, self.joined, self.result = None, None, None, False, False, None
        self.published, self.dropped, self.seen, self.early_road = Counter(), Counter(), set(), None
        self.recorder = self.recorded = False  # a recorder runs (the bridge says so); it has this vehicle's end
        base, self.loads_topic = f"/vbi/lockstep/{self.name}", f"/vbi/lockstep/{self.name}/loads"
        self.status_pub = self.create_publisher(String, STATUS, STATUS_QOS)
        self.loads_pub = self.create_publisher(JointState, self.loads_topic, LOCKSTEP_QOS)
        self.create_subscription(JointState, base + "/deflection", self.on_lockstep, LOCKSTEP_QOS)
        self.create_subscription(JointState, base + "/road", self.on_road, STATUS_QOS)
        self.create_subscription(String, STATUS, self.on_status, STATUS_QOS)
        self.create_timer(0.5, self.on_timer)
        self.heard, self.instance = time.monotonic(), uuid.uuid4().hex  # a rejection echoes our instance

    def say(self, **fields):
        status = {"node": "vehicle", "vehicle": self.name, "run_id": self.run_id, **fields}
        self.status_pub.publish(String(data=json.dumps(status)))

    def end(self, state, reason=""):
        if self.result is None:
            self.result = state
            self.say(state=state, published=dict(self.published), dropped=dict(self.dropped), reason=reason)
            if state == "finished" and self.args.output:
                np.save(self.args.output, self.committed_loads)
            print(json.dumps({"state": state, "reason": reason, "dropped": dict(self.dropped)}), flush=True)

    def on_timer(self):
        if self.result is None and time.monotonic() - self.heard > self.args.timeout_s:
            self.end("failed", f"the bridge was silent for {self.args.timeout_s:g} s")
        elif self.result is None and self.run_id is not None and not self.joined:  # until listed in "joined"
            hello = {"state": "hello", "tyre_names": self.tyres, "speed_m_s": self.args.speed_m_s,
                     "instance": self.instance}
            self.say(**hello, **({"initial_loads_n": self.initial_loads.tolist()} if self.ready else {}))

    def on_status(self, message):
        try:
            status = json.loads(message.data)
            node, state, run_id = status["node"], status["state"], status.get("run_id")
            if node == "bridge" and self.run_id is None and state == "waiting" and self.args.run_id in ("", run_id) \
                    and self.name in status["vehicles"]:  # the bridge's run
                self.run_id = run_id
                if self.early_road is not None:
                    self.on_road(self.early_road)
                self.on_timer()  # the first hello: a plan request
        except (ValueError, KeyError, TypeError, AttributeError):
            self.dropped["malformed"] += 1
            return
        self.recorded = self.recorded or node == "recorder" and f"vehicle/{self.name}" in status.get("ended", [])
        if node != "bridge" or self.result is not None or self.run_id is None or run_id != self.run_id:
            return
        self.heard, self.recorder = time.monotonic(), self.recorder or status.get("recorder") is True
        if state == "rejected" and status.get("instance") == self.instance:
            return self.end("failed", f"the bridge rejected this vehicle: {status.get('reason', '')}")
        if state in ("failed", "interrupted"):
            return self.end("failed", f"the bridge {state}: {status.get('reason', '')}")
        if state != "rejected":
            self.joined = self.joined or self.name in status.get("joined", [])
            if self.status is None and "road" in status:
                self.status = status
                self.prepare()

    def on_road(self, message):
        if self.run_id is None:  # the latched road can come before the bridge's status that names the run
            self.early_road = message
        elif self.road is None and message.header.frame_id == self.run_id and list(message.name) == self.tyres:
            count = len(self.tyres)
            self.road = [np.asarray(a, dtype=float).reshape(-1, count) for a in (message.effort, message.position,
                                                                                 message.velocity)]
            self.prepare()

    def prepare(self):
        """With the plan and the road: kinematics, road input from the approach's first sample, the state and the
        loads at sample 0."""
        if self.status is None or self.road is None:
            return
        status, (x_stations, elevation, slope) = self.status, self.road
        (me,) = [vehicle for vehicle in status["traffic"] if vehicle["name"] == self.name]
        self.dt, self.approach, steps = status["time_step_s"], me["approach_steps"], status["step_count"]
        k = np.arange(-self.approach, steps + 1)
        offsets, forward = self.args.x_offsets_m, me["direction"] == "+x"
        t = status["start_time_s"] + k * self.dt
        s = me["speed_m_s"] * (t - me["entry_time_s"])[:, None] - offsets.max() + offsets
        self.x, self.dx_dt = (s if forward else status["deck_length_m"] - s), me["speed_m_s"] * (1 if forward else -1)
        columns = range(len(self.tyres))
        self.r = np.column_stack([np.interp(self.x[:, i], x_stations[:, i], elevation[:, i], 0, 0) for i in columns])
        self.r_rate = self.dx_dt * np.column_stack([np.interp(self.x[:, i], x_stations[:, i], slope[:, i], 0, 0)
                                                    for i in columns])
        self.dynamics = Dynamics(self.args, self.dt)
        self.state, _ = self.dynamics.run(self.dynamics.at_rest(self.r[0], self.r_rate[0]), self.r[: self.approach + 1],
                                          self.r_rate[: self.approach + 1])  # from the approach's first sample
        zero = slice(self.approach, self.approach + 1)
        self.initial_loads = self.dynamics.run(self.state, self.r[zero], self.r_rate[zero])[1][0]
        self.committed_loads = np.zeros((steps + 1, len(self.tyres)))
        self.committed_loads[0] = self.initial_loads
        self.window, self.window_start, self.answered, self.ready = 0, 0, {}, True
        self.on_timer()

    def on_lockstep(self, message):
        try:
            run_id, window, iteration, start, kind = message.header.frame_id.split("/")
            window, iteration, start = int(window), int(iteration), int(start)
            values = [np.asarray(a, dtype=float) for a in (message.position, message.velocity, message.effort)]
        except ValueError:
            self.dropped["bad_key"] += 1
            return
        if self.result is not None or run_id != self.run_id or not self.ready:
            self.dropped["other_run"] += self.result is None
            return
        self.heard, tyres, size = time.monotonic(), len(self.tyres), values[0].size
        if kind == "finish":
            ok = window == self.window  # every window committed
            return self.end("finished" if ok else "failed", "" if ok else f"finish after {self.window} commits")
        if list(message.name) != self.tyres or size == 0 or size % tyres or any(v.size != size for v in values):
            self.dropped["wrong_size"] += 1
        elif not all(np.isfinite(v).all() for v in values):
            self.dropped["not_finite"] += 1
        elif window < self.window or (window, iteration, start, kind) in self.seen:
            self.dropped["duplicate"] += 1
        elif window > self.window or min(iteration, start) < 0 or kind not in ("commit", "deflection"):
            self.dropped["unexpected_window_or_iteration"] += 1
        elif kind == "commit":
            parts = self.answered.get(iteration - 1)
            if not parts or parts[0][0] != start or parts[-1][1] != start + size // tyres - 1:
                self.dropped["unexpected_window_or_iteration"] += 1
                return
            self.seen.add((window, iteration, start, kind))
            for index, (first, stop, _, loads) in enumerate(parts):  # the answer to the iteration before is final
                skip = 0 if index == 0 and window == 0 else 1  # a shared boundary sample is the earlier part's
                self.committed_loads[first + skip : stop + 1] = loads[skip:]
            self.state, self.window, self.window_start, self.answered = parts[-1][2], window + 1, parts[-1][1], {}
        else:
            parts = self.answered.get(iteration)
            if start != (parts[-1][1] if parts else self.window_start):
                self.dropped["unexpected_window_or_iteration"] += 1
                return
            self.seen.add((window, iteration, start, kind))
            self.answer(message, iteration, start, values, parts[-1][2] if parts else self.state)

    def answer(self, deflection, iteration, start, values, state):
        count = len(self.tyres)
        rows = slice(self.approach + start, self.approach + start + values[0].size // count)
        u = values[0].reshape(-1, count) + self.r[rows]
        rate = values[1].reshape(-1, count) + self.r_rate[rows]
        end, loads = self.dynamics.run(state, u, rate)
        self.answered.setdefault(iteration, []).append((start, start + len(u) - 1, end, loads))
        reply = JointState(name=self.tyres, position=self.x[rows].ravel().tolist(), effort=loads.ravel().tolist(),
                           velocity=[float(self.dx_dt)] * u.size)
        reply.header.frame_id = deflection.header.frame_id.rsplit("/", 1)[0] + "/loads"
        reply.header.stamp = deflection.header.stamp
        self.loads_pub.publish(reply)
        self.published[self.loads_topic] += 1


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    floats = lambda text: np.array(text.split(","), dtype=float)  # noqa: E731
    for option, kind, default in (("vehicle", str, None), ("tyres", str, None), ("loads-n", floats, None),
                                  ("x-offsets-m", floats, None), ("speed-m-s", float, None), ("mass-kg", float, 0.0),
                                  ("stiffness-n-m", float, 0.0), ("damping-n-s-m", float, 0.0), ("run-id", str, ""),
                                  ("timeout-s", float, 30.0), ("output", str, "")):
        parser.add_argument("--" + option, type=kind, default=default, required=default is None)
    args = parser.parse_args()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # rclpy's own would shut down before our status
    node, signals = ExternalVehicle(args), []
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda received, _: signals.append(received))
    try:
        while node.result is None:
            rclpy.spin_once(node, timeout_sec=0.1)
            if signals:
                node.end("interrupted", f"signal {signals[0]}")
        while node.recorder and not node.recorded and not signals and time.monotonic() < node.heard + args.timeout_s:
            rclpy.spin_once(node, timeout_sec=0.1)  # a recorder may discover this node late: until it has the end
        node.status_pub.wait_for_all_acked(Duration(seconds=5.0))  # the end status reached every subscriber
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0 if node.result == "finished" else 1


if __name__ == "__main__":
    sys.exit(main())
