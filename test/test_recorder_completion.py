"""The recorder completes every run it should (issue 22, item 25): a recorder, the bridge node and two external
vehicles (test/external_vehicle_client.py), each its own process, run after run; every run closes a complete log.

A producer may exit before the recorder has discovered it (seen as 1 run in 3-8 ending in NAME.incomplete.mcap
with every sample there): producers stay alive until the recorder's status lists them in ``ended``.
"""

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from test.conftest import PAPER_SCENARIO, ROOT
from vbi_common.files import incomplete_path

CLIENT = ROOT / "test" / "external_vehicle_client.py"
FORCES = [(0.0, 100e3), (-4.0, 80e3)]  # (x offset m, downward load N)
VEHICLES = {"ext_a": (2.0, "+x"), "ext_b": (5.0, "-x")}  # name: (lane offset m, direction)
SPEED_M_S = 20.0
RUN_TIMEOUT_S = 300.0


def write_scenario(path: Path) -> Path:
    paper = yaml.safe_load(PAPER_SCENARIO.read_text())
    scenario = {key: paper[key] for key in ("bridge", "crossing", "road", "sensors", "solver")}
    scenario["name"] = "two_external_vehicles"
    scenario["traffic"] = [
        {"name": name, "lane_offset_m": lane, "direction": direction, "entry_time_s": 0.0, "speed_m_s": SPEED_M_S,
         "vehicle": {"model": "constant_forces",
                     "forces": [{"x_offset_m": offset, "load_n": load} for offset, load in FORCES]}}
        for name, (lane, direction) in VEHICLES.items()]
    path.write_text(yaml.safe_dump(scenario, sort_keys=False))
    return path


def commands(folder: Path, scenario: Path) -> dict[str, list[str]]:
    run_id = f"completion_{folder.name}"
    node = [sys.executable, "-m"]
    parameters = {
        "recorder_node": {"scenario": scenario, "output": folder / "run.mcap",
                          "summary_path": folder / "recorder.json"},
        "bridge_node": {"scenario": scenario, "run_id": run_id, "low_latency": "false",
                        "summary_path": folder / "bridge.json"},
    }
    found = {name: [*node, f"vbi.ros.{name}", "--ros-args",
                    *(item for key, value in values.items() for item in ("-p", f"{key}:={value}"))]
             for name, values in parameters.items()}
    for name in VEHICLES:
        options = {"vehicle": name, "run-id": run_id, "tyres": ",".join(f"force_{i + 1}" for i in range(len(FORCES))),
                   "loads-n": ",".join(repr(-load) for _, load in FORCES),  # positive upwards: pressing down is < 0
                   "x-offsets-m": ",".join(repr(offset) for offset, _ in FORCES), "speed-m-s": repr(SPEED_M_S),
                   "timeout-s": "60"}
        found[name] = [sys.executable, str(CLIENT), *(f"--{key}={value}" for key, value in options.items())]
    return found


def run_once(environment: dict, folder: Path) -> None:
    """One run, all processes started at once (the recorder is not given a head start): every process exits 0,
    the log is complete and holds every message the bridge published."""
    folder.mkdir()
    scenario = write_scenario(folder / "scenario.yaml")
    processes, logs, codes = {}, {}, {}
    try:
        for name, command in commands(folder, scenario).items():
            logs[name] = folder / f"{name}.log"
            processes[name] = subprocess.Popen(command, env=environment, cwd=ROOT, stdout=open(logs[name], "w"),
                                               stderr=subprocess.STDOUT)
        deadline = time.monotonic() + RUN_TIMEOUT_S
        for name, process in processes.items():
            codes[name] = process.wait(timeout=max(deadline - time.monotonic(), 1.0))
    finally:
        for process in processes.values():
            if process.poll() is None:
                process.kill()
                process.wait()
    report = "\n".join(f"--- {name} (exit {codes.get(name)}) ---\n{path.read_text(errors='replace')[-3000:]}"
                       for name, path in logs.items())
    assert codes == dict.fromkeys(processes, 0), report
    assert (folder / "run.mcap").exists() and not incomplete_path(folder / "run.mcap").exists(), report
    recorded = json.loads((folder / "recorder.json").read_text())["per_topic"]
    published = json.loads((folder / "bridge.json").read_text())["published"]
    assert published and all(recorded[topic] == count for topic, count in published.items()), report


def run_many(environment: dict, folder: Path, runs: int) -> None:
    """``runs`` runs one after another (each is run even after one failed, to count them): all complete."""
    incomplete = []
    for index in range(runs):
        try:
            run_once(environment, folder / f"run{index:02d}")
        except AssertionError as failure:
            incomplete.append(f"run {index}: {str(failure)[-4000:]}")
    assert not incomplete, f"{len(incomplete)} of {runs} runs incomplete:\n" + "\n".join(incomplete)


def test_three_two_vehicle_runs_all_complete(ros_environment, tmp_path):
    run_many(ros_environment, tmp_path, 3)


@pytest.mark.slow
def test_twenty_two_vehicle_runs_all_complete(ros_environment, tmp_path):
    """The acceptance of issue 22: 20 runs in a loop, no .incomplete.mcap (about 5 min on 2 busy cores)."""
    run_many(ros_environment, tmp_path, 20)
