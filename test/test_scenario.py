"""Scenario loading: the paper's data, the default sensor points, and one-line errors for bad input."""

import copy
import subprocess
import sys

import pytest

from test.conftest import PAPER_SCENARIO
from vbi_common.errors import ScenarioError
from vbi_common.input_files import read_yaml
from vbi_common.scenario import load_scenario, parse_scenario


@pytest.fixture(scope="module")
def paper_data():
    return read_yaml(PAPER_SCENARIO.read_text())


def test_paper_values(paper_scenario):
    bridge = paper_scenario.bridge
    assert bridge.span_lengths_m == [26.4, 26.4, 26.4]
    assert (bridge.width_m, bridge.thickness_m, bridge.youngs_modulus_pa) == (10.7, 0.95, 14.54e10)
    assert (bridge.poisson_ratio, bridge.mass_per_area_kg_m2) == (0.3, 2375.0)
    basis = bridge.modal_basis
    assert (basis.longitudinal_terms, basis.transverse_terms, basis.modes) == (9, 5, 13)
    assert (bridge.damping.ratio_a, bridge.damping.ratio_b) == (0.02, 0.02)
    vehicle = paper_scenario.vehicle
    assert (vehicle.a1_m, vehicle.a2_m, vehicle.d_m, vehicle.s_m) == (3.153, 1.577, 2.05, 1.41)
    assert (vehicle.ms_kg, vehicle.k2_n_m, vehicle.cs2_n_s_m) == (17000.0, 1.57e6, 35e3)


def test_default_sensor_points_follow_figure_6(paper_scenario):
    points = {point.id: point for point in paper_scenario.sensor_points}
    assert sorted(points) == list(range(1, 10))
    for span, ids in enumerate([(1, 2, 3), (4, 5, 6), (7, 8, 9)]):
        for point_id, y in zip(ids, (0.0, 5.35, 10.7)):
            assert points[point_id].x_m == pytest.approx(13.2 + 26.4 * span)
            assert points[point_id].y_m == pytest.approx(y)


def test_sensor_points_can_be_overridden(paper_data):
    data = copy.deepcopy(paper_data)
    data["sensors"]["points"] = [{"id": 11, "x_m": 30.0, "y_m": 2.0}]
    scenario = parse_scenario(data)
    assert [(p.id, p.x_m, p.y_m) for p in scenario.sensor_points] == [(11, 30.0, 2.0)]


def test_hash_identifies_content(paper_data):
    first = parse_scenario(paper_data).content_hash()
    data = copy.deepcopy(paper_data)
    data["bridge"]["thickness_m"] = 0.96
    assert parse_scenario(copy.deepcopy(paper_data)).content_hash() == first
    assert parse_scenario(data).content_hash() != first


BAD_INPUTS = [
    ("bridge.width_m", lambda d: d["bridge"].pop("width_m"), "required field is missing"),
    ("bridge.thickness_m", lambda d: d["bridge"].__setitem__("thickness_m", "thick"), "valid number"),
    ("bridge.thickness_m", lambda d: d["bridge"].__setitem__("thickness_m", 0.0), "greater than 0"),
    ("bridge.mass_per_area_kg_m2", lambda d: d["bridge"].__setitem__("mass_per_area_kg_m2", -5.0), "greater than 0"),
    ("bridge.span_lengths_m[1]", lambda d: d["bridge"].__setitem__("span_lengths_m", [26.4, -1.0]), "greater than 0"),
    ("bridge.span_lengths_m", lambda d: d["bridge"].__setitem__("span_lengths_m", []), "at least 1"),
    ("bridge.poisson_ratio", lambda d: d["bridge"].__setitem__("poisson_ratio", 0.5), "less than 0.5"),
    ("bridge.poisson_ratio", lambda d: d["bridge"].__setitem__("poisson_ratio", -1.0), "greater than -1"),
    ("bridge.youngs_modulus_pa", lambda d: d["bridge"].__setitem__("youngs_modulus_pa", float("nan")), "finite"),
    ("bridge.colour", lambda d: d["bridge"].__setitem__("colour", "red"), "unknown key"),
    ("bridge.modal_basis.transverse_terms", lambda d: d["bridge"]["modal_basis"].__setitem__("transverse_terms", 0),
     "greater than or equal to 1"),
    ("bridge.modal_basis.longitudinal_terms",
     lambda d: d["bridge"]["modal_basis"].__setitem__("longitudinal_terms", 10000), "less than or equal to 60"),
    ("road.roughness_class", lambda d: d["road"].__setitem__("roughness_class", "awful"),
     "'good', 'ordinary', 'damaged', 'A'"),
    ("vehicle", lambda d: d.pop("vehicle"), "Field required"),
]


@pytest.mark.parametrize("field, mutate, expected", BAD_INPUTS, ids=[case[0] for case in BAD_INPUTS])
def test_bad_input_names_the_field(paper_data, field, mutate, expected):
    data = copy.deepcopy(paper_data)
    mutate(data)
    with pytest.raises(ScenarioError) as error:
        parse_scenario(data, "bad.yaml")
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith(f"bad.yaml: {field}: "), message
    assert expected in message


def test_model_level_errors_are_one_line(paper_data):
    data = copy.deepcopy(paper_data)
    data["road"]["cutoff_low_cycles_m"] = 20.0
    with pytest.raises(ScenarioError, match=r"^x.yaml: road: cutoff_low_cycles_m must be below"):
        parse_scenario(data, "x.yaml")
    data = copy.deepcopy(paper_data)
    data["crossing"]["right_tyre_offset_m"] = 9.0
    with pytest.raises(ScenarioError, match="left tyres off the deck"):
        parse_scenario(data, "x.yaml")


def test_yaml_12_floats_are_numbers(tmp_path):
    text = PAPER_SCENARIO.read_text().replace("14.54e10", "1454e8")
    path = tmp_path / "s.yaml"
    path.write_text(text)
    assert load_scenario(path).bridge.youngs_modulus_pa == 1454e8


@pytest.mark.parametrize(
    "content, expected",
    [(None, "does not exist"), ("bridge: [unclosed", "YAML syntax error at line 1"),
     ("- a\n- b\n", "must be a YAML mapping")],
)
def test_unreadable_files(tmp_path, content, expected):
    path = tmp_path / "s.yaml"
    if content is not None:
        path.write_text(content)
    with pytest.raises(ScenarioError, match=expected):
        load_scenario(path)
    with pytest.raises(ScenarioError, match="is a directory"):
        load_scenario(tmp_path)


def test_cli_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(PAPER_SCENARIO.read_text().replace("poisson_ratio: 0.3", "poisson_ratio: 0.7"))
    result = subprocess.run([sys.executable, "-m", "vbi.cli", "modes", str(bad)], capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "bridge.poisson_ratio" in lines[0] and "less than 0.5" in lines[0]
    assert "Traceback" not in result.stderr
