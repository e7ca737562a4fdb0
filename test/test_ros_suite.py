"""The ROS 2 node suite over Fast DDS: bridge, vehicle and recorder nodes in separate processes.

Every test runs in its own ROS domain with the LOCALHOST discovery range (fixtures in conftest.py) and stops
every process it starts.
"""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from test.conftest import PAPER_SCENARIO
from test.ros_support import sensor_series, vbi_run
from vbi.coupling import build_crossing_model, solve_crossings
from vbi_common.choices import SENSOR_QUANTITIES
from vbi_common.conventions import load_conventions

SPEED = 40.0


@pytest.fixture(scope="module")
def whole_crossing_bag(module_ros_environment, tmp_path_factory):
    bag = tmp_path_factory.mktemp("bags") / "whole.mcap"
    result = vbi_run(module_ros_environment, bag, "--speed-m-s", str(SPEED))
    assert result.returncode == 0, result.stderr + result.stdout
    return bag, result.stdout


def expected_series(paper_scenario, window_steps):
    """vbi simulate's time histories, sampled as the bridge node's sensors (every decimation-th solver step)."""
    model = build_crossing_model(paper_scenario)
    (result,) = solve_crossings(model, [SPEED], window_steps=window_steps)
    response = result.point_response()
    decimation = paper_scenario.sensor_decimation
    keep = np.arange(0, result.times_s.size, decimation)
    conventions = load_conventions()
    values = {"displacement": response.displacement_m, "velocity": response.velocity_m_s,
              "acceleration": response.acceleration_m_s2}
    series = {}
    for column, point in enumerate(model.points):
        for quantity in SENSOR_QUANTITIES:
            series[conventions.sensor(point.id, quantity).topic] = (keep, values[quantity][keep, column])
    return series


def assert_log_matches_simulate(bag, paper_scenario, window_steps):
    recorded = sensor_series(bag)
    expected = expected_series(paper_scenario, window_steps)
    assert set(recorded) == set(expected)
    dt_ns = round(paper_scenario.solver.time_step_s * 1e9)
    for topic, (samples, values) in expected.items():
        stamps = np.array([stamp for stamp, _ in recorded[topic]])
        got = np.array([value for _, value in recorded[topic]])
        np.testing.assert_array_equal(stamps, samples * dt_ns)
        scale = np.abs(values).max()
        assert np.abs(got - values).max() <= 1e-9 * scale, topic


def test_whole_crossing_log_equals_simulate(whole_crossing_bag, paper_scenario):
    bag, stdout = whole_crossing_bag
    assert "recorded" in stdout and "AF" in stdout
    assert_log_matches_simulate(bag, paper_scenario, window_steps=0)


def test_step_by_step_log_equals_simulate(ros_environment, tmp_path, paper_scenario):
    bag = tmp_path / "stepwise.mcap"
    result = vbi_run(ros_environment, bag, "--speed-m-s", str(SPEED), "--window-steps", "1")
    assert result.returncode == 0, result.stderr + result.stdout
    assert_log_matches_simulate(bag, paper_scenario, window_steps=1)


def test_windows_of_250_steps_log_equals_simulate(ros_environment, tmp_path, paper_scenario):
    # Windows of 250 steps, without the CPU latency request: several iterations per window over the topics.
    bag = tmp_path / "windows.mcap"
    result = vbi_run(ros_environment, bag, "--speed-m-s", str(SPEED), "--window-steps", "250", "--no-low-latency")
    assert result.returncode == 0, result.stderr + result.stdout
    assert_log_matches_simulate(bag, paper_scenario, window_steps=250)


def test_log_opens_in_three_readers(whole_crossing_bag):
    bag, _ = whole_crossing_bag
    with open(bag, "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count > 0 and summary.chunk_indexes
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            qos = channel.metadata["offered_qos_profiles"]
            for field in ("history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
                          "liveliness_lease_duration", "avoid_ros_namespace_conventions"):
                assert f"{field}:" in qos
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert all(s.name.count("/msg/") == 1 for s in summary.schemas.values())
    count = 0
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            count += 1
    assert count == summary.statistics.message_count
    script = textwrap.dedent(f"""
        import importlib
        from mcap.reader import make_reader
        from rclpy.serialization import deserialize_message
        with open({str(bag)!r}, "rb") as stream:
            for schema, channel, message in make_reader(stream).iter_messages():
                package, kind, name = schema.name.split("/")
                cls = getattr(importlib.import_module(package + "." + kind), name)
                deserialize_message(message.data, cls)
        print("ok")
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.stdout.strip() == "ok", result.stderr


SUBSCRIBER = textwrap.dedent("""
    import json, sys, time
    import rclpy
    from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy
    from geometry_msgs.msg import Vector3Stamped, TwistStamped
    from sensor_msgs.msg import Imu
    points, expected = json.loads(sys.argv[1]), int(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node("test_sensor_listener")
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, depth=1)
    stamps = {}
    def listener(topic):
        def receive(message):
            stamps[topic].append(message.header.stamp.sec * 10**9 + message.header.stamp.nanosec)
        return receive
    for point in points:
        for quantity, kind in (("displacement", Vector3Stamped), ("velocity", TwistStamped), ("acceleration", Imu)):
            topic = f"/bridge/sensors/p{point}/{quantity}"
            stamps[topic] = []
            node.create_subscription(kind, topic, listener(topic), qos)
    print("ready", flush=True)
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and any(len(v) < expected for v in stamps.values()):
        rclpy.spin_once(node, timeout_sec=0.1)
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps(stamps))
    node.destroy_node()
    rclpy.shutdown()
""")


def test_plain_subscriber_receives_every_sample_in_order(ros_environment, tmp_path, paper_scenario):
    model = build_crossing_model(paper_scenario)
    (result,) = solve_crossings(model, [SPEED])
    expected = len(range(0, result.times_s.size, paper_scenario.sensor_decimation))
    points = [p.id for p in paper_scenario.sensor_points]
    listener = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, json.dumps(points), str(expected)],
                                env=ros_environment, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert listener.stdout.readline().strip() == "ready"
        run = vbi_run(ros_environment, tmp_path / "with_listener.mcap", "--speed-m-s", str(SPEED),
                      "--wait-for-subscribers", "2")
        assert run.returncode == 0, run.stderr + run.stdout
        output, errors = listener.communicate(timeout=200)
    finally:
        if listener.poll() is None:
            listener.kill()
            listener.wait()
    stamps = json.loads(output.strip().splitlines()[-1])
    dt_ns = round(paper_scenario.solver.time_step_s * 1e9) * paper_scenario.sensor_decimation
    assert len(stamps) == 27
    for topic, values in stamps.items():
        assert values == [k * dt_ns for k in range(expected)], topic


def test_replay_reproduces_the_log(whole_crossing_bag, ros_environment, tmp_path):
    bag, _ = whole_crossing_bag
    with open(bag, "rb") as stream:
        original: dict[str, list[bytes]] = {}
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            original.setdefault(channel.topic, []).append(message.data)
    capture = textwrap.dedent(f"""
        import importlib, json, sys, time
        import rclpy
        from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy
        from mcap.reader import make_reader
        topics = {{}}
        with open({str(bag)!r}, "rb") as stream:
            summary = make_reader(stream).get_summary()
            for channel in summary.channels.values():
                topics[channel.topic] = summary.schemas[channel.schema_id].name
        expected = json.loads(sys.argv[1])
        rclpy.init()
        node = rclpy.create_node("test_replay_capture")
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, depth=1)
        got = {{topic: [] for topic in topics}}
        for topic, type_name in topics.items():
            package, kind, name = type_name.split("/")
            cls = getattr(importlib.import_module(package + "." + kind), name)
            node.create_subscription(cls, topic, lambda data, t=topic: got[t].append(data.hex()), qos, raw=True)
        print("ready", flush=True)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and any(len(got[t]) < expected[t] for t in topics):
            rclpy.spin_once(node, timeout_sec=0.1)
        print(json.dumps(got))
    """)
    counts = {topic: len(messages) for topic, messages in original.items()}
    listener = subprocess.Popen([sys.executable, "-c", capture, json.dumps(counts)], env=ros_environment,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert listener.stdout.readline().strip() == "ready"
        replay = subprocess.run(
            [sys.executable, "-m", "vbi.ros.replay_node", "--ros-args", "-p", f"input:={bag}", "-p", "rate:=0.0",
             "-p", "wait_for_subscribers:=1"],
            env=ros_environment, capture_output=True, text=True, timeout=180,
        )
        assert replay.returncode == 0, replay.stderr
        output, _ = listener.communicate(timeout=150)
    finally:
        if listener.poll() is None:
            listener.kill()
            listener.wait()
    replayed = json.loads(output.strip().splitlines()[-1])
    assert set(replayed) == set(original)
    for topic, messages in original.items():
        assert replayed[topic] == [data.hex() for data in messages], topic


def test_export_round_trips_the_values(whole_crossing_bag, tmp_path):
    bag, _ = whole_crossing_bag
    out = tmp_path / "export"
    result = subprocess.run([sys.executable, "-m", "vbi.cli", "export", str(bag), "--out", str(out)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    recorded = sensor_series(bag)
    arrays = np.load(out / "streams.npz")
    for topic, series in recorded.items():
        name = topic.strip("/").replace("/", "_")
        times = np.array([stamp for stamp, _ in series]) / 1e9
        values = np.array([value for _, value in series])
        if topic.endswith("acceleration"):
            values = values + 9.81
        rows = (out / f"{name}.csv").read_text().splitlines()
        column = {"displacement": "displacement_m", "velocity": "velocity_m_s",
                  "acceleration": "acceleration_plus_g_m_s2"}[topic.rsplit("/", 1)[1]]
        assert rows[0] == f"time_s,{column}" and len(rows) == len(series) + 1
        csv_values = np.array([float(row.split(",")[1]) for row in rows[1:]])
        np.testing.assert_array_equal(csv_values, values)
        np.testing.assert_array_equal(arrays[f"{name}__values"], values)
        np.testing.assert_allclose(arrays[f"{name}__time_s"], times, rtol=0, atol=1e-12)
    assert (out / "vehicle_vehicle_tyre_loads.csv").read_text().splitlines()[0] == \
        "time_s,front_left_force_n,front_right_force_n,rear_left_force_n,rear_right_force_n"


def test_shipped_sample_log():
    bag = Path(__file__).resolve().parent.parent / "bags" / "paper_three_span_20ms.mcap"
    assert bag.stat().st_size < 5 * 2**20
    with AnyReader([bag]) as reader:
        topics = {connection.topic for connection in reader.connections}
    assert {"/bridge/sensors/p5/acceleration", "/clock", "/vehicle/vehicle/tyre_loads"} <= topics


def test_the_foxglove_layout_names_recorded_topics_and_fields(whole_crossing_bag):
    """msg_config/foxglove_layout.json plots p1-p9, the vehicle IMUs and the tyre loads: every topic it names is a
    channel of a recorded log, and every field path exists in that channel's decoded message."""
    layout = json.loads((PAPER_SCENARIO.parent / "foxglove_layout.json").read_text())
    paths = [path["value"] for panel in layout["configById"].values() for path in panel["paths"]]
    bag, _ = whole_crossing_bag
    first = {}
    with open(bag, "rb") as stream:
        for _, channel, _, message in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            first.setdefault(channel.topic, message)
    assert len(paths) == 9 + 9 + 3 + 4
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic in first, path
        value = first[topic]
        for part in field.replace("]", "").split("."):
            name, _, index = part.partition("[")
            value = getattr(value, name)
            if index:
                value = value[int(index)]
        assert isinstance(value, float), path
