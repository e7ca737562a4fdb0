"""Two rclpy nodes in separate processes exchange a message over Fast DDS in an isolated domain."""

import subprocess
import sys
import textwrap

TALKER = textwrap.dedent(
    """
    import rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node("vbi_test_talker")
    publisher = node.create_publisher(String, "/vbi_test/chatter", 10)
    message = String(data="hello from the talker")
    try:
        while rclpy.ok():
            publisher.publish(message)
            rclpy.spin_once(node, timeout_sec=0.05)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    """
)

LISTENER = textwrap.dedent(
    """
    import sys, time
    import rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node("vbi_test_listener")
    received = []
    node.create_subscription(String, "/vbi_test/chatter", lambda message: received.append(message.data), 10)
    deadline = time.monotonic() + 20.0
    while not received and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(received[0] if received else "NOTHING")
    node.destroy_node()
    rclpy.shutdown()
    sys.exit(0 if received else 1)
    """
)


def test_two_processes_exchange_a_message(ros_environment):
    assert ros_environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    talker = subprocess.Popen([sys.executable, "-c", TALKER], env=ros_environment)
    try:
        listener = subprocess.run(
            [sys.executable, "-c", LISTENER], env=ros_environment, capture_output=True, text=True, timeout=60
        )
    finally:
        talker.terminate()
        talker.wait(timeout=20)
    assert listener.returncode == 0, listener.stderr
    assert listener.stdout.strip() == "hello from the talker"
