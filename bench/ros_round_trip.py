"""The transport floor of the lockstep: a bare JointState request/response between two rclpy processes, with the
lockstep's QoS (a vehicle's deflection topic), executor and encoding (serialised bytes, raw subscriptions) and the
message size of a W = 1 deflection message of a four-tyre vehicle. Asserts nothing.

Run: python bench/ros_round_trip.py [count]   (own ROS domain, LOCALHOST discovery; prints the median in us)
     python bench/ros_round_trip.py --echo     (the answering side, started by the first)
"""

import os
import statistics
import subprocess
import sys
import time

import numpy as np
import rclpy
from sensor_msgs.msg import JointState

from vbi.ros.common import make_executor, ros_qos
from vbi.ros.lockstep import encode_window
from vbi.ros.ros_env import DomainLease, localhost_environment
from vbi_common.conventions import LockstepKey, load_conventions

REQUEST, RESPONSE = "/bench/round_trip/request", "/bench/round_trip/response"
DISCOVERY_TIMEOUT_S = 30.0


def _endpoint(name: str, publish_on: str, listen_on: str):
    rclpy.init()
    node = rclpy.create_node(name)
    conventions = load_conventions()
    qos = ros_qos(conventions.qos(conventions.lockstep_topic("deflection", "vehicle")))
    inbox: list = []
    publisher = node.create_publisher(JointState, publish_on, qos)
    subscription = node.create_subscription(JointState, listen_on, inbox.append, qos, raw=True)
    executor = make_executor()
    executor.add_node(node)
    deadline = time.monotonic() + DISCOVERY_TIMEOUT_S
    while publisher.get_subscription_count() < 1 or subscription.get_publisher_count() < 1:
        if time.monotonic() > deadline:  # fail instead of waiting for a peer forever
            raise SystemExit(f"{name}: no peer after {DISCOVERY_TIMEOUT_S:g} s on ROS_DOMAIN_ID "
                             f"{os.environ.get('ROS_DOMAIN_ID')}")
        executor.spin_once(timeout_sec=0.01)
    return publisher, executor, inbox


def echo() -> None:
    publisher, executor, inbox = _endpoint("round_trip_echo", RESPONSE, REQUEST)
    last = time.monotonic()
    while time.monotonic() - last < 5.0:
        executor.spin_once(timeout_sec=0.05)
        while inbox:
            publisher.publish(inbox.pop(0))
            last = time.monotonic()


def measure(count: int) -> float:
    publisher, executor, inbox = _endpoint("round_trip_ping", REQUEST, RESPONSE)
    key = LockstepKey("0123456789ab", 1234, 1, 1234, "deflection")
    values = np.zeros((2, 4))
    message = encode_window(key, 0, ["front_left", "front_right", "rear_left", "rear_right"], values, values, values)
    samples = []
    for index in range(count + 100):
        start = time.perf_counter()
        publisher.publish(message)
        while not inbox:
            executor.spin_once(timeout_sec=0.05)
        inbox.clear()
        if index >= 100:  # warm-up
            samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def round_trip_us(environment: dict, count: int = 2000) -> float:
    """Median round trip in microseconds, measured in two fresh processes in the given environment."""
    echoing = subprocess.Popen([sys.executable, __file__, "--echo"], env=environment)
    try:
        result = subprocess.run([sys.executable, __file__, str(count)], env=environment, capture_output=True,
                                text=True, check=True, timeout=120)
    finally:
        try:
            echoing.wait(timeout=30)
        except subprocess.TimeoutExpired:
            echoing.kill()
            echoing.wait()
    return float(result.stdout.split()[-1])


if __name__ == "__main__":
    if "--echo" in sys.argv:
        echo()
    elif len(sys.argv) > 1:
        print(f"{measure(int(sys.argv[1])) * 1e6:.0f}")
    else:
        with DomainLease() as lease:
            print(f"median round trip {round_trip_us(localhost_environment(lease.domain_id)):.0f} us")
