"""Issue 21 items 2, 7 and 8: a key given twice anywhere in a scenario, study, vehicle file or topics file is one line
naming it (exit 2, nothing written); traffic names are ROS topic tokens (as rclpy's own validator says); vehicle-modes,
road and campaign on a traffic scenario answer without a traceback."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import yaml

from test.cli_support import run_cli
from test.conftest import PAPER_SCENARIO
from vbi_common.errors import ScenarioError
from vbi_common.input_files import read_yaml
from vbi_common.scenario import ROS_NAME_TOKEN, load_scenario

PAPER = PAPER_SCENARIO.read_text()
TRAFFIC = PAPER_SCENARIO.parent / "three_vehicle_traffic.yaml"
FIVE_AXLE = PAPER_SCENARIO.parent / "vehicles" / "five_axle_articulated.yaml"


def assert_one_line(argv, needle, capsys, out=None):
    code, stdout, stderr = run_cli(argv, capsys)
    lines = stderr.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in stderr, stderr
    assert needle in lines[0], lines[0]
    if out is not None:
        assert list(out.iterdir()) == []
    return lines[0]


@pytest.mark.parametrize("text, key, line", [
    ("a: 1\nb: 2\na: 3\n", "'a'", 3),
    ("top:\n  inner: 1\n  inner: 2\n", "'inner'", 3),
    ("state: {healthy: {}, healthy: {damage: []}}\n", "'healthy'", 1),
    ("- {x: 1, x: 1}\n", "'x'", 1),
    ("1: a\n1.0: b\n", "1.0", 2),
])
def test_a_repeated_key_is_refused_with_its_line(text, key, line):
    with pytest.raises(yaml.YAMLError, match=rf"duplicate key {key} at line {line}, column \d+ \(first at line \d+\)"):
        read_yaml(text)


@pytest.mark.parametrize("text, expected", [
    ("a: 1\nb: 1\n", {"a": 1, "b": 1}),                          # equal values under other keys
    ("a: {x: 1}\nb: {x: 1}\n", {"a": {"x": 1}, "b": {"x": 1}}),  # one key in two mappings
    ("base: &b {x: 1, y: 2}\nc:\n  <<: *b\n  x: 3\n", {"base": {"x": 1, "y": 2}, "c": {"x": 3, "y": 2}}),  # a merge
    ("[1, 1, 1]\n", [1, 1, 1]),                                   # a list repeats values, not keys
])
def test_what_is_not_a_repeated_key_still_reads(text, expected):
    assert read_yaml(text) == expected


SCENARIO_REPEATS = [
    ("section", PAPER.replace("solver:\n", "solver:\n  time_step_s: 0.002\nsolver:\n", 1), "'solver'"),
    ("field", PAPER.replace("  width_m: 10.7\n", "  width_m: 10.7\n  width_m: 12.0\n", 1), "'width_m'"),
    ("nested", PAPER.replace("    modes: 13 ", "    modes: 13\n    modes: 20 ", 1), "'modes'"),
]


@pytest.mark.parametrize("name, content, key", SCENARIO_REPEATS, ids=[case[0] for case in SCENARIO_REPEATS])
@pytest.mark.parametrize("command", [["modes", "{file}"], ["simulate", "{file}", "--speed-m-s", "20"],
                                     ["vehicle-modes", "{file}"],
                                     ["road", "{file}", "--length-m", "100", "--out", "{out}/road.csv"],
                                     ["run", "{file}", "--speed-m-s", "20", "--bag", "{out}/run.mcap"]])
def test_a_scenario_with_a_repeated_key_is_one_line_everywhere(name, content, key, command, tmp_path, capsys):
    scenario = tmp_path / f"{name}.yaml"
    scenario.write_text(content)
    out = tmp_path / "out"
    out.mkdir()
    line = assert_one_line([part.format(file=scenario, out=out) for part in command], f"duplicate key {key}", capsys,
                           out)
    assert str(scenario) in line


def study_text(states: str, seed: str = "seed: 3\n") -> str:
    return (f"scenario: {PAPER_SCENARIO}\n{seed}factors:\n  state: {states}\n  speed_m_s: [20.0]\n"
            "  road_profiles: 1\n")


@pytest.mark.parametrize("name, text, key", [
    ("state", study_text("{healthy: {}, healthy: {damage: [{x_m: [33.0, 46.2], y_m: [0.0, 10.7], "
                         "stiffness_factor: 0.7}]}}"), "'healthy'"),
    ("seed", study_text("{healthy: {}}", "seed: 3\nseed: 4\n"), "'seed'"),
    ("factors", study_text("{healthy: {}}") + "factors: {}\n", "'factors'"),
])
def test_a_study_with_a_repeated_key_is_one_line(name, text, key, tmp_path, capsys):
    study = tmp_path / "study.yaml"
    study.write_text(text)
    out = tmp_path / "out"
    out.mkdir()
    line = assert_one_line(["dataset", str(study), "--out", str(out / "store.zarr")], f"duplicate key {key}", capsys,
                           out)
    assert str(study) in line


def test_a_vehicle_file_with_a_repeated_key_is_refused(tmp_path):
    text = FIVE_AXLE.read_text()
    assert "\n  model: linear\n" in text
    vehicle = tmp_path / "truck.yaml"
    vehicle.write_text(text.replace("\n  model: linear\n", "\n  model: linear\n  model: linear\n", 1))
    with pytest.raises(ScenarioError, match=r"truck.yaml: duplicate key 'model'"):
        load_scenario(vehicle)


def test_a_topics_file_with_a_repeated_key_or_bad_syntax_is_one_line(tmp_path):
    from vbi_common.conventions import load_conventions

    shipped = (PAPER_SCENARIO.parent / "topics.yaml").read_text()
    assert "\nqos_profiles:\n" in shipped
    repeated = tmp_path / "repeated.yaml"
    repeated.write_text(shipped + "\nqos_profiles: {}\n")
    with pytest.raises(ScenarioError, match=r"repeated.yaml: duplicate key 'qos_profiles' at line \d+"):
        load_conventions(str(repeated))
    broken = tmp_path / "broken.yaml"
    broken.write_text("clock: [\n")
    with pytest.raises(ScenarioError, match=r"broken.yaml: YAML syntax error at line 2"):
        load_conventions(str(broken))


@pytest.mark.parametrize("name", ["car", "_car", "car_1", "paper_car", "c", "a1b2", "1car", "9", "Car", "car-1",
                                  "car.1", "car/1", "car 1", "ca\u0301r", "__", "car__1"])
def test_traffic_names_are_the_topic_tokens_ros_accepts(name):
    """The scenario's rule against rclpy's own topic validator (lower-case only, as the scenario's names are)."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_topic_name import validate_topic_name

    try:
        validate_topic_name(f"/vehicle/{name}/tyre_loads")
        ros_accepts = True
    except InvalidTopicNameException:
        ros_accepts = False
    ours = bool(ROS_NAME_TOKEN.match(name))
    assert ours == (ros_accepts and name == name.lower()), name


@pytest.mark.parametrize("name", ["1car", "9", "car-1", "Truck"])
@pytest.mark.parametrize("command", [["simulate", "{file}"], ["run", "{file}", "--bag", "{out}/run.mcap"]])
def test_a_traffic_name_ros_refuses_is_one_line_before_any_node_starts(name, command, tmp_path, capsys):
    data = read_yaml(TRAFFIC.read_text())
    data["traffic"][1]["name"] = name
    scenario = tmp_path / "bad_name.yaml"
    scenario.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "out"
    out.mkdir()
    line = assert_one_line([part.format(file=scenario, out=out) for part in command], "traffic[1].name", capsys, out)
    assert "ROS topic token" in line and str(scenario) in line


def test_vehicle_modes_of_a_traffic_scenario_lists_each_vehicle(capsys):
    code, stdout, stderr = run_cli(["vehicle-modes", str(TRAFFIC), "--json"], capsys)
    assert code == 0 and "Traceback" not in stderr
    tables = json.loads(stdout)
    assert list(tables) == ["paper_car", "truck", "oncoming"]
    code, single, _ = run_cli(["vehicle-modes", str(PAPER_SCENARIO), "--json"], capsys)
    assert code == 0 and tables["paper_car"] == json.loads(single) == tables["oncoming"]
    assert len(tables["truck"]) == 8  # eight DOFs, all underdamped


def test_road_of_a_traffic_scenario_writes_every_wheel_line(tmp_path, capsys):
    out = tmp_path / "road.csv"
    code, stdout, stderr = run_cli(["road", str(TRAFFIC), "--length-m", "100", "--out", str(out)], capsys)
    assert code == 0 and "Traceback" not in stderr, stderr
    with open(out) as handle:
        rows = list(csv.reader(handle))
    # the file's comment gives the tyre lines [1.0, 3.05], [4.0, 6.05], [7.6, 9.65] m, written from the largest y down
    assert rows[0] == ["x_m", "y_9.65_m", "y_7.6_m", "y_6.05_m", "y_4_m", "y_3.05_m", "y_1_m"]
    values = np.array(rows[1:], dtype=float)
    assert values.shape == (5001, 7) and np.allclose(np.diff(values[:, 0]), 0.02)
    assert np.all(values[:, 1:].std(axis=0) > 1e-3)  # class damaged: rms of the order of 10 mm on every line
    assert_one_line(["road", str(TRAFFIC), "--length-m", "400", "--out", str(tmp_path / "r2.csv"), "--plot",
                     str(tmp_path / "r2.png")], "--plot: shows one vehicle's two tracks", capsys)
    assert not (tmp_path / "r2.csv").exists()


def test_campaign_of_a_traffic_scenario_is_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    assert_one_line(["campaign", str(TRAFFIC), "--speeds-m-s", "20:21:1", "--out", str(out / "campaign"), "--quiet"],
                    "a campaign sweeps the speed of one vehicle", capsys, out)


def lane_model(second_lane_m, second_direction, second_entry_s, second_speed_m_s):
    from vbi.coupling import build_crossing_model
    from vbi_common.scenario import with_sections

    paper = load_scenario(PAPER_SCENARIO)
    car = paper.vehicle.model_dump()
    traffic = [dict(name="first", vehicle=car, lane_offset_m=1.0, direction="+x", entry_time_s=0.0, speed_m_s=20.0),
               dict(name="second", vehicle=car, lane_offset_m=second_lane_m, direction=second_direction,
                    entry_time_s=second_entry_s, speed_m_s=second_speed_m_s)]
    return build_crossing_model(with_sections(paper, vehicle=None, traffic=traffic))


@pytest.mark.parametrize("lane_m, direction, entry_s, speed, expected", [
    # wheelbase a1 + a2 = 4.73 m: 0.1 s behind at 20 m/s is 2 m behind, inside the first car's axles
    (1.0, "+x", 0.1, 20.0, "overlap at t = 0.10 s"),
    (1.0, "+x", 1.0, 20.0, None),              # 20 m behind at the same speed: never together
    (1.0, "+x", 1.0, 40.0, "overlap at t = "),   # 20 m behind at twice the speed: it drives through the first
    (1.0, "-x", 0.0, 20.0, "meet head-on at t = 1.9"),  # closing at 40 m/s over 79.2 m less the two wheelbases
    (5.0, "+x", 0.1, 20.0, None),              # the next lane (wheel lines 5.0-7.05 m against 1.0-3.05 m)
    (5.0, "-x", 0.0, 20.0, None),
    (2.0, "-x", 0.0, 20.0, "meet head-on"),    # lanes half overlapping are one lane for the tyres
])
def test_vehicles_in_one_lane_at_once_are_named(lane_m, direction, entry_s, speed, expected):
    from vbi.coupling import lane_conflicts

    conflicts = lane_conflicts(lane_model(lane_m, direction, entry_s, speed))
    if expected is None:
        assert conflicts == []
    else:
        assert len(conflicts) == 1 and "'first' and 'second' share a lane" in conflicts[0] and expected in \
            conflicts[0], conflicts


def test_simulate_warns_of_vehicles_in_one_lane_in_one_line_each(tmp_path, capsys):
    data = read_yaml(TRAFFIC.read_text())
    data["traffic"][2]["lane_offset_m"] = 1.0  # the oncoming car into the paper car's lane
    scenario = tmp_path / "head_on.yaml"
    scenario.write_text(yaml.safe_dump(data, sort_keys=False))
    code, _, stderr = run_cli(["simulate", str(scenario), "--json"], capsys)
    warnings = [line for line in stderr.splitlines() if "warning" in line]
    assert code == 0 and len(warnings) == 1, stderr
    assert "'paper_car' and 'oncoming' share a lane and meet head-on" in warnings[0]
    code, _, stderr = run_cli(["simulate", str(TRAFFIC), "--json"], capsys)
    assert code == 0 and "warning" not in stderr
