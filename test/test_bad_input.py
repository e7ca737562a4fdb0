"""A corpus of malformed scenario files: every command that reads a scenario exits 2 with one line naming the
file and the field, writes nothing, and shows no traceback."""

import pytest

from test.conftest import PAPER_SCENARIO
from vbi.cli import main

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
    ("negative_mass", replaced("mass_per_area_kg_m2: 2375.0", "mass_per_area_kg_m2: -2375.0"), "bridge.mass_per_area_kg_m2"),
    ("poisson_high", replaced("poisson_ratio: 0.3", "poisson_ratio: 0.5"), "bridge.poisson_ratio"),
    ("poisson_low", replaced("poisson_ratio: 0.3", "poisson_ratio: -1.2"), "bridge.poisson_ratio"),
    ("poisson_text", replaced("poisson_ratio: 0.3", "poisson_ratio: steel"), "bridge.poisson_ratio"),
    ("basis_zero", replaced("longitudinal_terms: 9", "longitudinal_terms: 0"), "bridge.modal_basis.longitudinal_terms"),
    ("basis_absurd", replaced("transverse_terms: 5", "transverse_terms: 100000"), "bridge.modal_basis.transverse_terms"),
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
    ("sensor_off_deck", replaced("  sample_rate_hz: 200.0", "  points: [{id: 1, x_m: 100.0, y_m: 1.0}]\n  sample_rate_hz: 200.0"),
     "sensors.points[0].x_m"),
    ("sensor_rate", replaced("sample_rate_hz: 200.0", "sample_rate_hz: 300.0"), "sensors.sample_rate_hz"),
    ("negative_time_step", replaced("time_step_s: 0.001", "time_step_s: -0.001"), "solver.time_step_s"),
    ("zero_tolerance", replaced("tolerance: 1.0e-6", "tolerance: 0.0"), "solver.tolerance"),
    ("negative_window", replaced("window_steps: 0 ", "window_steps: -4 "), "solver.window_steps"),
    ("yaml_syntax", PAPER.replace("bridge:", "bridge: [unclosed", 1), "YAML syntax error"),
    ("yaml_list", "- just\n- a list\n", "must be a YAML mapping"),
    ("empty_file", "", "must be a YAML mapping"),
]

COMMANDS = {
    "modes": ["modes", "{file}", "--plot", "{out}/modes.png"],
    "vehicle-modes": ["vehicle-modes", "{file}"],
    "road": ["road", "{file}", "--length-m", "100", "--out", "{out}/road.csv"],
    "simulate": ["simulate", "{file}", "--speed-m-s", "20", "--plot", "{out}/th.png"],
    "campaign": ["campaign", "{file}", "--speeds-m-s", "20:21:1", "--out", "{out}/campaign", "--quiet"],
    "run": ["run", "{file}", "--speed-m-s", "20", "--bag", "{out}/run.mcap"],
}


def run_cli(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as exit_:
        code = exit_.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("name, content, field", CORPUS, ids=[case[0] for case in CORPUS])
@pytest.mark.parametrize("command", list(COMMANDS))
def test_bad_scenario_is_one_clear_line(name, content, field, command, tmp_path, capsys):
    scenario = tmp_path / f"{name}.yaml"
    scenario.write_text(content)
    out = tmp_path / "out"
    out.mkdir()
    argv = [part.format(file=scenario, out=out) for part in COMMANDS[command]]
    code, stdout, stderr = run_cli(argv, capsys)
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert str(scenario) in lines[0] and field in lines[0], lines[0]
    assert "Traceback" not in stderr
    assert list(out.iterdir()) == []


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
