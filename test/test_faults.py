"""Fault injection over Fast DDS with real processes: lost peers, signals, a killed recorder, late or missing
peers, stray publishers, concurrent runs, bad parameters, a divergent coupling.

Every test runs its processes in its own ROS domain with the LOCALHOST discovery range and stops them all.
"""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from test.conftest import PAPER_SCENARIO
from test.ros_support import vbi_run
from vbi_common.files import incomplete_path, recording_path

STEP_TIMEOUT_S = 2.0


def start_node(node: str, environment: dict, log: Path, **parameters) -> subprocess.Popen:
    arguments = []
    for key, value in {"scenario": str(PAPER_SCENARIO), **parameters}.items():
        arguments += ["-p", f"{key}:={value}"]
    return subprocess.Popen([sys.executable, "-m", f"vbi.ros.{node}", "--ros-args", *arguments], env=environment,
                            stdout=open(log, "w"), stderr=subprocess.STDOUT)


def stop(*processes: subprocess.Popen) -> None:
    for process in processes:
        if process.poll() is None:
            process.kill()
        process.wait()


def wait_for_line(log: Path, text: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.exists() and text in log.read_text():
            return
        time.sleep(0.05)
    raise AssertionError(f"{text!r} never appeared in {log}:\n{log.read_text() if log.exists() else ''}")


def sensor_stamps(bag: Path) -> dict[str, list[int]]:
    """Header stamps (ns) per sensor topic, read from the raw CDR (offset 4: the stamp's sec, nanosec)."""
    stamps: dict[str, list[int]] = {}
    with open(bag, "rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            if channel.topic.startswith("/bridge/sensors/"):
                sec = int.from_bytes(message.data[4:8], "little", signed=True)
                nanosec = int.from_bytes(message.data[8:12], "little")
                stamps.setdefault(channel.topic, []).append(sec * 1_000_000_000 + nanosec)
    return stamps


def assert_committed_windows_only(bag: Path, published: dict[str, int], in_flight: int = 0) -> None:
    """A valid log whose every sensor topic holds a gap-free prefix of the samples the bridge published; when the
    bridge itself is killed, the samples it had in flight (at most ``in_flight`` per topic) may be missing."""
    stamps = sensor_stamps(bag)
    assert len(stamps) == 27
    counts = [len(values) for values in stamps.values()]
    assert min(counts) > 0 and max(counts) - min(counts) <= in_flight
    step = 5_000_000
    for topic, values in stamps.items():
        assert values == [k * step for k in range(len(values))], topic
        assert published[topic] - in_flight <= len(values) <= published[topic]


def read_summary(path: Path) -> dict:
    deadline = time.monotonic() + 60
    while not path.exists():
        assert time.monotonic() < deadline, f"no summary {path}"
        time.sleep(0.05)
    return json.loads(path.read_text())


@pytest.mark.parametrize("victim", ["vehicle_node", "bridge_node"])
def test_killed_peer_is_noticed_and_the_log_holds_every_committed_window(victim, ros_environment, tmp_path):
    bag = tmp_path / "run.mcap"
    logs = {node: tmp_path / f"{node}.log" for node in ("recorder_node", "bridge_node", "vehicle_node")}
    summaries = {node: tmp_path / f"{node}.json" for node in logs}
    recorder = start_node("recorder_node", ros_environment, logs["recorder_node"], output=str(bag),
                          chunk_size_bytes=4096, summary_path=summaries["recorder_node"])
    bridge = start_node("bridge_node", ros_environment, logs["bridge_node"], step_timeout_s=STEP_TIMEOUT_S,
                        wait_for_subscribers=1, window_steps=1, summary_path=summaries["bridge_node"])
    vehicle = start_node("vehicle_node", ros_environment, logs["vehicle_node"], speed_m_s=10.0,
                         step_timeout_s=STEP_TIMEOUT_S, wait_for_subscribers=1, summary_path=summaries["vehicle_node"])
    processes = {"recorder_node": recorder, "bridge_node": bridge, "vehicle_node": vehicle}
    try:
        wait_for_line(logs["bridge_node"], "window(s)")
        recording = recording_path(bag, recorder.pid)
        deadline = time.monotonic() + 90
        while not recording.exists() or recording.stat().st_size < 30_000:  # the run under way: kill mid-run
            assert time.monotonic() < deadline, "the recorder wrote too little before the kill"
            time.sleep(0.1)
        ended = {n: p.poll() for n, p in processes.items() if p.poll() is not None}
        assert not ended, (ended, {n: log.read_text()[-800:] for n, log in logs.items()})
        processes[victim].send_signal(signal.SIGKILL)
        survivor = "bridge_node" if victim == "vehicle_node" else "vehicle_node"
        lost = "vehicle" if victim == "vehicle_node" else "bridge"
        # noticed after step_timeout_s (plus Fast DDS's shared-memory port health check, which can hold the
        # survivor's last write to the dead peer): how much later depends on the machine's load, so the bound here
        # is only what a stuck survivor would exceed
        wait_for_line(logs[survivor], f"error: lost the {lost} node", timeout=STEP_TIMEOUT_S + 120)
        assert processes[survivor].wait(timeout=30) == 1
        assert recorder.wait(timeout=30) == 1
    finally:
        stop(*processes.values())
    assert not bag.exists() and not recording.exists()
    assert read_summary(summaries["recorder_node"])["complete"] is False
    bag = incomplete_path(bag)
    if victim == "vehicle_node":
        assert_committed_windows_only(bag, read_summary(summaries["bridge_node"])["published"])
    else:
        # The bridge was killed: what it had published but not yet delivered (one sample per topic) is gone.
        recorded = read_summary(summaries["recorder_node"])["per_topic"]
        most = max(count for topic, count in recorded.items() if topic.startswith("/bridge/sensors/"))
        assert_committed_windows_only(bag, {topic: most for topic in recorded}, in_flight=1)


def children_of(pid: int) -> dict[str, int]:
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            continue
        if parent == pid and "vbi.ros." in command:
            found[command.split("vbi.ros.")[1].split()[0]] = int(entry.name)
    return found


def start_vbi_run(environment: dict, bag: Path, *args: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "vbi.cli", "run", str(PAPER_SCENARIO), "--bag", str(bag), *args]
    return subprocess.Popen(command, env=environment, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_children(run: subprocess.Popen, count: int = 3, timeout: float = 30.0) -> dict[str, int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        children = children_of(run.pid)
        if len(children) == count:
            return children
        time.sleep(0.05)
    raise AssertionError("vbi run did not start its nodes")


def wait_for_recording(folder: Path, recorder_pid: int, size: int = 30_000, timeout: float = 90.0) -> None:
    """Until the recorder of a vbi run has written ``size`` bytes of its log (the run is under way)."""
    pattern = f".*.recording-{recorder_pid}.mcap"
    deadline = time.monotonic() + timeout
    while not any(path.stat().st_size >= size for path in folder.glob(pattern)):
        assert time.monotonic() < deadline, "the recorder wrote too little"
        time.sleep(0.05)


def test_vbi_run_names_the_lost_peer(ros_environment, tmp_path):
    bag = tmp_path / "run.mcap"
    run = start_vbi_run(ros_environment, bag, "--speed-m-s", "5", "--window-steps", "1")
    try:
        children = wait_for_children(run)
        wait_for_recording(tmp_path, children["recorder_node"])
        os.kill(children["vehicle_node"], signal.SIGKILL)
        _, errors = run.communicate(timeout=60)
    finally:
        stop(run)
    assert run.returncode != 0
    assert "vehicle_node/vehicle was killed by signal 9" in errors
    assert f"the log of what was committed is {incomplete_path(bag)} (valid MCAP" in errors
    assert not bag.exists()
    with open(incomplete_path(bag), "rb") as stream:
        assert make_reader(stream).get_summary() is not None


@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_every_node_and_keeps_every_published_message(number, ros_environment, tmp_path):
    bag = tmp_path / "run.mcap"
    run = start_vbi_run(ros_environment, bag, "--speed-m-s", "5", "--window-steps", "1")
    try:
        children = wait_for_children(run)
        wait_for_recording(tmp_path, children["recorder_node"])
        run.send_signal(number)
        _, errors = run.communicate(timeout=60)
        for pid in children.values():
            assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text()
    finally:
        stop(run)
    assert run.returncode == 128 + number
    work = Path(errors.split("node logs in ")[1].split(")")[0])
    published = {}
    for node in ("bridge_node", "vehicle_node.vehicle"):
        published.update(json.loads((work / f"{node}.json").read_text())["published"])
    assert sum(published.values()) > 0
    with open(incomplete_path(bag), "rb") as stream:
        reader = make_reader(stream)
        counts = {channel.topic: 0 for channel in reader.get_summary().channels.values()}
        for _, channel, _ in reader.iter_messages():
            counts[channel.topic] += 1
    for topic, count in published.items():
        assert counts[topic] == count, topic
    assert not bag.exists()


def test_killed_recorder_log_can_be_repaired(ros_environment, tmp_path):
    bag = tmp_path / "run.mcap"
    logs = {node: tmp_path / f"{node}.log" for node in ("recorder_node", "bridge_node", "vehicle_node")}
    recorder = start_node("recorder_node", ros_environment, logs["recorder_node"], output=str(bag),
                          chunk_size_bytes=4096)
    bridge = start_node("bridge_node", ros_environment, logs["bridge_node"], wait_for_subscribers=1, window_steps=1)
    vehicle = start_node("vehicle_node", ros_environment, logs["vehicle_node"], speed_m_s=10.0,
                         wait_for_subscribers=1)
    try:
        recording = recording_path(bag, recorder.pid)
        deadline = time.monotonic() + 90
        while not recording.exists() or recording.stat().st_size < 40_000:
            assert time.monotonic() < deadline, "the recorder wrote too little before the kill"
            time.sleep(0.1)
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(timeout=10)
    finally:
        stop(recorder, bridge, vehicle)
    assert not bag.exists() and not incomplete_path(bag).exists()
    bag = recording
    with open(bag, "rb") as stream:
        try:
            summary = make_reader(stream).get_summary()
        except Exception:  # noqa: BLE001 - a truncated file may fail to parse at all
            summary = None
    assert summary is None
    repaired = tmp_path / "repaired.mcap"
    result = subprocess.run([sys.executable, "-m", "vbi.cli", "bag", "repair", str(bag), str(repaired)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    with open(repaired, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary.statistics.message_count > 0
    stamps = sensor_stamps(repaired)
    assert stamps
    for values in stamps.values():
        assert values == [k * 5_000_000 for k in range(len(values))]


@pytest.mark.parametrize("node, waiting_for", [("bridge_node", "vehicle node"), ("vehicle_node", "bridge node")])
def test_a_peer_that_never_starts(node, waiting_for, ros_environment, tmp_path):
    log = tmp_path / "node.log"
    process = start_node(node, ros_environment, log, startup_timeout_s=3.0)
    try:
        assert process.wait(timeout=60) == 1
    finally:
        stop(process)
    text = log.read_text()
    assert "waiting for" in text and waiting_for in text and "Traceback" not in text


def test_a_peer_that_starts_late(ros_environment, tmp_path):
    vehicle_log, bridge_log = tmp_path / "vehicle.log", tmp_path / "bridge.log"
    vehicle = start_node("vehicle_node", ros_environment, vehicle_log, speed_m_s=40.0)
    try:
        wait_for_line(vehicle_log, "waiting for the bridge node", timeout=30)
        bridge = start_node("bridge_node", ros_environment, bridge_log)
        try:
            assert vehicle.wait(timeout=90) == 0, vehicle_log.read_text()
            assert bridge.wait(timeout=30) == 0, bridge_log.read_text()
        finally:
            stop(bridge)
    finally:
        stop(vehicle)


STRAY = textwrap.dedent("""
    import math, sys, time
    import rclpy
    from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node("stray_node")
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, depth=1)
    request = node.create_publisher(JointState, "/vbi/lockstep/vehicle/loads", qos)
    response = node.create_publisher(JointState, "/vbi/lockstep/vehicle/deflection", qos)
    names = ["front_left", "front_right", "rear_left", "rear_right"]
    def junk(key, size, value=0.0):
        message = JointState()
        message.header.frame_id = key
        message.name = names
        message.position = [value] * size
        message.velocity = [value] * size
        message.effort = [value] * size
        return message
    kinds = [junk("other-run/0/0/0/loads", 8), junk("RUN/99/0/0/loads", 8), junk("RUN/0/7/0/loads", 3),
             junk("RUN/0/1/0/loads", 8, math.nan), junk("RUN/0/1/3/loads", 8), junk("RUN/0/0", 8), junk("garbage", 8),
             junk("other-run/0/0/0/deflection", 8), junk("RUN/99/0/0/deflection", 8), junk("RUN/0/5/0/commit", 8)]
    run_id = sys.argv[1]
    for message in kinds:
        message.header.frame_id = message.header.frame_id.replace("RUN", run_id)
    while request.get_subscription_count() < 1:  # the bridge's loads subscription: every message now reaches it
        rclpy.spin_once(node, timeout_sec=0.01)
    print("matched", flush=True)
    end = time.monotonic() + float(sys.argv[2])
    count = 0
    while time.monotonic() < end:
        for message in kinds:
            request.publish(message)
            response.publish(message)
            count += 2
        rclpy.spin_once(node, timeout_sec=0.002)
    print(count)
""")


def sensor_payloads(bag: Path) -> dict[str, list[bytes]]:
    payloads: dict[str, list[bytes]] = {}
    with open(bag, "rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            if channel.topic.startswith("/bridge/sensors/"):
                payloads.setdefault(channel.topic, []).append(message.data)
    return payloads


def test_stray_publisher_is_ignored_and_counted(ros_environment, tmp_path):
    clean_bag, noisy_bag = tmp_path / "clean.mcap", tmp_path / "noisy.mcap"
    clean = vbi_run(ros_environment, clean_bag, "--speed-m-s", "40", "--window-steps", "50")
    assert clean.returncode == 0, clean.stderr
    logs = {node: tmp_path / f"{node}.log" for node in ("recorder_node", "bridge_node", "vehicle_node")}
    run_id = "strayprobe01"
    recorder = start_node("recorder_node", ros_environment, logs["recorder_node"], output=str(noisy_bag))
    bridge = start_node("bridge_node", ros_environment, logs["bridge_node"], run_id=run_id, wait_for_subscribers=1,
                        window_steps=50, summary_path=tmp_path / "bridge.json")
    stray = subprocess.Popen([sys.executable, "-c", STRAY, run_id, "20"], env=ros_environment,
                             stdout=subprocess.PIPE, text=True)
    try:
        assert stray.stdout.readline().strip() == "matched"
        vehicle = subprocess.run(
            [sys.executable, "-m", "vbi.ros.vehicle_node", "--ros-args", "-p", f"scenario:={PAPER_SCENARIO}",
             "-p", "speed_m_s:=40.0", "-p", f"run_id:={run_id}",
             "-p", "wait_for_subscribers:=1", "-p", f"summary_path:={tmp_path / 'vehicle.json'}"],
            env=ros_environment, capture_output=True, text=True, timeout=180,
        )
        assert vehicle.returncode == 0, vehicle.stderr
        assert bridge.wait(timeout=60) == 0
        assert recorder.wait(timeout=60) == 0
    finally:
        stop(recorder, bridge, stray)
    dropped = {**read_summary(tmp_path / "bridge.json")["dropped"],
               **read_summary(tmp_path / "vehicle.json")["dropped"]}
    assert sum(dropped.values()) > 0
    assert {"other_run", "bad_key", "unexpected_window_or_iteration"} <= set(dropped)
    assert sensor_payloads(noisy_bag) == sensor_payloads(clean_bag)


def test_four_runs_at_once_do_not_cross_talk(tmp_path):
    environment = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    lone_bag = tmp_path / "lone.mcap"
    lone = start_vbi_run(environment, lone_bag, "--speed-m-s", "40")
    lone.communicate(timeout=240)
    assert lone.returncode == 0
    bags = [tmp_path / f"run{index}.mcap" for index in range(4)]
    runs = [start_vbi_run(environment, bag, "--speed-m-s", "40") for bag in bags]
    try:
        for run in runs:
            _, errors = run.communicate(timeout=400)
            assert run.returncode == 0, errors
    finally:
        stop(*runs)
    reference = sensor_payloads(lone_bag)
    for bag in bags:
        assert sensor_payloads(bag) == reference


@pytest.mark.parametrize(
    "node, parameter, value, reason",
    [
        ("bridge_node", "step_timeout_s", "-1.0", "step_timeout_s"),
        ("bridge_node", "real_time_factor", "fast", "real_time_factor"),
        ("vehicle_node", "speed_m_s", "0.0", "speed_m_s"),
        ("bridge_node", "window_steps", "2.5", "window_steps"),
        ("vehicle_node", "road", "bumpy", "road"),
        ("recorder_node", "output", "/no/such/folder/x.mcap", "output"),
    ],
)
def test_bad_parameters_are_refused_at_start(node, parameter, value, reason, ros_environment, tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", f"vbi.ros.{node}", "--ros-args", "-p", f"scenario:={PAPER_SCENARIO}",
         "-p", f"{parameter}:={value}"],
        env=ros_environment, capture_output=True, text=True, timeout=60,
    )
    assert result.returncode != 0
    assert reason in result.stderr and "Traceback" not in result.stderr


def test_parameters_out_of_range_are_refused_at_set_time(ros_environment, tmp_path):
    log = tmp_path / "bridge.log"
    bridge = start_node("bridge_node", ros_environment, log, startup_timeout_s=60.0)
    script = textwrap.dedent("""
        import rclpy
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient
        rclpy.init()
        node = rclpy.create_node("test_parameter_setter")
        client = AsyncParameterClient(node, "bridge_node")
        assert client.wait_for_services(timeout_sec=30.0)
        future = client.set_parameters([Parameter("step_timeout_s", value=-3.0)])
        rclpy.spin_until_future_complete(node, future, timeout_sec=30.0)
        result = future.result().results[0]
        print(result.successful, result.reason)
    """)
    try:
        wait_for_line(log, "waiting for the vehicle node", timeout=60)
        result = subprocess.run([sys.executable, "-c", script], env=ros_environment, capture_output=True,
                                text=True, timeout=90)
    finally:
        stop(bridge)
    assert result.stdout.startswith("False"), result.stdout + result.stderr
    assert "step_timeout_s" in result.stdout or "range" in result.stdout


def test_divergent_coupling_ends_the_run_with_its_cause(ros_environment, tmp_path):
    scenario = tmp_path / "stiff.yaml"
    # Axles of 100 t on tyres of 1e10 N/m: every mode resolvable at 1 ms, but the iteration cannot converge.
    text = PAPER_SCENARIO.read_text()
    for old, new in (("k1_n_m: 785.0e3", "k1_n_m: 1.0e10"), ("k2_n_m: 1.57e6", "k2_n_m: 1.0e10"),
                     ("m1_kg: 600.0", "m1_kg: 1.0e5"), ("m2_kg: 1000.0", "m2_kg: 1.0e5"),
                     ("jx1_kg_m2: 550.0", "jx1_kg_m2: 1.0e5"), ("jx2_kg_m2: 600.0", "jx2_kg_m2: 1.0e5")):
        assert old in text
        text = text.replace(old, new)
    scenario.write_text(text)
    bag = tmp_path / "stiff.mcap"
    command = [sys.executable, "-m", "vbi.cli", "run", str(scenario), "--speed-m-s", "20", "--bag", str(bag)]
    result = subprocess.run(command, env=ros_environment, capture_output=True, text=True, timeout=180)
    assert result.returncode != 0
    assert "coupling diverged" in result.stderr
    assert not bag.exists()
    with open(incomplete_path(bag), "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_summary() is not None
        assert sum(1 for _ in reader.iter_messages(topics=["/bridge/sensors/p1/displacement"])) == 0


def test_time_step_too_long_for_the_modes_is_refused(ros_environment, tmp_path):
    scenario = tmp_path / "coarse.yaml"
    scenario.write_text(PAPER_SCENARIO.read_text().replace("time_step_s: 0.001", "time_step_s: 0.05")
                        .replace("sample_rate_hz: 200.0", "sample_rate_hz: 20.0"))
    result = subprocess.run([sys.executable, "-m", "vbi.cli", "run", str(scenario), "--speed-m-s", "20", "--bag",
                             str(tmp_path / "x.mcap")], env=ros_environment, capture_output=True, text=True,
                             timeout=120)
    assert result.returncode != 0 and "solver.time_step_s" in result.stderr
