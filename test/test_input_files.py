"""Input files and lengths the user can get wrong (issue 16, cases 6, 13 and 15): a scenario or road CSV that is
not a regular file, too large or an alias bomb; a road too short for its check plot or too long to allocate; a
measured road shorter than the crossing; tyres that leave the road. Each is one line (exit 2, nothing written)
or, for contact loss, one warning line."""

import contextlib
import json
import os
import socket
import tempfile
import tracemalloc

import numpy as np
import pytest
import yaml

from test.cli_support import run_cli, run_vbi
from test.conftest import PAPER_SCENARIO
from vbi import studies
from vbi.coupling import build_crossing_model, solve_crossings
from vbi_common.errors import InputError, ScenarioError
from vbi_common.input_files import MAX_SCENARIO_BYTES, MAX_YAML_NODES, YamlLimitError, _Yaml12Loader, read_yaml
from vbi_common.scenario import load_scenario, with_overrides
from vehicle_sim.road import generate_profile
from vehicle_sim.road_profile import MAX_PROFILE_CSV_BYTES, MAX_ROAD_STATIONS, load_profile_csv, station_count
from vehicle_sim.road_spectrum import estimate_spectra

PAPER = PAPER_SCENARIO.read_text()
WAIT_S = 60.0






def one_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


def scenario_file(tmp_path, text, name="s.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# --- case 6: the scenario file -------------------------------------------------------------------------------


@contextlib.contextmanager
def special_file(kind, folder):
    """A FIFO, a character device or a listening Unix socket."""
    if kind == "character device":
        yield "/dev/zero"
        return
    path = os.path.join(folder, kind.split()[-1])
    if kind == "FIFO":
        os.mkfifo(path)
        yield path
        return
    with socket.socket(socket.AF_UNIX) as server:
        server.bind(path)
        server.listen()
        yield path


@pytest.mark.parametrize("kind", ["FIFO", "character device", "socket"])
def test_scenario_that_is_not_a_regular_file_is_one_line(kind):
    with tempfile.TemporaryDirectory(dir="/tmp") as folder, special_file(kind, folder) as path:
        code, stderr = run_vbi("vehicle-modes", path, timeout_s=WAIT_S)
    assert code == 2
    assert one_line(stderr) == f"vbi: error: {path}: is a {kind}, not a regular file; expected a scenario YAML file"


def test_oversized_scenario_is_refused_before_reading(tmp_path, capsys):
    path = tmp_path / "huge.yaml"
    with open(path, "wb") as handle:
        handle.truncate(100 * 2**20)
    out = tmp_path / "road.csv"
    code, _, stderr = run_cli(["road", path, "--length-m", "10", "--out", out], capsys)
    assert code == 2 and not out.exists()
    assert one_line(stderr).endswith(
        f"{path}: scenario YAML file is 104,857,600 bytes, at most 4,194,304 bytes (4 MiB)")


def test_scenario_at_the_size_limit_loads(tmp_path):
    padding = MAX_SCENARIO_BYTES - len(PAPER.encode()) - 2
    path = scenario_file(tmp_path, PAPER + "#" + "x" * padding + "\n")
    assert path.stat().st_size == MAX_SCENARIO_BYTES
    assert load_scenario(path).bridge.span_lengths_m == [26.4, 26.4, 26.4]
    path.write_text(PAPER + "#" + "x" * (padding + 1) + "\n")
    with pytest.raises(ScenarioError, match="4,194,305 bytes, at most 4,194,304 bytes"):
        load_scenario(path)


def billion_laughs(levels: int = 9) -> str:
    text = 'laughs:\n  a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n'
    for previous, name in zip("abcdefgh", "bcdefghi"[: levels - 1]):
        text += f"  {name}: &{name} [" + ", ".join([f"*{previous}"] * 9) + "]\n"
    return text


def test_alias_bomb_is_refused_before_it_is_built(tmp_path):
    """The document repeats 9^9 strings through aliases; the old loader built it in no time (shared lists), and
    validating its repr for the error message never ended."""
    path = scenario_file(tmp_path, billion_laughs() + PAPER.replace("name: paper_three_span", "name: *i"))
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    assert str(error.value) == (
        f"{path}: YAML document exceeds 100,000 nodes at line 7 (an alias counts as the nodes it repeats); "
        "at most 100,000 allowed")


def test_node_limit_counts_every_node_and_alias():
    assert len(read_yaml("[" + "0, " * (MAX_YAML_NODES - 1) + "]")) == MAX_YAML_NODES - 1
    with pytest.raises(YamlLimitError, match="exceeds 100,000 nodes"):
        read_yaml("[" + "0, " * MAX_YAML_NODES + "]")
    assert len(read_yaml(billion_laughs(5))["laughs"]["e"]) == 9
    with pytest.raises(YamlLimitError):
        read_yaml(billion_laughs(6))


def test_anchors_and_aliases_still_work(tmp_path, paper_scenario):
    text = PAPER.replace("[26.4, 26.4, 26.4]", "[&span 26.4, *span, *span]")
    assert load_scenario(scenario_file(tmp_path, text)) == paper_scenario


def test_recursive_alias_is_one_line(tmp_path):
    path = scenario_file(tmp_path, PAPER.replace("description: >", "extra: &loop [*loop]\ndescription: >"))
    with pytest.raises(ScenarioError, match=r"alias \*loop at line 3 is inside the node it repeats"):
        load_scenario(path)


def test_loader_is_libyaml_with_yaml_12_floats():
    assert issubclass(_Yaml12Loader, yaml.CSafeLoader)
    pure = type("PureYaml12Loader", (yaml.SafeLoader,),
                {"yaml_implicit_resolvers": _Yaml12Loader.yaml_implicit_resolvers})
    numbers = ("[1e-6, 14.54e10, 1454e8, -2E+3, .5, 1., 1_000, 0x10, 010, .inf, -.Inf, .nan, 1e, e5, yes, null, ~, "
               "1.0.0]")
    documents = [numbers, *(path.read_text() for path in PAPER_SCENARIO.parent.glob("*.yaml"))]
    for text in documents:
        expected = yaml.load(text, Loader=pure)
        assert repr(read_yaml(text)) == repr(expected)
    assert read_yaml(numbers)[:3] == [1e-6, 14.54e10, 1454e8]


@pytest.mark.parametrize(
    "text, where",
    [("bridge: [unclosed", "at line 1, column 18"), ("bridge: [unclosed\n", "at line 2, column 1"),
     ("a: 1\n  b: 2\n", "at line 2, column 4")],
)
def test_yaml_syntax_error_names_line_and_column(tmp_path, text, where):
    with pytest.raises(ScenarioError, match=f"YAML syntax error {where}: "):
        load_scenario(scenario_file(tmp_path, text))


# --- case 6: the road profile CSV ----------------------------------------------------------------------------


def csv_scenario(tmp_path, profile_path):
    return scenario_file(tmp_path, PAPER.replace("surface: smooth", f"surface: csv\n  profile_csv: {profile_path}"))


@pytest.mark.parametrize("kind", ["FIFO", "character device", "directory"])
def test_profile_csv_that_is_not_a_regular_file_is_one_line(kind, tmp_path, capsys):
    path = "/dev/zero" if kind == "character device" else tmp_path / "road.csv"
    if kind == "FIFO":
        os.mkfifo(path)
    elif kind == "directory":
        path.mkdir()
    code, stdout, stderr = run_cli(["simulate", csv_scenario(tmp_path, path), "--speed-m-s", "20"], capsys)
    assert code == 2 and stdout == ""
    assert one_line(stderr) == (
        f"vbi: error: {path}: is a {kind}, not a regular file; expected a road profile CSV (road.profile_csv)")


def test_oversized_profile_csv_is_refused(tmp_path):
    path = tmp_path / "road.csv"
    with open(path, "wb") as handle:
        handle.write(b"x_m,left_m,right_m\n")
        handle.truncate(MAX_PROFILE_CSV_BYTES + 1)
    with pytest.raises(InputError, match=r"road profile CSV \(road.profile_csv\) is 33,554,433 bytes, at most "
                                         r"33,554,432 bytes \(32 MiB\)"):
        load_profile_csv(path)


@pytest.mark.parametrize(
    "content, message",
    [(b"x_m,left_m,right_m\n0,0,\xff\n1,0,0\n", "is not UTF-8 text"), (None, r"road.profile_csv\) does not exist")],
)
def test_unreadable_profile_csv(tmp_path, content, message):
    path = tmp_path / "road.csv"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError, match=message):
        load_profile_csv(path)


# --- case 13: vbi road lengths -------------------------------------------------------------------------------


@pytest.mark.parametrize("length_m", ["0.05", "1", "5.11"])
def test_road_too_short_for_the_check_plot_is_one_line(length_m, tmp_path, capsys):
    out, plot = tmp_path / "r.csv", tmp_path / "F.png"
    code, _, stderr = run_cli(["road", PAPER_SCENARIO, "--length-m", length_m, "--out", out, "--plot", plot], capsys)
    assert code == 2 and list(tmp_path.iterdir()) == []
    line = one_line(stderr)
    assert line.startswith(f"vbi: error: --length-m: {float(length_m):g} m is too short for --plot")
    assert "at least 64 stations 0.02 m apart; must be at least 5.12 m" in line


def test_shortest_road_with_check_plot_and_shorter_without(tmp_path, capsys):
    out, plot = tmp_path / "r.csv", tmp_path / "F.png"
    code, stdout, _ = run_cli(["road", PAPER_SCENARIO, "--length-m", "5.12", "--out", out, "--plot", plot], capsys)
    assert code == 0 and stdout.startswith(f"{out}: 257 stations") and plot.read_bytes()[:4] == b"\x89PNG"
    code, stdout, _ = run_cli(["road", PAPER_SCENARIO, "--length-m", "0.05", "--out", out], capsys)
    assert code == 0 and stdout.startswith(f"{out}: 4 stations")
    assert load_profile_csv(out).x_m.tolist() == pytest.approx([0.0, 0.02, 0.04, 0.06])


def test_welch_segment_below_the_minimum_is_refused(paper_scenario):
    profile = generate_profile(paper_scenario.road, 10.0, 2.05)
    with pytest.raises(InputError, match=r"Welch segment of 1 m holds 50 stations 0.02 m apart, at least 64 "
                                         r"\(1.28 m\) needed"):
        estimate_spectra([profile], segment_m=1.0)
    assert estimate_spectra([profile], segment_m=1.28)["frequency_cycles_m"].size == 33


def test_road_too_long_is_refused_before_allocating(tmp_path, capsys):
    out = tmp_path / "r.csv"
    tracemalloc.start()
    try:
        code, _, stderr = run_cli(["road", PAPER_SCENARIO, "--length-m", "1e9", "--out", out], capsys)
        peak_b = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert code == 2 and not out.exists() and peak_b < 50e6
    assert one_line(stderr) == ("vbi: error: --length-m: 1e+09 m at road.sample_spacing_m = 0.02 m is 5e+10 road "
                                "stations, at most 16,777,216 (335.5 km) allowed")


def test_station_bound_is_exact():
    assert station_count((MAX_ROAD_STATIONS - 1) * 0.25, 0.25) == MAX_ROAD_STATIONS
    with pytest.raises(InputError, match="--length-m: 4.1943e\\+06 m .* is 1.68e\\+07 road stations"):
        station_count(MAX_ROAD_STATIONS * 0.25, 0.25, "--length-m")


# --- case 15 (a): a measured road shorter than the crossing ---------------------------------------------------


def write_profile(path, paper_scenario, start_m, end_m):
    road = paper_scenario.road.model_copy(update={"surface": "rough"})
    generate_profile(road, end_m - start_m, 2.05, seed=1, start_m=start_m).write_csv(path)


def test_profile_csv_shorter_than_the_crossing_is_one_line(tmp_path, paper_scenario, capsys):
    """The old code took the road as flat beyond the 0.58 m of the profile."""
    profile = tmp_path / "road.csv"
    write_profile(profile, paper_scenario, 0.0, 0.58)
    code, stdout, stderr = run_cli(["simulate", csv_scenario(tmp_path, profile), "--speed-m-s", "20"], capsys)
    assert code == 2 and stdout == ""
    assert one_line(stderr) == (
        f"vbi: error: {profile}: road.profile_csv: covers x = 0 to 0.58 m, the crossing at 20 m/s runs its tyres "
        "over x = -4.73 to 103.9 m (approach, deck and free-vibration tail); the profile must cover that range")


def test_profile_csv_covering_the_crossing_is_used(tmp_path, paper_scenario, capsys):
    profile = tmp_path / "road.csv"
    write_profile(profile, paper_scenario, -4.74, 104.0)
    code, stdout, stderr = run_cli(["simulate", csv_scenario(tmp_path, profile), "--speed-m-s", "20", "--json"], capsys)
    assert code == 0 and stderr == ""
    assert all(point["amplification_factor"] > 1.0 for point in json.loads(stdout)["points"])
    write_profile(profile, paper_scenario, -4.74, 103.9)
    code, _, stderr = run_cli(["simulate", csv_scenario(tmp_path, profile), "--speed-m-s", "20"], capsys)
    assert code == 2 and "covers x = -4.74 to 103.9" in one_line(stderr)


# --- case 15 (b): tyres that leave the road -------------------------------------------------------------------


def rough_scenario(tmp_path, road_class):
    text = PAPER.replace("surface: smooth", "surface: rough").replace("roughness_class: damaged",
                                                                      f"roughness_class: {road_class}")
    return scenario_file(tmp_path, text, f"class_{road_class}.yaml")


def test_contact_loss_is_the_first_upward_tyre_load(paper_scenario):
    """ISO class H at 20 m/s: a tyre's load turns upward within 0.1 s (the road's rms above 0.5 cycles/m, 10 Hz at
    20 m/s, is 71 mm, above every tyre's static deflection of 39 mm); class A keeps every load downward."""
    heavy = with_overrides(paper_scenario, road={"surface": "rough", "roughness_class": "H"})
    (result,) = solve_crossings(build_crossing_model(heavy), [20.0])
    tyre, time_s = result.contact_loss
    sample = int(np.flatnonzero(result.times_s == time_s)[0])
    column = [t.name for t in result.model.vehicle.tyres].index(tyre)
    assert 0.0 < time_s < 0.1
    assert result.tyre_loads_n[sample, column] > 0.0 and np.all(result.tyre_loads_n[:sample] <= 0.0)
    light = with_overrides(paper_scenario, road={"surface": "rough", "roughness_class": "A"})
    (result,) = solve_crossings(build_crossing_model(light), [20.0])
    assert result.contact_loss is None and result.tyre_loads_n.max() < 0.0


def test_simulate_warns_of_contact_loss(tmp_path, capsys):
    code, stdout, stderr = run_cli(["simulate", rough_scenario(tmp_path, "H"), "--speed-m-s", "20", "--json"], capsys)
    assert code == 0
    loss = json.loads(stdout)["contact_loss"]
    assert set(loss) == {"tyre", "time_s"}
    assert one_line(stderr) == (
        f"vbi: warning: tyre {loss['tyre']} leaves the road at t = {loss['time_s']:.3f} s (its load turns upward); "
        "the linear model cannot represent contact loss, so the results after that are not physical")
    code, stdout, stderr = run_cli(["simulate", rough_scenario(tmp_path, "A"), "--speed-m-s", "20", "--json"], capsys)
    assert code == 0 and stderr == "" and json.loads(stdout)["contact_loss"] is None


def test_campaign_counts_crossings_with_contact_loss(tmp_path, capsys):
    out = tmp_path / "H"
    code, _, stderr = run_cli(["campaign", rough_scenario(tmp_path, "H"), "--speeds-m-s", "20", "--profiles", "1",
                               "--out", out, "--quiet"], capsys)
    assert code == 0
    assert one_line(stderr) == (
        "vbi: warning: in 1 of 1 crossings a tyre leaves the road (its load turns upward); the linear model cannot "
        "represent contact loss, so their results are not physical (summary.json: contact_loss_crossings per speed)")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["contact_loss_crossings"] == 1 and summary["speeds"][0]["contact_loss_crossings"] == 1
    out = tmp_path / "A"
    code, _, stderr = run_cli(["campaign", rough_scenario(tmp_path, "A"), "--speeds-m-s", "20", "--profiles", "1",
                               "--out", out, "--quiet"], capsys)
    assert code == 0 and stderr == ""
    assert json.loads((out / "summary.json").read_text())["contact_loss_crossings"] == 0


# --- clean-up: the campaign keeps no file-backed AF array ------------------------------------------------------


def test_campaign_needs_no_scratch_file(paper_scenario, tmp_path, monkeypatch):
    """Statistics and plots come from the running statistics and the seeds; no temporary file is opened."""

    def refused(*args, **kwargs):
        raise AssertionError("a temporary file was opened")

    monkeypatch.setattr(tempfile, "TemporaryFile", refused)
    small = with_overrides(paper_scenario, solver={"time_step_s": 0.005}, crossing={"free_vibration_tail_s": 0.1})
    result = studies.run_campaign(small, np.array([20.0, 25.0]), 2, 0, "rough", workers=1, progress=False,
                                  af_csv=tmp_path / "af.csv")
    assert not hasattr(result, "amplification_factors") and result.complete
    written = studies.write_campaign(result, tmp_path, "small")
    assert sorted(path.name for path in written) == ["af.csv", "af_statistics.png", "af_vs_speed.png", "summary.json"]
