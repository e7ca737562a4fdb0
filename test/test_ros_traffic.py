"""Traffic on the node suite: one vehicle node per vehicle of the three-vehicle example joining one bridge node;
the log equals vbi simulate, and losing one vehicle node ends the run naming it with a valid log."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from test.conftest import PAPER_SCENARIO
from test.ros_support import sensor_series
from vbi.coupling import build_crossing_model, solve_traffic
from vbi_common.choices import SENSOR_QUANTITIES
from vbi_common.conventions import load_conventions
from vbi_common.files import incomplete_path
from vbi_common.scenario import load_scenario, with_overrides

TRAFFIC = PAPER_SCENARIO.parent / "three_vehicle_traffic.yaml"
VEHICLES = ("paper_car", "truck", "oncoming")


def run_command(bag: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "vbi.cli", "run", str(TRAFFIC), "--bag", str(bag), *args]


def expected_series(window_steps: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """vbi simulate's sensor time histories of the traffic, at the sensor stamps (ns)."""
    scenario = with_overrides(load_scenario(TRAFFIC), solver={"window_steps": window_steps})
    model = build_crossing_model(scenario)
    (result,) = solve_traffic(model)
    response = result.point_response()
    keep = np.arange(0, result.times_s.size, scenario.sensor_decimation)
    start_ns = round(result.plan.start_time_s * 1e9)
    stamps = start_ns + keep * round(scenario.solver.time_step_s * 1e9)
    values = {"displacement": response.displacement_m, "velocity": response.velocity_m_s,
              "acceleration": response.acceleration_m_s2}
    conventions = load_conventions()
    return {conventions.sensor(point.id, quantity).topic: (stamps, values[quantity][keep, column])
            for column, point in enumerate(model.points) for quantity in SENSOR_QUANTITIES}


@pytest.mark.parametrize("window_steps", [0, 1])
def test_three_vehicle_log_equals_simulate(window_steps, ros_environment, tmp_path):
    bag = tmp_path / "traffic.mcap"
    result = subprocess.run(run_command(bag, "--window-steps", str(window_steps)), env=ros_environment,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr + result.stdout
    assert "traffic of 3 vehicles" in result.stdout
    recorded, expected = sensor_series(bag), expected_series(window_steps)
    assert set(recorded) == set(expected)
    for topic, (stamps, values) in expected.items():
        got = np.array([value for _, value in recorded[topic]])
        np.testing.assert_array_equal([stamp for stamp, _ in recorded[topic]], stamps)
        assert np.abs(got - values).max() <= 1e-9 * np.abs(values).max(), topic
    with open(bag, "rb") as stream:
        topics = {channel.topic for channel in make_reader(stream).get_summary().channels.values()}
    for name in VEHICLES:
        assert {f"/vehicle/{name}/tyre_loads", f"/vehicle/{name}/dofs"} <= topics
    assert "/vehicle/paper_car/body/imu" in topics and "/vehicle/truck/body/imu" not in topics


def vehicle_node_pid(parent: int, name: str, timeout_s: float = 60.0) -> int:
    """The pid of vbi run's vehicle node for vehicle ``name``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                stat = (entry / "stat").read_text()
                command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == parent and f"vehicle:={name}" in command:
                return int(entry.name)
        time.sleep(0.05)
    raise AssertionError(f"vbi run started no vehicle node for {name}")


def test_killing_one_of_three_vehicle_nodes_ends_the_run_naming_it(ros_environment, tmp_path):
    bag = tmp_path / "traffic.mcap"
    run = subprocess.Popen(run_command(bag, "--window-steps", "1", "--step-timeout-s", "2"), env=ros_environment,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        victim = vehicle_node_pid(run.pid, "truck")
        deadline = time.monotonic() + 90
        while not any(path.stat().st_size > 30_000 for path in tmp_path.glob(".*.recording-*.mcap")):
            assert time.monotonic() < deadline and run.poll() is None, "the run did not get under way"
            time.sleep(0.05)
        subprocess.run(["kill", "-9", str(victim)], check=True)
        _, errors = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.send_signal(signal.SIGINT)
            run.wait(timeout=60)
    assert run.returncode == 1, errors
    assert "vehicle_node/truck was killed by signal 9" in errors
    assert f"the log of what was committed is {incomplete_path(bag)} (valid MCAP" in errors
    with open(incomplete_path(bag), "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics.message_count > 0
    assert not bag.exists()
