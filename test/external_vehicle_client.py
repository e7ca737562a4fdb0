"""A vehicle written from docs/protocol.md only (rclpy, std_msgs, sensor_msgs, numpy): it answers every deflection
with constant tyre loads (N, positive up) and its own tyre positions; exit 0 on finish, 1 on failure or timeout."""

import argparse
import json
import sys
import time
from collections import Counter

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

STATUS = "/vbi/lockstep/status"
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)


class ExternalVehicle(Node):
    def __init__(self, args):
        super().__init__(f"external_vehicle_{args.vehicle}")
        self.args, self.name, self.tyres = args, args.vehicle, args.tyres.split(",")
        if not len(self.tyres) == args.loads_n.size == args.x_offsets_m.size or args.direction not in ("+x", "-x"):
            raise SystemExit("--tyres, --loads-n, --x-offsets-m: one value per tyre; --direction: +x or -x")
        self.run_id, self.start_s, self.dt, self.joined, self.window = None, None, args.time_step_s, False, 0
        self.answered, self.result, self.published, self.dropped = set(), None, Counter(), Counter()
        base, self.loads_topic = f"/vbi/lockstep/{self.name}", f"/vbi/lockstep/{self.name}/loads"
        self.status_pub, self.loads_pub = (self.create_publisher(String, STATUS, STATUS_QOS),
                                           self.create_publisher(JointState, self.loads_topic, LOCKSTEP_QOS))
        self.create_subscription(JointState, base + "/deflection", self.on_lockstep, LOCKSTEP_QOS)
        self.create_subscription(String, STATUS, self.on_status, STATUS_QOS)
        self.create_timer(0.5, self.on_timer)
        self.heard = time.monotonic()

    def say(self, **fields):
        status = {"node": "vehicle", "vehicle": self.name, "run_id": self.run_id, **fields}
        self.status_pub.publish(String(data=json.dumps(status)))

    def end(self, state, reason=""):
        if self.result is None:
            self.result = state
            self.say(state=state, published=dict(self.published), dropped=dict(self.dropped), reason=reason)
            print(json.dumps({"state": state, "reason": reason, "dropped": dict(self.dropped)}), flush=True)

    def on_timer(self):
        if self.result is None and time.monotonic() - self.heard > self.args.timeout_s:
            self.end("failed", f"the bridge was silent for {self.args.timeout_s:g} s")
        elif self.result is None and self.run_id is not None and not self.joined:  # until listed in "joined"
            self.say(state="hello", tyre_names=self.tyres, initial_loads_n=self.args.loads_n.tolist())

    def on_status(self, message):
        try:
            status = json.loads(message.data)
            node, state, run_id = status["node"], status["state"], status.get("run_id")
            if node == "bridge" and self.run_id is None and state == "waiting" and self.args.run_id in ("", run_id) \
                    and self.name in status["vehicles"]:  # the bridge's run
                self.run_id = run_id
                self.on_timer()  # the first hello
            if node == "bridge" and self.run_id is not None and run_id == self.run_id and "start_time_s" in status:
                self.start_s, self.dt = float(status["start_time_s"]), float(status.get("time_step_s", self.dt))
        except (ValueError, KeyError, TypeError, AttributeError):
            self.dropped["malformed_status"] += 1
            return
        if node != "bridge" or self.result is not None or self.run_id is None or run_id != self.run_id:
            return
        self.heard = time.monotonic()
        self.joined = self.joined or self.name in status.get("joined", [])
        if state in ("failed", "interrupted", "rejected"):
            self.end("failed", f"the bridge {state}: {status.get('reason', '')}")

    def on_lockstep(self, message):
        try:
            run_id, window, iteration, start, kind = message.header.frame_id.split("/")
            window, iteration, start = int(window), int(iteration), int(start)
            values = [np.asarray(a, dtype=float) for a in (message.position, message.velocity, message.effort)]
        except ValueError:
            self.dropped["malformed_key"] += 1
            return
        if self.result is not None or run_id != self.run_id:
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
        elif window != self.window or min(iteration, start) < 0 or kind not in ("commit", "deflection"):
            self.dropped["unexpected_window_or_iteration"] += 1
        elif kind == "commit":
            if any(w == window for w, _, _ in self.answered):
                self.window += 1  # the (constant) response answered for this window is final
            else:
                self.dropped["unexpected_window_or_iteration"] += 1
        elif (window, iteration, start) in self.answered:  # a window may come in parts (by start)
            self.dropped["duplicate"] += 1
        else:
            self.answered.add((window, iteration, start))
            self.answer(message, start, size // tyres)

    def answer(self, deflection, start, samples):
        a, forward, k = self.args, self.args.direction == "+x", start + np.arange(samples)
        stamp = deflection.header.stamp.sec + 1e-9 * deflection.header.stamp.nanosec  # t of sample START
        origin = stamp - start * self.dt if self.start_s is None else self.start_s  # t of sample 0
        s = a.speed_m_s * (origin + k * self.dt - a.entry_time_s)[:, None] - a.x_offsets_m.max() + a.x_offsets_m
        x = s if forward else a.deck_length_m - s
        reply = JointState(name=self.tyres, position=x.ravel().tolist(), effort=np.tile(a.loads_n, samples).tolist(),
                           velocity=[a.speed_m_s if forward else -a.speed_m_s] * x.size)
        reply.header.frame_id = deflection.header.frame_id.rsplit("/", 1)[0] + "/loads"
        reply.header.stamp = deflection.header.stamp
        self.loads_pub.publish(reply)
        self.published[self.loads_topic] += 1


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    floats = lambda text: np.array(text.split(","), dtype=float)  # noqa: E731
    for option, kind, default in (("vehicle", str, None), ("loads-n", floats, None), ("tyres", str, None),
                                  ("x-offsets-m", floats, None), ("speed-m-s", float, None), ("direction", str, "+x"),
                                  ("entry-time-s", float, 0.0), ("deck-length-m", float, None), ("run-id", str, ""),
                                  ("time-step-s", float, 0.001), ("timeout-s", float, 30.0)):
        parser.add_argument("--" + option, type=kind, default=default, required=default is None)
    args = parser.parse_args()
    rclpy.init()
    node = ExternalVehicle(args)
    try:
        while node.result is None:
            rclpy.spin_once(node, timeout_sec=0.1)
        for _ in range(10):  # 1 s for the final status to reach the bridge
            rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        node.result = node.result or "interrupted"
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0 if node.result == "finished" else 1


if __name__ == "__main__":
    sys.exit(main())
