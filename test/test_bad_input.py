"""A corpus of malformed scenario files: every command that reads a scenario exits 2 with one line naming the
file and the field, writes nothing, and shows no traceback."""

import pytest

from test.cli_support import run_cli
from test.conftest import PAPER_SCENARIO

PAPER = PAPER_SCENARIO.read_text()


def replaced(old: str, new: str) -> str:
    assert old in PAPER, old
    return PAPER.replace(old, new)


CORPUS = [
    ("negative_span", replaced("[26.4, 26.4, 26.4]", "[26.4, -26.4, 26.4]"), "bridge.span_lengths_m[1]"),
    ("zero_span", replaced("[26.4, 26.4, 26.4]", "[0.0, 26.4]"), "bridge.span_lengths_m[0]"),
    ("no_spans", replaced("[26.4, 26.4, 26.4]", "[]"), "bridge.span_lengths_m"),
    ("span_text", replaced("[26.4, 26.4, 26.4]", "[long, 26.4]"), "bridge.span_lengths_m[0]"),
    ("zero_width", replaced("width_m: 10.7", "width_m: 0.0"), "bridge.width_m"),
    ("nan_thickness", replaced("thickness_m: 0.95", "thickness_m: .nan"), "bridge.thickness_m"),
    ("inf_modulus", replaced("youngs_modulus_pa: 14.54e10", "youngs_modulus_pa: .inf"), "bridge.youngs_modulus_pa"),
    ("negative_mass", replaced("mass_per_area_kg_m2: 2375.0", "mass_per_area_kg_m2: -2375.0"),
     "bridge.mass_per_area_kg_m2"),
    ("poisson_high", replaced("poisson_ratio: 0.3", "poisson_ratio: 0.5"), "bridge.poisson_ratio"),
    ("poisson_low", replaced("poisson_ratio: 0.3", "poisson_ratio: -1.2"), "bridge.poisson_ratio"),
    ("poisson_text", replaced("poisson_ratio: 0.3", "poisson_ratio: steel"), "bridge.poisson_ratio"),
    ("basis_zero", replaced("longitudinal_terms: 9", "longitudinal_terms: 0"), "bridge.modal_basis.longitudinal_terms"),
    ("basis_absurd", replaced("transverse_terms: 5", "transverse_terms: 100000"),
     "bridge.modal_basis.transverse_terms"),
    ("basis_float", replaced("modes: 13", "modes: 13.5"), "bridge.modal_basis.modes"),
    ("too_many_modes", replaced("modes: 13", "modes: 400"), "bridge.modal_basis"),
    ("damping_ratio", replaced("ratio_a: 0.02", "ratio_a: 1.5"), "bridge.damping.ratio_a"),
    ("damping_kind", replaced("kind: rayleigh", "kind: magic"), "bridge.damping"),
    ("unknown_key", replaced("width_m: 10.7", "width_m: 10.7\n  colour: grey"), "bridge.colour"),
    ("missing_bridge", PAPER.split("bridge:")[0] + "vehicle:" + PAPER.split("vehicle:")[1], "bridge"),
    ("missing_field", replaced("  thickness_m: 0.95\n", ""), "bridge.thickness_m"),
    ("vehicle_negative_mass", replaced("ms_kg: 17000.0", "ms_kg: -1.0"), "vehicle.ms_kg"),
    ("vehicle_zero_stiffness", replaced("ks1_n_m: 116.0e3", "ks1_n_m: 0.0"), "vehicle.ks1_n_m"),
    ("vehicle_model", replaced("model: seven_dof", "model: tank"), "vehicle"),
    ("tyres_off_deck", replaced("right_tyre_offset_m: 1.0", "right_tyre_offset_m: 9.5"), "left tyres off the deck"),
    ("road_class", replaced("roughness_class: damaged", "roughness_class: cobbled"), "road.roughness_class"),
    ("road_cutoffs", replaced("cutoff_low_cycles_m: 0.015", "cutoff_low_cycles_m: 20.0"), "cutoff_low_cycles_m"),
    ("road_spacing", replaced("sample_spacing_m: 0.02", "sample_spacing_m: 1.0"), "sample_spacing_m"),
    ("sensor_off_deck",
     replaced("  sample_rate_hz: 200.0", "  points: [{id: 1, x_m: 100.0, y_m: 1.0}]\n  sample_rate_hz: 200.0"),
     "sensors.points[0].x_m"),
    ("sensor_rate", replaced("sample_rate_hz: 200.0", "sample_rate_hz: 300.0"), "sensors.sample_rate_hz"),
    ("negative_time_step", replaced("time_step_s: 0.001", "time_step_s: -0.001"), "solver.time_step_s"),
    ("zero_tolerance", replaced("tolerance: 1.0e-6", "tolerance: 0.0"), "solver.tolerance"),
    ("negative_window", replaced("window_steps: 0 ", "window_steps: -4 "), "solver.window_steps"),
    ("yaml_syntax", PAPER.replace("bridge:", "bridge: [unclosed", 1), "YAML syntax error"),
    ("yaml_list", "- just\n- a list\n", "must be a YAML mapping"),
    ("empty_file", "", "must be a YAML mapping"),
    ("road_seed_huge", replaced("  seed: 0\n", f"  seed: {2**32}\n"), "road.seed"),
    ("road_seed_negative", replaced("  seed: 0\n", "  seed: -1\n"), "road.seed"),
    ("noise_density_huge",
     replaced("  sample_rate_hz: 200.0", "  sample_rate_hz: 200.0\n  noise: {displacement: {density: 1.0e308}}"),
     "sensors.noise.displacement.density"),
    ("noise_bias_huge",
     replaced("  sample_rate_hz: 200.0", "  sample_rate_hz: 200.0\n  noise: {velocity: {bias: -1.0e300}}"),
     "sensors.noise.velocity.bias"),
    *[(name, replaced("  modal_basis:", f"  {entry}\n  modal_basis:"), field) for name, entry, field in [
        ("damage_inverted", "damage: [{x_m: [46.2, 33.0], y_m: [0.0, 10.7], stiffness_factor: 0.7}]",
         "bridge.damage[0]: x_m must be"),
        ("damage_off_deck", "damage: [{x_m: [70.0, 90.0], y_m: [0.0, 10.7], stiffness_factor: 0.7}]",
         "damage[0].x_m must lie in [0, 79.2]"),
        ("damage_off_width", "damage: [{x_m: [10.0, 20.0], y_m: [-1.0, 5.0], stiffness_factor: 0.7}]",
         "damage[0].y_m must lie in [0, 10.7]"),
        ("damage_zero_factor", "damage: [{x_m: [10.0, 20.0], y_m: [0.0, 5.0], stiffness_factor: 0.0}]",
         "bridge.damage[0].stiffness_factor"),
        ("damage_stiffer", "damage: [{x_m: [10.0, 20.0], y_m: [0.0, 5.0], stiffness_factor: 1.5}]",
         "bridge.damage[0].stiffness_factor"),
        ("damage_nan", "damage: [{x_m: [10.0, .nan], y_m: [0.0, 5.0], stiffness_factor: 0.5}]",
         "bridge.damage[0].x_m[1]"),
        ("damage_three_edges", "damage: [{x_m: [1.0, 2.0, 3.0], y_m: [0.0, 5.0], stiffness_factor: 0.5}]",
         "bridge.damage[0].x_m"),
        ("damage_unknown_key", "damage: [{x_m: [1.0, 2.0], y_m: [0.0, 5.0], stiffness_factor: 0.5, depth_m: 1.0}]",
         "bridge.damage[0].depth_m"),
        ("damage_missing_factor", "damage: [{x_m: [1.0, 2.0], y_m: [0.0, 5.0]}]", "bridge.damage[0].stiffness_factor"),
        ("damage_not_a_list", "damage: {x_m: [1.0, 2.0], y_m: [0.0, 5.0], stiffness_factor: 0.5}", "bridge.damage"),
        ("temperature_frozen_modulus", "temperature: {deck_c: -80.0, modulus_coefficient_per_c: 0.02}",
         "must be positive"),
        ("temperature_hot", "temperature: {deck_c: 500.0}", "bridge.temperature.deck_c"),
        ("temperature_coefficient", "temperature: {modulus_coefficient_per_c: 0.5}",
         "bridge.temperature.modulus_coefficient_per_c"),
        ("temperature_text", "temperature: {deck_c: warm}", "bridge.temperature.deck_c"),
    ]],
    ("noise_seed_huge", replaced("  sample_rate_hz: 200.0", f"  sample_rate_hz: 200.0\n  noise: {{seed: {2**40}}}"),
     "sensors.noise.seed"),
]

COMMANDS = {
    "modes": ["modes", "{file}", "--plot", "{out}/modes.png"],
    "vehicle-modes": ["vehicle-modes", "{file}"],
    "road": ["road", "{file}", "--length-m", "100", "--out", "{out}/road.csv"],
    "simulate": ["simulate", "{file}", "--speed-m-s", "20", "--plot", "{out}/th.png"],
    "campaign": ["campaign", "{file}", "--speeds-m-s", "20:21:1", "--out", "{out}/campaign", "--quiet"],
    "run": ["run", "{file}", "--speed-m-s", "20", "--bag", "{out}/run.mcap"],
}


def assert_refused(content, template, field, tmp_path, capsys, name):
    """The scenario ``content`` given to the command ``template``: exit 2, one line naming the file and ``field``,
    no traceback, nothing written."""
    scenario = tmp_path / f"{name}.yaml"
    scenario.write_text(content)
    out = tmp_path / "out"
    out.mkdir()
    assert_one_line([part.format(file=scenario, out=out) for part in template], field, scenario, out, capsys)


def assert_one_line(argv, field, scenario, out, capsys, in_line=True):
    code, _, stderr = run_cli(argv, capsys)
    assert code == 2, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    assert field in lines[0] and (not in_line or str(scenario) in lines[0]), lines[0]
    assert list(out.iterdir()) == []


@pytest.mark.parametrize("name, content, field", CORPUS, ids=[case[0] for case in CORPUS])
@pytest.mark.parametrize("command", list(COMMANDS))
def test_bad_scenario_is_one_clear_line(name, content, field, command, tmp_path, capsys):
    assert_refused(content, COMMANDS[command], field, tmp_path, capsys, name)


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("kind", ["missing", "directory"])
def test_unreadable_scenario_path(command, kind, tmp_path, capsys):
    target = tmp_path / "nothing.yaml"
    if kind == "directory":
        target = tmp_path / "folder.yaml"
        target.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    code, _, stderr = run_cli([part.format(file=target, out=out) for part in COMMANDS[command]], capsys)
    assert code == 2
    assert ("does not exist" if kind == "missing" else "is a directory") in stderr
    assert str(target) in stderr and list(out.iterdir()) == []


#: Sizes the schema allows but no machine holds: refused before any work by every command that solves a crossing,
#: naming the field to blame (issue 16, case 4).
SIZE_CORPUS = [
    ("time_step_tiny", replaced("time_step_s: 0.001", "time_step_s: 1.0e-7"), "solver.time_step_s = 1e-07"),
    ("tail_huge", replaced("free_vibration_tail_s: 1.0", "free_vibration_tail_s: 1.0e6"),
     "crossing.free_vibration_tail_s = 1e+06"),
    ("approach_huge", replaced("approach_length_m: 0.0", "approach_length_m: 1.0e6"),
     "crossing.approach_length_m = 1e+06"),
    ("road_spacing_tiny", replaced("sample_spacing_m: 0.02", "sample_spacing_m: 1.0e-7"),
     "road.sample_spacing_m = 1e-07"),
]

#: Scenarios the schema accepts whose model cannot be built: the same line from every command that builds it
#: (issue 16, case 8).
MODEL_CORPUS = [
    ("spans_1000_m", replaced("[26.4, 26.4, 26.4]", "[1000.0, 1000.0]"), "bridge.damping: the Rayleigh fit"),
]
#: ... and one that only a command solving a crossing meets (vbi modes does not use the time step).
MODEL_CORPUS_SOLVING = [
    ("mode_too_fast",
     replaced("time_step_s: 0.001", "time_step_s: 0.05").replace("sample_rate_hz: 200.0", "sample_rate_hz: 20.0"),
     "solver.time_step_s = 0.05 s is above the period of the bridge mode"),
]

SOLVING = {name: COMMANDS[name] for name in ("simulate", "campaign", "run")}


@pytest.mark.parametrize("name, content, field", SIZE_CORPUS, ids=[case[0] for case in SIZE_CORPUS])
@pytest.mark.parametrize("command", list(SOLVING))
def test_a_crossing_too_big_is_refused_before_any_work(name, content, field, command, tmp_path, capsys):
    assert_refused(content, SOLVING[command], field, tmp_path, capsys, name)


@pytest.mark.parametrize("command", list(SOLVING))
def test_a_speed_too_slow_for_memory_names_the_speed(command, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    argv = [part.format(file=PAPER_SCENARIO, out=out) for part in SOLVING[command]]
    option = "--speeds-m-s" if command == "campaign" else "--speed-m-s"
    argv[argv.index(option) + 1] = "0.01"
    assert_one_line(argv, f"{option} = 0.01: a crossing at 0.01 m/s takes 8,394,000 steps", PAPER_SCENARIO, out,
                    capsys, in_line=False)


@pytest.mark.parametrize("name, content, field, command", [
    *[(*case, command) for case in MODEL_CORPUS for command in ["modes", *SOLVING]],
    *[(*case, command) for case in MODEL_CORPUS_SOLVING for command in SOLVING],
], ids=lambda value: value if isinstance(value, str) and len(value) < 20 else "")
def test_a_model_that_cannot_be_built_is_one_line_everywhere(name, content, field, command, tmp_path, capsys):
    assert_refused(content, COMMANDS[command], field, tmp_path, capsys, name)


def test_a_singular_plate_names_the_spans(tmp_path, capsys):
    scenario = tmp_path / "long.yaml"
    scenario.write_text(replaced("[26.4, 26.4, 26.4]", "[1.0e5, 1.0e5]"))
    out = tmp_path / "out"
    out.mkdir()
    assert_one_line(["modes", str(scenario)], "bridge.span_lengths_m: the plate eigenproblem (eq 13) is numerically "
                    "singular", scenario, out, capsys)
    assert_one_line(["simulate", str(scenario), "--speed-m-s", "20"], "bridge.span_lengths_m = [100000.0, 100000.0]: "
                    "a crossing at 20 m/s takes 10,001,237 steps", scenario, out, capsys)


@pytest.mark.parametrize("command, option, value, allowed", [
    ("simulate", "--speed-m-s", "1e-300", "must be 0.01 to 500 m/s"),
    ("simulate", "--speed-m-s", "600", "must be 0.01 to 500 m/s"),
    ("run", "--speed-m-s", "nan", "must be 0.01 to 500 m/s"),
    ("simulate", "--seed", str(2**63), "must be 0 to 4294967295"),
    ("road", "--seed", str(2**32), "must be 0 to 4294967295"),
    ("campaign", "--seed", str(2**63), "must be 0 to 4294967295"),
    ("run", "--seed", str(2**63), "must be 0 to 4294967295"),
])
def test_command_line_values_are_bounded(command, option, value, allowed, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    argv = [part.format(file=PAPER_SCENARIO, out=out) for part in COMMANDS[command]]
    if option in argv:
        argv[argv.index(option) + 1] = value
    else:
        argv += [option, value]
    code, _, stderr = run_cli(argv, capsys)
    assert code == 2 and f"argument {option}: {allowed}" in stderr and "Traceback" not in stderr
    assert list(out.iterdir()) == []


def test_the_node_suite_refuses_more_sensor_points_than_it_publishes(tmp_path, capsys):
    points = "\n".join(f"    - {{id: {index + 1}, x_m: {1.0 + index % 78:.1f}, y_m: {0.01 * (index // 78):.2f}}}"
                       for index in range(1001))
    scenario = tmp_path / "points.yaml"
    scenario.write_text(PAPER.replace("sensors:\n", f"sensors:\n  points:\n{points}\n", 1))
    out = tmp_path / "out"
    out.mkdir()
    assert_one_line(["run", str(scenario), "--speed-m-s", "20", "--bag", str(out / "run.mcap")],
                    "sensors.points: the node suite publishes 3 topics per point, at most 1,000 points, got 1,001",
                    scenario, out, capsys)


def test_a_huge_bad_value_is_shown_shortened(tmp_path, capsys):
    scenario = tmp_path / "list.yaml"
    scenario.write_text(replaced("thickness_m: 0.95", f"thickness_m: {list(range(50_000))}"))
    code, _, stderr = run_cli(["modes", str(scenario)], capsys)
    assert code == 2 and "bridge.thickness_m" in stderr and len(stderr) < 400


@pytest.mark.parametrize("command, option, target", [
    ("road", "--out", "/proc/road.csv"),
    ("road", "--out", ""),
    ("road", "--out", "{out}"),
    ("road", "--plot", "/proc/road.png"),
    ("modes", "--plot", "/proc/modes.png"),
    ("modes", "--plot", "{out}/sub/modes.png"),
    ("simulate", "--plot", "/proc/th.png"),
    ("simulate", "--plot", "{out}/folder.png"),
    ("run", "--bag", "/proc/run.mcap"),
    ("run", "--bag", "{out}/folder.mcap"),
    ("run", "--bag", ""),
])
def test_an_output_location_that_cannot_be_written_is_refused_before_any_work(command, option, target, tmp_path,
                                                                              capsys):
    """Checked before any work (issue 16, case 7): root may write where permissions say no, so the probe is a file
    created and removed in the folder; /proc refuses it even to root."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "folder.png").mkdir()
    (out / "folder.mcap").mkdir()
    argv = [part.format(file=PAPER_SCENARIO, out=out) for part in COMMANDS[command]]
    if option in argv:
        argv[argv.index(option) + 1] = target.format(out=out)
    else:
        argv += [option, target.format(out=out)]
    code, stdout, stderr = run_cli(argv, capsys)
    assert code == 2 and len(stderr.strip().splitlines()) == 1 and f"{option}:" in stderr, stderr
    assert "Traceback" not in stderr and stdout == ""
    assert sorted(path.name for path in out.iterdir()) == ["folder.mcap", "folder.png"]
