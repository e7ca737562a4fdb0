"""The linear model's validity bounds (docs/validity.md; issue 21 item 9, issue 22 item 29): the deck's static
deflection against closed forms and the exact continuous beam, a state beyond span/100 or a stiffness contrast
below 0.1 refused in one line naming the field that makes it so, and the messages of a singular deck or a
numerically singular mass matrix naming the real field and bound."""

from __future__ import annotations

import re

import numpy as np
import pytest

from bridge_sim.modal import MIN_SPAN_OVER_DEFLECTION, bridge_modal_model
from test.cli_support import run_cli
from test.conftest import PAPER_SCENARIO
from test.reference_beam import piecewise_ei, static_deflection as exact_static_deflection
from vbi.preflight import checked_crossing_model, checked_modal_model, static_deflection
from vbi_common.constants import GRAVITY_M_S2
from vbi_common.errors import ScenarioError
from vbi_common.input_files import read_yaml
from vbi_common.scenario import parse_scenario

WHOLE_DECK = {"x_m": [0.0, 79.2], "y_m": [0.0, 10.7]}


def scenario_with(bridge: dict | None = None, **sections):
    data = read_yaml(PAPER_SCENARIO.read_text())
    data["bridge"].update(bridge or {})
    data.update(sections)
    return parse_scenario(data, "state.yaml")


def refusal(scenario, modes_only: bool = False) -> str:
    with pytest.raises(ScenarioError) as error:
        if modes_only:
            checked_modal_model(scenario, "state.yaml")
        else:
            checked_crossing_model(scenario, "state.yaml", [20.0])
    message = str(error.value)
    assert "\n" not in message and message.startswith("state.yaml: "), message
    return message


def test_a_single_span_deflects_as_the_closed_forms():
    """Simply supported beam, uniform weight q and a point load P moved across: 5 q L^4 / 384 EI and
    P L^3 / 48 EI at mid-span."""
    span, ei, mass, load = 20.0, 1e9, 1000.0, 1e5
    scenario = scenario_with(
        {"span_lengths_m": [span], "width_m": 1.0, "thickness_m": 1.0, "youngs_modulus_pa": 12.0 * ei,
         "mass_per_area_kg_m2": mass, "modal_basis": {"longitudinal_terms": 15, "transverse_terms": 1, "modes": 15},
         "damping": {"kind": "modal", "ratio": 0.02}},
        vehicle={"model": "constant_forces", "forces": [{"load_n": load}]},
        crossing={"right_tyre_offset_m": 0.5})
    model = checked_crossing_model(scenario, "beam.yaml", [20.0], bridge_model="beam")
    found = static_deflection(model.modal_model, scenario.bridge, model.vehicles, model.tyre_y_m)
    assert found.x_m == pytest.approx(span / 2, abs=1e-9) and found.span_m == span
    assert found.own_weight_m == pytest.approx(5 * mass * GRAVITY_M_S2 * span**4 / (384 * ei), rel=1e-6)
    assert found.vehicle_m == pytest.approx(load * span**3 / (48 * ei), rel=2e-4)
    assert found.deflection_m == pytest.approx(found.own_weight_m + found.vehicle_m, rel=1e-12)


def test_the_paper_deck_under_its_own_weight_as_the_exact_continuous_beam(paper_scenario):
    """The beam model's own-weight deflection (modes of Table 1, the quadrature of uniform_load_modal_forces)
    against the exact three-span beam under the same weight as 600 point loads."""
    bridge = paper_scenario.bridge
    model = bridge_modal_model(bridge, "beam")
    found = static_deflection(model, bridge)
    ei = bridge.youngs_modulus_pa * bridge.width_m * bridge.thickness_m**3 / 12.0
    pieces = 600
    positions = (np.arange(pieces) + 0.5) * bridge.length_m / pieces
    weight = bridge.mass_per_area_kg_m2 * bridge.width_m * GRAVITY_M_S2 * bridge.length_m / pieces
    exact = exact_static_deflection(bridge.span_lengths_m, piecewise_ei(bridge.length_m, ei), positions,
                                    np.full(pieces, weight), [found.x_m])[0]
    assert found.own_weight_m == pytest.approx(exact, rel=2e-3)
    assert found.vehicle_m == 0.0 and 0.4 < found.x_m / bridge.span_lengths_m[0] < 0.5  # the end span
    # the paper's deck is far inside the bound: span/3300 with its vehicle
    plate = checked_crossing_model(paper_scenario, "paper.yaml", [20.0])
    with_vehicle = static_deflection(plate.modal_model, bridge, plate.vehicles, plate.tyre_y_m)
    assert 3000 < with_vehicle.span_over_deflection < 4000


def test_a_whole_deck_softened_past_the_bound_is_refused_naming_its_factor(paper_scenario):
    """E times f everywhere scales every static deflection by 1 / f exactly: f just above the bound passes, just
    below (and the tester's 1e-9: 8e6 m of deflection) is refused naming the region's stiffness_factor."""
    healthy = checked_crossing_model(paper_scenario, "paper.yaml", [20.0])
    deflection = static_deflection(healthy.modal_model, paper_scenario.bridge, healthy.vehicles, healthy.tyre_y_m)
    threshold = deflection.deflection_m * MIN_SPAN_OVER_DEFLECTION / deflection.span_m
    checked_crossing_model(scenario_with({"damage": [{**WHOLE_DECK, "stiffness_factor": 1.01 * threshold}]}),
                           "state.yaml", [20.0])
    for factor in (0.99 * threshold, 1e-9):
        message = refusal(scenario_with({"damage": [{**WHOLE_DECK, "stiffness_factor": factor}]}))
        assert f"bridge.damage[0].stiffness_factor = {factor:g}: the deck's static deflection is" in message
        assert "beyond the span/100 the linear model stands behind (docs/validity.md)" in message
    # vbi modes, without a vehicle, bounds the deck's own weight alone
    message = refusal(scenario_with({"damage": [{**WHOLE_DECK, "stiffness_factor": 1e-9}]}), modes_only=True)
    assert "bridge.damage[0].stiffness_factor = 1e-09: the deck's static deflection is" in message
    assert "under its own weight" in message


def test_a_hot_soft_deck_names_the_temperature_and_the_coefficient_allowed(paper_scenario):
    """The tester's -0.0124999 /degC at 100 degC (f1 0.014 Hz, 62 m under the vehicle): refused naming
    modulus_coefficient_per_c with the bound at that temperature; a coefficient just inside it passes."""
    def hot(coefficient):
        return scenario_with({"temperature": {"deck_c": 100.0, "modulus_coefficient_per_c": coefficient}})

    message = refusal(hot(-0.0124999))
    assert "bridge.temperature.modulus_coefficient_per_c = -0.0124999 at deck_c = 100 (E times 8e-06)" in message
    bound = float(re.search(r"at this temperature it must be at least (-?[0-9.e-]+)", message).group(1))
    assert -0.0125 < bound < -0.0115
    checked_crossing_model(hot(bound * 0.999), "state.yaml", [20.0])
    assert "modulus_coefficient_per_c" in refusal(hot(bound * 1.001))


def test_a_vehicle_too_heavy_for_the_deck_names_its_weight():
    heavy = {"model": "constant_forces", "forces": [{"load_n": 3e9}]}
    message = refusal(scenario_with(vehicle=heavy))
    assert message.startswith("state.yaml: vehicle: its weight: the deck's static deflection is")


@pytest.mark.parametrize("damage, field", [
    ([{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.099}],
     "bridge.damage[0].stiffness_factor = 0.099: 0.099 times the stiffness of the deck's stiffest part"),
    ([{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 1e-300}],
     "bridge.damage[0].stiffness_factor = 1e-300"),
    ([{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.5}] * 4,
     "bridge.damage[0, 1, 2, 3].stiffness_factor: 4 regions overlap on x [33, 46.2] m, y [0, 10.7] m and their "
     "factors multiply to 0.0625"),
    ([{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.5}] * 50,
     "bridge.damage[0, 1, ..., 49].stiffness_factor: 50 regions overlap"),
])
def test_a_region_softer_than_the_ritz_bases_follow_is_refused(damage, field):
    message = refusal(scenario_with({"damage": damage}))
    assert field in message, message
    assert "the Ritz bases (eq 12, the beam's) follow a contrast down to 0.1 (docs/validity.md)" in message
    assert "span_lengths_m" not in message


@pytest.mark.parametrize("damage", [
    [{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.1}],
    [{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.5}] * 3,  # 0.125
    [{**WHOLE_DECK, "stiffness_factor": 0.09}],  # no contrast: E times 0.09, within span/100
    [{**WHOLE_DECK, "stiffness_factor": 0.2}, {"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.5}],
])
def test_the_neighbours_within_the_bounds_pass(damage):
    for model in ("plate", "beam"):
        checked_crossing_model(scenario_with({"damage": damage}), "state.yaml", [20.0], bridge_model=model)


def test_a_singular_deck_names_its_damage_not_the_spans():
    """Factors that vanish over the whole deck (no contrast, so the Ritz bound passes them) leave the
    eigenproblem no positive eigenvalue: the line names the damage field, in both models."""
    for damage, field in (([{**WHOLE_DECK, "stiffness_factor": 1e-300}], "bridge.damage[0].stiffness_factor = 1e-300"),
                          ([{**WHOLE_DECK, "stiffness_factor": 1e-7}] * 50,
                           "bridge.damage[0, 1, ..., 49].stiffness_factor: 50 regions overlap on x [0, 79.2] m")):
        for model in ("plate", "beam"):
            with pytest.raises(ScenarioError) as error:
                checked_modal_model(scenario_with({"damage": damage}), "state.yaml", model)
            message = str(error.value)
            assert field in message and "span_lengths_m" not in message, message
            assert "the linear model stands behind a static deflection of at most span/100" in message


def test_a_tiny_mass_names_the_relative_bound():
    vehicle = read_yaml((PAPER_SCENARIO.parent / "vehicles" / "five_axle_articulated.yaml").read_text())["vehicle"]
    vehicle["mass_matrix"][3][3] = 1e-9
    with pytest.raises(ScenarioError) as error:
        scenario_with(vehicle=vehicle)
    message = str(error.value)
    assert "vehicle.mass_matrix: must be positive definite with its smallest eigenvalue above 1e-12 times its " \
           "largest (790685), i.e. above 7.91e-07; got 1e-09" in message, message
    vehicle["mass_matrix"][3][3] = 1e-6
    scenario_with(vehicle=vehicle)


def test_the_commands_exit_2_with_one_line_and_write_nothing(tmp_path, capsys):
    """vbi simulate and modes on the tester's whole-deck 1e-9, and vbi dataset on a study whose temperature level
    makes a state too soft."""
    import yaml

    soft = tmp_path / "soft.yaml"
    data = read_yaml(PAPER_SCENARIO.read_text())
    data["bridge"]["damage"] = [{**WHOLE_DECK, "stiffness_factor": 1e-9}]
    soft.write_text(yaml.safe_dump(data))
    for argv in (["simulate", soft, "--speed-m-s", "20", "--json"], ["modes", soft, "--plot", tmp_path / "m.png"]):
        code, stdout, stderr = run_cli(argv, capsys)
        assert code == 2 and stdout == "" and stderr.count("\n") == 1, stderr
        assert "bridge.damage[0].stiffness_factor = 1e-09" in stderr
    study = tmp_path / "study.yaml"
    study.write_text(yaml.safe_dump({
        "scenario": str(PAPER_SCENARIO), "seed": 1, "crossings": "full_factorial",
        "factors": {"state": {"healthy": {"temperature": {"modulus_coefficient_per_c": -0.003}},
                              "warm": {"temperature": {"modulus_coefficient_per_c": -0.0124999}}},
                    "temperature_c": [20.0, 100.0], "speed_m_s": [20.0], "road_profiles": 1}}))
    code, _, stderr = run_cli(["dataset", study, "--out", tmp_path / "out.zarr"], capsys)
    assert code == 2 and stderr.count("\n") == 1, stderr
    assert "factors.state.warm" in stderr and "modulus_coefficient_per_c = -0.0124999 at deck_c = 100" in stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["soft.yaml", "study.yaml"]
