"""Bridge states (damage regions, temperature) against numbers that do not come from the Ritz code's own output:
the exact temperature scaling, the algebra of overlapping regions, and physics a damaged deck must show."""

import json
import subprocess
import sys

import numpy as np
import pytest

from bridge_sim.damage import stiffness_cells
from bridge_sim.modal import bridge_modal_model
from bridge_sim.mode_pairing import pair_modes
from test.conftest import PAPER_SCENARIO
from vbi.coupling import build_crossing_model, solve_crossings
from vbi.ground_truth import GROUND_TRUTH, RUN, SCENARIO, decoded
from vbi.ros.mcap_log import read_metadata
from vbi_common.scenario import load_scenario, with_overrides

SPAN_2 = {"x_m": [26.4, 52.8], "y_m": [0.0, 10.7], "stiffness_factor": 0.7}
COOL = {"reference_c": 20.0, "deck_c": 5.0, "modulus_coefficient_per_c": -0.003}


def state(paper, **bridge):
    return with_overrides(paper, bridge=bridge)


@pytest.mark.parametrize("model", ["plate", "beam"])
@pytest.mark.parametrize("damage", [[], [SPAN_2]])
def test_temperature_scales_every_frequency_by_the_root_of_the_modulus_factor(model, damage, paper_scenario):
    reference = bridge_modal_model(state(paper_scenario, damage=damage).bridge, model)
    cooled = bridge_modal_model(state(paper_scenario, damage=damage, temperature=COOL).bridge, model)
    expected = np.sqrt(1.0 + COOL["modulus_coefficient_per_c"] * (COOL["deck_c"] - COOL["reference_c"]))
    np.testing.assert_allclose(cooled.modal_frequencies_hz / reference.modal_frequencies_hz, expected, rtol=1e-9)


def test_a_default_temperature_and_a_factor_of_one_change_nothing(paper_scenario):
    healthy = bridge_modal_model(paper_scenario.bridge)
    neutral = state(paper_scenario, temperature={"deck_c": -30.0},
                    damage=[{**SPAN_2, "stiffness_factor": 1.0}])
    assert stiffness_cells(neutral.bridge) == []
    np.testing.assert_array_equal(bridge_modal_model(neutral.bridge).modal_frequencies_hz, healthy.modal_frequencies_hz)


@pytest.mark.parametrize("model", ["plate", "beam"])
def test_a_region_cut_in_two_is_the_same_region(model, paper_scenario):
    whole = {"x_m": [30.0, 45.0], "y_m": [2.0, 8.0], "stiffness_factor": 0.6}
    halves = [{**whole, "x_m": [30.0, 37.3]}, {**whole, "x_m": [37.3, 45.0]}]
    one = bridge_modal_model(state(paper_scenario, damage=[whole]).bridge, model)
    two = bridge_modal_model(state(paper_scenario, damage=halves).bridge, model)
    np.testing.assert_allclose(two.modal_frequencies_hz, one.modal_frequencies_hz, rtol=1e-9)


def test_overlapping_regions_multiply(paper_scenario):
    first = {"x_m": [30.0, 45.0], "y_m": [0.0, 10.7], "stiffness_factor": 0.8}
    second = {"x_m": [38.0, 50.0], "y_m": [0.0, 10.7], "stiffness_factor": 0.5}
    cells = [{"x_m": [30.0, 38.0], "y_m": [0.0, 10.7], "stiffness_factor": 0.8},
             {"x_m": [38.0, 45.0], "y_m": [0.0, 10.7], "stiffness_factor": 0.4},
             {"x_m": [45.0, 50.0], "y_m": [0.0, 10.7], "stiffness_factor": 0.5}]
    overlapping = bridge_modal_model(state(paper_scenario, damage=[first, second]).bridge)
    disjoint = bridge_modal_model(state(paper_scenario, damage=cells).bridge)
    np.testing.assert_allclose(overlapping.modal_frequencies_hz, disjoint.modal_frequencies_hz, rtol=1e-9)


def test_a_whole_deck_region_is_a_modulus_factor(paper_scenario):
    """D times c everywhere is E times c: every frequency scales by sqrt(c), the shapes do not change."""
    everywhere = {"x_m": [0.0, 79.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.64}
    for model in ("plate", "beam"):
        healthy = bridge_modal_model(paper_scenario.bridge, model)
        softened = bridge_modal_model(state(paper_scenario, damage=[everywhere]).bridge, model)
        np.testing.assert_allclose(softened.modal_frequencies_hz / healthy.modal_frequencies_hz, 0.8, rtol=1e-6)


def test_loss_lowers_frequencies_and_pairs_by_shape(paper_scenario):
    """Less stiffness, same mass: no frequency rises and none falls below sqrt(0.7) of its twin (Rayleigh's
    quotient), and the first modes still pair with their healthy twins by MAC."""
    healthy = bridge_modal_model(paper_scenario.bridge)
    damaged = bridge_modal_model(state(paper_scenario, damage=[SPAN_2]).bridge)
    points = paper_scenario.sensor_points
    pairing = pair_modes(damaged, healthy, [p.x_m for p in points], [p.y_m for p in points])
    assert np.all(pairing.frequency_change < 1e-12)
    np.testing.assert_array_equal(pairing.baseline_index[:5], np.arange(5))
    assert np.all(pairing.mac_grid[:3] > 0.99) and np.all(pairing.mac_grid[:5] > 0.8)
    # K_damaged >= 0.7 K_healthy in the energy norm, so by Rayleigh's quotient no pair drops below sqrt(0.7)
    assert np.all(pairing.frequency_change > np.sqrt(0.7) - 1.0) and pairing.frequency_change[0] < -0.01


def test_a_damaged_deck_deflects_more_over_its_damage(paper_scenario):
    damaged = state(paper_scenario, damage=[SPAN_2])
    healthy_model, damaged_model = build_crossing_model(paper_scenario), build_crossing_model(damaged)
    (healthy,), (worse,) = (solve_crossings(m, [20.0]) for m in (healthy_model, damaged_model))
    span_2 = [index for index, p in enumerate(healthy_model.points) if 26.4 < p.x_m < 52.8]
    elsewhere = [index for index, p in enumerate(healthy_model.points) if not 26.4 < p.x_m < 52.8]
    static_ratio = damaged_model.static_max_deflection_m / healthy_model.static_max_deflection_m
    assert np.all(static_ratio[span_2] > 1.2)
    assert np.all(static_ratio[elsewhere] < static_ratio[span_2].min())
    dynamic = [np.max(-r.point_response().displacement_m, axis=0) for r in (healthy, worse)]
    assert np.all(dynamic[1][span_2] > 1.2 * dynamic[0][span_2])


def test_every_command_accepts_a_damaged_cool_deck(tmp_path, ros_environment):
    scenario = tmp_path / "damaged.yaml"
    text = PAPER_SCENARIO.read_text().replace(
        "  modal_basis:", "  damage:\n    - {x_m: [26.4, 52.8], y_m: [0.0, 10.7], stiffness_factor: 0.7}\n"
        "  temperature: {reference_c: 20.0, deck_c: 5.0, modulus_coefficient_per_c: -0.003}\n  modal_basis:", 1)
    scenario.write_text(text)
    bag = tmp_path / "damaged.mcap"
    command = [sys.executable, "-m", "vbi.cli"]
    run = subprocess.run([*command, "run", str(scenario), "--speed-m-s", "30", "--bag", str(bag)],
                         env=ros_environment, capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stderr
    campaign = subprocess.run([*command, "campaign", str(scenario), "--speeds-m-s", "30", "--out", str(tmp_path / "c"),
                               "--quiet"], env=ros_environment, capture_output=True, text=True, timeout=240)
    assert campaign.returncode == 0, campaign.stderr
    simulate = subprocess.run([*command, "simulate", str(scenario), "--speed-m-s", "30", "--json"],
                              env=ros_environment, capture_output=True, text=True, timeout=240)
    assert simulate.returncode == 0, simulate.stderr
    points = {p["id"]: p for p in json.loads(simulate.stdout)["points"]}
    # the ground truth in the log is what the state's model gives, and the run's parameters are recorded
    loaded = load_scenario(scenario)
    model = bridge_modal_model(loaded.bridge)
    truth = decoded(read_metadata(bag))
    np.testing.assert_allclose(truth[GROUND_TRUTH]["frequencies_hz"], model.modal_frequencies_hz, rtol=1e-9)
    np.testing.assert_allclose(truth[GROUND_TRUTH]["shapes_at_points"],
                               model.shapes([p.x_m for p in loaded.sensor_points],
                                            [p.y_m for p in loaded.sensor_points]),
                               rtol=1e-9)
    assert truth[RUN]["speed_m_s"] == 30.0 and truth[RUN]["road"]["surface"] == "smooth"
    assert truth[SCENARIO]["content_hash"] == loaded.content_hash()
    assert truth[SCENARIO]["yaml"]["bridge"]["damage"][0]["stiffness_factor"] == 0.7
    assert points[5]["amplification_factor"] > 0


@pytest.mark.parametrize("region", [
    {"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.7},   # mid-span of span 2
    {"x_m": [22.0, 31.0], "y_m": [0.0, 10.7], "stiffness_factor": 0.6},   # across interior support 1
    {"x_m": [52.8, 79.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.5},   # the whole of span 3
], ids=["mid_span", "over_support", "whole_span"])
def test_damaged_beam_ratios_match_the_exact_piecewise_beam(region, paper_scenario):
    """The beam model with a full-width region is a continuous beam with a segment of reduced EI: its frequency
    ratios damaged/healthy against the exact dynamic-stiffness solution (test/reference_beam.py)."""
    from test.reference_beam import continuous_beam_frequencies_hz, piecewise_ei

    bridge = paper_scenario.bridge
    ei = bridge.youngs_modulus_pa * bridge.width_m * bridge.thickness_m**3 / 12.0
    mass = bridge.mass_per_area_kg_m2 * bridge.width_m
    segments = piecewise_ei(bridge.length_m, ei, [(*region["x_m"], region["stiffness_factor"])])
    exact = (np.array(continuous_beam_frequencies_hz(bridge.span_lengths_m, segments, mass, 13))
             / np.array(continuous_beam_frequencies_hz(bridge.span_lengths_m, piecewise_ei(bridge.length_m, ei), mass,
                                                       13)))
    ritz = (bridge_modal_model(state(paper_scenario, damage=[region]).bridge, "beam").modal_frequencies_hz
            / bridge_modal_model(bridge, "beam").modal_frequencies_hz)
    np.testing.assert_allclose(ritz, exact, atol=1e-3)


FE_REGIONS = [
    {"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.7},   # span 2 middle, full width
    {"x_m": [33.0, 46.2], "y_m": [0.0, 4.0], "stiffness_factor": 0.5},    # part width, under the right tyres
    {"x_m": [22.0, 31.0], "y_m": [0.0, 10.7], "stiffness_factor": 0.6},   # across interior support 1
]


def fe_arguments(bridge):
    return (bridge.span_lengths_m, bridge.width_m, bridge.thickness_m, bridge.youngs_modulus_pa, bridge.poisson_ratio,
            bridge.mass_per_area_kg_m2)


@pytest.fixture(scope="module")
def fe_healthy_frequencies_hz():
    from test.reference_plate_fe import plate_frequencies_hz

    return np.array(plate_frequencies_hz(*fe_arguments(load_scenario(PAPER_SCENARIO).bridge), [], 5))


@pytest.mark.parametrize("region", FE_REGIONS, ids=["full_width", "part_width", "over_support"])
def test_damaged_plate_ratios_match_the_thin_plate_fe(region, paper_scenario, fe_healthy_frequencies_hz):
    """At the basis the README recommends for damage studies (25 x 13), the ratios damaged/healthy of modes 1-5
    (paired by MAC) are within 2e-3 of the Argyris thin-plate FE (test/reference_plate_fe.py); 9 x 5 is not."""
    from test.reference_plate_fe import plate_frequencies_hz

    fe = np.array(plate_frequencies_hz(*fe_arguments(paper_scenario.bridge), [region], 5)) / fe_healthy_frequencies_hz
    basis = with_overrides(paper_scenario, **{"bridge.modal_basis": dict(longitudinal_terms=25, transverse_terms=13,
                                                                         modes=13)})
    healthy, damaged = (bridge_modal_model(s.bridge) for s in (basis, state(basis, damage=[region])))
    points = paper_scenario.sensor_points
    pairing = pair_modes(damaged, healthy, [p.x_m for p in points], [p.y_m for p in points])
    np.testing.assert_allclose(1.0 + pairing.frequency_change[:5], fe, atol=2e-3)


def test_damaged_static_deflection_matches_the_thin_plate_fe(paper_scenario):
    """The vehicle's static loads with its rear axle at mid-span of a damaged span 2: the modal static deflection
    (the AF's denominator) at the converged basis within 1 % of the FE's static solution at points 4-6."""
    from bridge_sim.response import static_deflection_history
    from test.reference_plate_fe import plate_static_deflection
    from vehicle_sim.models import vehicle_from_config

    damaged = state(with_overrides(paper_scenario, bridge={"modal_basis": "converged"}), damage=[FE_REGIONS[1]])
    model = bridge_modal_model(damaged.bridge)
    vehicle = vehicle_from_config(damaged.vehicle)
    tyre_x = 39.6 + vehicle.tyre_x_offsets_m - vehicle.tyre_x_offsets_m.min()
    tyre_y = damaged.crossing.right_tyre_offset_m + vehicle.tyre_y_offsets_m - vehicle.tyre_y_offsets_m.min()
    points = [p for p in damaged.sensor_points if p.id in (4, 5, 6)]
    shapes = model.shapes([p.x_m for p in points], [p.y_m for p in points])
    modal = static_deflection_history(model, shapes, tyre_x[None], tyre_y, vehicle.static_tyre_loads_n)[0]
    loads = [(x, y, abs(load)) for x, y, load in zip(tyre_x, tyre_y, vehicle.static_tyre_loads_n)]
    fe = plate_static_deflection(*fe_arguments(damaged.bridge), [FE_REGIONS[1]], loads=loads,
                                 points=[(p.x_m, p.y_m) for p in points])
    np.testing.assert_allclose(modal, fe, rtol=0.01)
