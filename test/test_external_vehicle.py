"""An independent vehicle (test/external_vehicle_client.py, written from docs/protocol.md only) drives the real
bridge node over Fast DDS: the bridge's result equals the in-process solution of the same scenario.

Each run has its own ROS domain with the LOCALHOST discovery range (fixtures in conftest.py); every process
started is stopped.
"""

import ast
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from test.conftest import PAPER_SCENARIO, ROOT
from vbi.coupling import build_crossing_model, solve_crossings, solve_traffic
from vbi_common.scenario import load_scenario

try:
    import rclpy  # noqa: F401

    ROS_MISSING = ""
except ImportError as error:  # pragma: no cover - depends on the environment
    ROS_MISSING = f"rclpy cannot be imported ({error}): the DDS test needs ROS 2 Jazzy"

needs_ros = pytest.mark.skipif(bool(ROS_MISSING), reason=ROS_MISSING or "rclpy available")

CLIENT = Path(__file__).resolve().parent / "external_vehicle_client.py"
VEHICLE = "ext"
FORCES = [(0.0, 100e3), (-4.0, 80e3)]  # (x offset m, downward load N): two axles 4 m apart
SPEED_M_S, LANE_M, ENTRY_S = 20.0, 2.0, 0.0
#: A quarter car (bounce at 3.6 Hz, 11 % damping) on a rough road that moves its load by -69 % to +59 % of static.
SPRUNG = {"mass_kg": 4000.0, "stiffness_n_m": 2.0e6, "damping_n_s_m": 2.0e4}
ROAD = {"surface": "rough", "roughness_class": "good", "seed": 3}
TIMEOUT_S = 300.0


def write_scenario(path: Path) -> Path:
    paper = yaml.safe_load(PAPER_SCENARIO.read_text())
    scenario = {key: paper[key] for key in ("bridge", "crossing", "road", "sensors", "solver")}
    scenario["name"] = "external_vehicle"
    scenario["traffic"] = [{
        "name": VEHICLE, "lane_offset_m": LANE_M, "direction": "+x", "entry_time_s": ENTRY_S, "speed_m_s": SPEED_M_S,
        "vehicle": {"model": "constant_forces",
                    "forces": [{"x_offset_m": offset, "load_n": load} for offset, load in FORCES]},
    }]
    path.write_text(yaml.safe_dump(scenario, sort_keys=False))
    return path


def write_rough_scenario(path: Path) -> Path:
    """The paper's deck, a single ``vehicle:`` (a sprung mass) on a rough road, run in over an approach."""
    paper = yaml.safe_load(PAPER_SCENARIO.read_text())
    scenario = {key: paper[key] for key in ("bridge", "crossing", "road", "sensors", "solver")}
    scenario["name"] = "external_rough_road"
    scenario["road"] = {**scenario["road"], **ROAD}
    scenario["crossing"] = {**scenario["crossing"], "approach_length_m": 5.0}
    scenario["vehicle"] = {"model": "sprung_mass", **SPRUNG}
    path.write_text(yaml.safe_dump(scenario, sort_keys=False))
    return path


def constant_force_client(**changes) -> dict:
    """The client's options for the constant-force vehicle of :func:`write_scenario`. Loads positive upwards:
    pressing down is negative."""
    return {"vehicle": VEHICLE, "tyres": ",".join(f"force_{index + 1}" for index in range(len(FORCES))),
            "loads-n": ",".join(repr(-load) for _, load in FORCES),
            "x-offsets-m": ",".join(repr(offset) for offset, _ in FORCES), "speed-m-s": repr(SPEED_M_S),
            "timeout-s": "60", **changes}


def sprung_mass_client(**changes) -> dict:
    return {"vehicle": "vehicle", "tyres": "contact", "loads-n": "0", "x-offsets-m": "0", "speed-m-s": repr(SPEED_M_S),
            **{key.replace("_", "-"): repr(value) for key, value in SPRUNG.items()}, "timeout-s": "60", **changes}


def client_command(options: dict) -> list[str]:
    # "--option=value": a value starting with "-" would read as an option
    return [sys.executable, str(CLIENT), *(f"--{name}={value}" for name, value in options.items())]


def bridge_command(folder: Path, scenario_path: Path, **bridge_parameters) -> tuple[list[str], str, Path]:
    summary_path = folder / "bridge_summary.json"
    run_id = f"external_{folder.name}"[:60]
    parameters = {"scenario": scenario_path, "summary_path": summary_path, "wait_for_subscribers": 0,
                  "run_id": run_id, "low_latency": False, **bridge_parameters}
    command = [sys.executable, "-m", "vbi.ros.bridge_node", "--ros-args"]
    for name, value in parameters.items():
        command += ["-p", f"{name}:={str(value).lower() if isinstance(value, bool) else value}"]
    return command, run_id, summary_path


class Processes:
    """Child processes with their output in log files; every one still running is killed on exit."""

    def __init__(self, environment: dict, folder: Path):
        self.environment, self.folder, self.processes, self.logs = environment, folder, {}, {}

    def start(self, name: str, command: list[str]) -> subprocess.Popen:
        self.logs[name] = open(self.folder / f"{name}.log", "w+")
        self.processes[name] = subprocess.Popen(command, env=self.environment, cwd=ROOT, stdout=self.logs[name],
                                                stderr=subprocess.STDOUT, text=True)
        return self.processes[name]

    def output(self, name: str) -> str:
        return (self.folder / f"{name}.log").read_text()

    def report(self) -> str:
        return "\n".join(f"--- {name} ---\n{self.output(name)[-6000:]}" for name in self.logs)

    def wait_for_line(self, name: str, text: str, count: int = 1) -> None:
        """Until the log of ``name`` holds ``text`` ``count`` times (bounded: TIMEOUT_S)."""
        deadline = time.monotonic() + TIMEOUT_S
        while self.output(name).count(text) < count:
            assert self.processes[name].poll() is None and time.monotonic() < deadline, self.report()
            time.sleep(0.1)

    def __enter__(self):
        return self

    def __exit__(self, *_):
        for process in self.processes.values():
            if process.poll() is None:
                process.kill()
                process.wait(timeout=30)
        for log in self.logs.values():
            log.close()


def final_line(text: str) -> dict:
    return json.loads(text.strip().splitlines()[-1])


def run_bridge_and_client(environment: dict, folder: Path, scenario_path: Path, client: dict | None = None,
                          **bridge_parameters) -> dict:
    """Start the bridge node and the client, wait for both (bounded), return the bridge's summary."""
    command, run_id, summary_path = bridge_command(folder, scenario_path, **bridge_parameters)
    with Processes(environment, folder) as processes:
        processes.start("bridge", command)
        processes.start("client", client_command({**(client or constant_force_client()), "run-id": run_id}))
        codes = {name: process.wait(timeout=TIMEOUT_S) for name, process in processes.processes.items()}
        report = processes.report()
        final = final_line(processes.output("client"))
    assert codes == {"bridge": 0, "client": 0}, report
    assert final["state"] == "finished" and not final["dropped"], report
    return json.loads(summary_path.read_text())


def assert_summary_matches_in_process(summary: dict, scenario_path: Path, window_steps: int | None,
                                      speed_m_s: float | None = None) -> None:
    scenario = load_scenario(scenario_path)
    model = build_crossing_model(scenario)
    (result,) = solve_traffic(model, window_steps=window_steps) if speed_m_s is None else \
        solve_crossings(model, [speed_m_s], window_steps=window_steps)
    assert summary["state"] == "finished"
    if "statistics" in summary:  # the bridge ran the windows asked for (2 for the whole crossing, 1 step each)
        assert summary["statistics"]["windows"] == result.windows
    points = {point["id"]: point for point in summary["points"]}
    assert sorted(points) == [point.id for point in model.points]
    for point, dynamic, factor in zip(model.points, result.max_dynamic_deflection_m, result.amplification_factors):
        got = points[point.id]
        assert got["max_dynamic_deflection_m"] == pytest.approx(dynamic, rel=1e-9, abs=0.0), point.id
        assert got["amplification_factor"] == pytest.approx(factor, rel=1e-9, abs=0.0), point.id


@needs_ros
def test_external_vehicle_whole_crossing_equals_in_process(ros_environment, tmp_path):
    scenario_path = write_scenario(tmp_path / "external.yaml")
    summary = run_bridge_and_client(ros_environment, tmp_path, scenario_path)
    assert_summary_matches_in_process(summary, scenario_path, window_steps=None)  # the scenario's W: 0


@needs_ros
def test_external_vehicle_step_by_step_equals_in_process(ros_environment, tmp_path):
    scenario_path = write_scenario(tmp_path / "external.yaml")
    summary = run_bridge_and_client(ros_environment, tmp_path, scenario_path, window_steps=1)
    assert_summary_matches_in_process(summary, scenario_path, window_steps=1)


def test_the_client_is_short_and_independent_of_the_project():
    source = CLIENT.read_text()
    assert len(source.splitlines()) < 250
    imported = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            imported.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, "relative import"
            imported.add(node.module.split(".")[0])
    assert not imported & {"vbi", "vbi_common", "bridge_sim", "vehicle_sim", "test"}, imported
    assert imported <= {"argparse", "collections", "json", "signal", "sys", "time", "uuid", "numpy", "scipy",
                        "rclpy", "std_msgs", "sensor_msgs"}, imported
    assert "importlib" not in source and "__import__" not in source


def tyre_load_series(bag: Path, vehicle: str) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (ns) and contact forces N = -P (samples, tyres) of a vehicle's tyre_loads stream in an MCAP log,
    decoded with mcap-ros2-support."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    stamps, forces = [], []
    with open(bag, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, _, _, message in reader.iter_decoded_messages(topics=[f"/vehicle/{vehicle}/tyre_loads"],
                                                              log_time_order=True):
            stamps.append(message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec)
            forces.append(list(message.effort))
    return np.array(stamps), np.array(forces)


@needs_ros
def test_external_sprung_mass_on_a_rough_road_matches_vbi_run(ros_environment, tmp_path):
    """Issue 22, item 23 and the acceptance: a vehicle with dynamics, written from docs/protocol.md, on the road the
    bridge publishes (a rough road, run in over an approach, a single ``vehicle:`` whose hello gives its speed),
    gives vbi run's tyre loads and the in-process solution's deflections to 1e-9."""
    scenario_path = write_rough_scenario(tmp_path / "rough.yaml")
    loads_path = tmp_path / "client_loads.npy"
    summary = run_bridge_and_client(ros_environment, tmp_path, scenario_path,
                                    sprung_mass_client(output=str(loads_path)))
    scenario = load_scenario(scenario_path)
    assert summary["speed_m_s"] == SPEED_M_S
    assert_summary_matches_in_process(summary, scenario_path, window_steps=None, speed_m_s=SPEED_M_S)
    (reference,) = solve_crossings(build_crossing_model(scenario), [SPEED_M_S])
    loads = np.load(loads_path)
    static = SPRUNG["mass_kg"] * 9.81
    assert loads.shape == reference.tyre_loads_n.shape
    # the road moves the loads well away from the static load: a test of the road under the tyre
    assert np.abs(reference.tyre_loads_n + static).max() > 0.05 * static
    assert np.abs(loads - reference.tyre_loads_n).max() <= 1e-9 * static

    bag = tmp_path / "vbi_run.mcap"
    run = subprocess.run([sys.executable, "-m", "vbi.cli", "run", str(scenario_path), "--bag", str(bag),
                          "--speed-m-s", repr(SPEED_M_S)], env=ros_environment, capture_output=True, text=True,
                         timeout=TIMEOUT_S)
    assert run.returncode == 0, run.stdout + run.stderr
    stamps, forces = tyre_load_series(bag, "vehicle")
    dt_ns = round(scenario.solver.time_step_s * 1e9)
    samples = stamps // dt_ns
    assert samples.size > 100 and np.array_equal(stamps, samples * dt_ns)
    assert np.abs(forces[:, 0] + loads[samples, 0]).max() <= 1e-9 * static


@needs_ros
def test_rejected_hellos_leave_the_bridge_waiting(ros_environment, tmp_path):
    """Issue 22, item 22: a hello with the wrong tyre count or names is rejected in a status naming the vehicle
    (the client gives up with the bridge's one-line reason) and the bridge waits for a valid one."""
    scenario_path = write_scenario(tmp_path / "external.yaml")
    command, run_id, summary_path = bridge_command(tmp_path, scenario_path)
    wrong = {"count": constant_force_client(tyres="force_1", **{"loads-n": "-1e5", "x-offsets-m": "0"}),
             "names": constant_force_client(tyres="front,rear")}
    with Processes(ros_environment, tmp_path) as processes:
        processes.start("bridge", command)
        for name, options in wrong.items():
            assert processes.start(name, client_command({**options, "run-id": run_id})).wait(TIMEOUT_S) == 1
        processes.start("client", client_command({**constant_force_client(), "run-id": run_id}))
        codes = {name: process.wait(timeout=TIMEOUT_S) for name, process in processes.processes.items()}
        report = processes.report()
        reasons = {name: final_line(processes.output(name))["reason"] for name in wrong}
    assert codes == {"bridge": 0, "count": 1, "names": 1, "client": 0}, report
    assert reasons["count"] == ("the bridge rejected this vehicle: vehicle 'ext' has 1 tyres (force_1), the "
                                "scenario gives it 2"), report
    assert reasons["names"] == ("the bridge rejected this vehicle: vehicle 'ext' names its tyres front, rear; the "
                                "scenario's are force_1, force_2 (tyre_names: these, in this order)"), report
    summary = json.loads(summary_path.read_text())
    assert summary["state"] == "finished" and summary["dropped"]["rejected_hello"] >= 2, report


@needs_ros
def test_heartbeats_while_the_bridge_waits_and_an_interrupted_status_on_sigint(ros_environment, tmp_path):
    """Issue 22, item 24: while the bridge waits (here for stream subscribers that never come) its heartbeats
    keep a joined vehicle with a short timeout alive; on SIGINT the client (rclpy's handler off, its own on)
    still publishes ``interrupted``, which ends the bridge's run naming it."""
    scenario_path = write_scenario(tmp_path / "external.yaml")
    command, run_id, summary_path = bridge_command(tmp_path, scenario_path, wait_for_subscribers=1,
                                                   startup_timeout_s=TIMEOUT_S)
    with Processes(ros_environment, tmp_path) as processes:
        processes.start("bridge", command)
        client = processes.start("client", client_command({**constant_force_client(**{"timeout-s": "4"}),
                                                           "run-id": run_id}))
        processes.wait_for_line("bridge", f"vehicle '{VEHICLE}' joined")
        # "waiting for the awaited subscriptions" is logged 2 s after the start, then every 5 s: by the second
        # line the client has heard nothing but heartbeats for longer than its timeout
        processes.wait_for_line("bridge", "waiting for the awaited subscriptions", count=2)
        assert client.poll() is None, processes.report()
        client.send_signal(signal.SIGINT)
        codes = {name: process.wait(timeout=TIMEOUT_S) for name, process in processes.processes.items()}
        report = processes.report()
        final = final_line(processes.output("client"))
    assert codes == {"bridge": 1, "client": 1}, report
    assert final["state"] == "interrupted" and final["reason"] == f"signal {int(signal.SIGINT)}", report
    summary = json.loads(summary_path.read_text())
    assert summary["reason"] == f"vehicle '{VEHICLE}' interrupted: signal {int(signal.SIGINT)}", report
