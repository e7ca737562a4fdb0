"""The ROS user's own path: the nodes started by hand with the shipped params file, their end-of-run summaries,
and the one description of a run's nodes (vbi run, the launch file, the params file, the node table)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from test.conftest import ROOT
from vbi.cli import build_parser
from vbi.ros.run import RunRequest, SuiteRun
from vbi.ros.run_nodes import LAUNCH_ARGUMENTS, RUN_NODES, launch_parameters
from vbi_common.node_parameters import NODE_PARAMETERS, check_parameter

PARAMS = "msg_config/vbi_nodes.params.yaml"


def start_by_hand(command: list[str], node: str, environment: dict, tmp_path: Path, params: str = PARAMS,
                  scenario: str = "msg_config/paper_three_span.yaml",
                  cwd: Path = ROOT) -> tuple[subprocess.Popen, Path]:
    """``command --ros-args --params-file PARAMS`` plus the scenario, a summary and (recorder) the output."""
    log = tmp_path / f"{node}.log"
    extra = ["-p", f"scenario:={scenario}", "-p", f"summary_path:={tmp_path / node}.json"]
    if node == "recorder_node":
        extra += ["-p", f"output:={tmp_path / 'run.mcap'}"]
    process = subprocess.Popen([*command, "--ros-args", "--params-file", params, *extra], cwd=cwd, env=environment,
                               stdout=open(log, "w"), stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    return process, log


def wait_for_line(log: Path, text: str, process: subprocess.Popen, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in log.read_text():
        assert process.poll() is None and time.monotonic() < deadline, log.read_text()
        time.sleep(0.05)


def run_by_hand(command_of, environment: dict, tmp_path: Path, **options) -> dict[str, str]:
    """Recorder, bridge, vehicle in the README's order, each started once the previous one is up (the recorder
    recording, the bridge having seen the recorder's status); every node must exit 0. Returns the logs."""
    processes, logs = {}, {}
    for node, ready in (("recorder_node", "recording"), ("bridge_node", "a recorder records"), ("vehicle_node", None)):
        processes[node], logs[node] = start_by_hand(command_of(node), node, environment, tmp_path, **options)
        if ready:
            wait_for_line(logs[node], ready, processes[node])
    for node, process in processes.items():
        assert process.wait(timeout=180) == 0, f"{node}: {logs[node].read_text()}"
    return {node: log.read_text() for node, log in logs.items()}


def assert_complete(tmp_path: Path) -> None:
    """The recorder's per-topic counts are what the producers published; the log is the complete one."""
    bridge, vehicle, recorder = (json.loads((tmp_path / f"{n}.json").read_text())
                                 for n in ("bridge_node", "vehicle_node", "recorder_node"))
    assert recorder["complete"] and Path(recorder["output"]) == tmp_path / "run.mcap"
    assert recorder["per_topic"] == {**bridge["published"], **vehicle["published"]}
    assert recorder["messages"] == 34320


def test_by_hand_with_the_shipped_params_file_records_every_message(ros_environment, tmp_path):
    logs = run_by_hand(lambda node: [sys.executable, "-m", f"vbi.ros.{node}"], ros_environment, tmp_path)
    assert_complete(tmp_path)
    assert "waiting for the recorder's subscriptions (28 topics)" in logs["bridge_node"]
    assert "waiting for the recorder's subscriptions (5 topics)" in logs["vehicle_node"]
    # the end-of-run summaries, as vbi run prints them
    bridge = logs["bridge_node"]
    assert "finished: 2 window(s), 5 iterations, residual " in bridge
    assert "published 29120 messages on 28 topics, wall time " in bridge
    assert "point      x_m     y_m  static_mm  dynamic_mm       AF" in bridge
    assert "    9    66.00   10.70     0.3342" in bridge
    assert "finished: vehicle 'vehicle', 2 window(s), published 5200 messages on 5 topics, wall time " in \
        logs["vehicle_node"]
    assert f"recorded 34320 messages on 33 topics; closed the complete log {tmp_path / 'run.mcap'}" in \
        logs["recorder_node"]


def test_the_log_and_its_export_say_whether_accelerations_include_g(ros_environment, tmp_path):
    """The bridge run by hand with accelerometer_includes_gravity false: the log's run record says so, the export
    names the column without g, and the first sample (the deck at rest before the vehicle enters) is 0, where the
    vehicle's IMU (always a + g, the vehicle at rest on a smooth road) reads g."""
    from vbi.ros.export import export_log
    from vbi.ros.mcap_log import read_metadata

    params = yaml.safe_load((ROOT / PARAMS).read_text())
    params["bridge_node"]["ros__parameters"]["accelerometer_includes_gravity"] = False
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    run_by_hand(lambda node: [sys.executable, "-m", f"vbi.ros.{node}"], ros_environment, tmp_path,
                params=str(tmp_path / "params.yaml"))
    run = {key: json.loads(value) for key, value in read_metadata(tmp_path / "run.mcap")["vbi.run"].items()}
    assert run["bridge_acceleration_includes_gravity"] is False and run["gravity_m_s2"] == 9.81
    assert run["tyre_names"] == {"vehicle": ["front_left", "front_right", "rear_left", "rear_right"]}
    export_log(tmp_path / "run.mcap", tmp_path / "export")
    exported = json.loads((tmp_path / "export" / "metadata.json").read_text())["vbi.export"]["streams"]
    arrays = np.load(tmp_path / "export" / "streams.npz")
    for name, column, first in (("bridge_sensors_p5_acceleration", "acceleration_m_s2", 0.0),
                                ("vehicle_vehicle_body_imu", "acceleration_plus_g_m_s2", 9.81)):
        assert exported[name]["columns"] == [column] and exported[name]["includes_gravity"] is (first > 0)
        assert arrays[f"{name}__values"][0] == pytest.approx(first, abs=1e-9)


def test_without_a_recorder_the_producers_say_they_do_not_wait(ros_environment, tmp_path):
    processes, logs = {}, {}
    for node in ("bridge_node", "vehicle_node"):
        processes[node], logs[node] = start_by_hand([sys.executable, "-m", f"vbi.ros.{node}"], node,
                                                    ros_environment, tmp_path)
    for node, process in processes.items():
        assert process.wait(timeout=180) == 0, logs[node].read_text()
        assert "no recorder: not waiting" in logs[node].read_text()


def test_the_params_file_holds_every_table_parameter_with_its_default():
    shipped = yaml.safe_load((ROOT / PARAMS).read_text())
    for node, table in NODE_PARAMETERS.items():
        values = shipped[node]["ros__parameters"]
        assert set(values) == set(table), node
        for name, parameter in table.items():
            assert values[name] == parameter.default and type(values[name]) is type(parameter.default), (node, name)


def test_one_default_per_parameter():
    """vbi run's options and request read their defaults from the node table."""
    run = build_parser()._subparsers._group_actions[0].choices["run"]
    options = {action.dest: action.default for action in run._actions}
    for option, (node, name) in {"step_timeout_s": ("bridge_node", "step_timeout_s"),
                                 "real_time_factor": ("vehicle_node", "real_time_factor")}.items():
        assert options[option] == NODE_PARAMETERS[node][name].default
    assert options["wait_for_subscribers"] == RUN_NODES[1].fixed["wait_for_subscribers"]
    request = RunRequest(scenario=Path("s.yaml"), speed_m_s=20.0, bag=Path("b.mcap"))
    assert request.chunk_size_bytes == NODE_PARAMETERS["recorder_node"]["chunk_size_bytes"].default
    for name in ("step_timeout_s", "startup_timeout_s"):
        assert getattr(request, name) == NODE_PARAMETERS["bridge_node"][name].default == \
            NODE_PARAMETERS["vehicle_node"][name].default


def test_the_run_description_is_what_vbi_run_and_the_launch_file_use(paper_scenario, tmp_path):
    setup = ast.parse((ROOT / "setup.py").read_text())
    scripts = next(node for node in ast.walk(setup) if isinstance(node, ast.Dict) and any(
        isinstance(key, ast.Constant) and key.value == "console_scripts" for key in node.keys))
    executables = {entry.value.split(" = ")[0] for entry in scripts.values[0].elts}
    assert [node.executable for node in RUN_NODES] == ["recorder_node", "bridge_node", "vehicle_node"]
    for node in RUN_NODES:
        assert node.executable in executables
        for name, value in node.fixed.items():
            check_parameter(node.executable, name, value)
        assert set(node.from_run) <= set(NODE_PARAMETERS[node.executable])
    for argument, (parameter, nodes) in LAUNCH_ARGUMENTS.items():
        assert all(parameter in NODE_PARAMETERS[node] for node in nodes), argument
    suite = SuiteRun(RunRequest(scenario=ROOT / "msg_config/paper_three_span.yaml", speed_m_s=25.0,
                                bag=tmp_path / "b.mcap", extra_parameters={"vehicle_node": {"low_latency": False}}))
    try:
        parameters = suite.parameters()
    finally:
        suite.close(keep_logs=False)
    for node in RUN_NODES:
        extra = {"low_latency"} if node.executable == "vehicle_node" else set()
        assert set(parameters[node.executable]) == set(node.fixed) | set(node.from_run) | extra
        assert parameters[node.executable].items() >= node.fixed.items()
    assert parameters["vehicle_node"]["speed_m_s"] == 25.0 and parameters["vehicle_node"]["low_latency"] is False
    vehicle = launch_parameters(RUN_NODES[2], {argument: f"<{argument}>" for argument in LAUNCH_ARGUMENTS})
    assert vehicle == {"wait_for_subscribers": 1, "scenario": "<scenario>", "speed_m_s": "<speed_m_s>"}
    bridge = launch_parameters(RUN_NODES[1], {argument: f"<{argument}>" for argument in LAUNCH_ARGUMENTS})
    assert bridge == {"wait_for_subscribers": 1, "scenario": "<scenario>", "window_steps": "<window_steps>"}
    # the launch file (untested here: no launch wheel) builds its nodes from the same description
    launch = (ROOT / "launch/vbi_run.launch.py").read_text()
    assert "from vbi.ros.run_nodes import LAUNCH_ARGUMENTS, RUN_NODES" in launch
    assert "for node in RUN_NODES" in launch
