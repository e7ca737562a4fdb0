"""The registry of choices (vbi_common/choices.py): the scenario, the physics, the nodes and the CLI take each list
and its default from one row."""

from __future__ import annotations

import pytest

from bridge_sim.modal import bridge_modal_model
from test.conftest import ROOT
from vbi.cli import build_parser
from vbi_common.bridge_schema import Bridge
from vbi_common.choices import (
    BRIDGE_MODEL,
    CHOICES,
    DAMPING_KIND,
    INTEGRATION_METHOD,
    ROAD_CLASS,
    ROAD_SURFACE,
    VEHICLE_DAMPING_SCALE,
)
from vbi_common.errors import InputError, ScenarioError
from vbi_common.node_parameters import NODE_PARAMETERS
from vbi_common.scenario import Road, Scenario, load_scenario, parse_scenario
from vehicle_sim.integrators import VehicleIntegrator
from vehicle_sim.models import vehicle_from_config
from vehicle_sim.road_spectrum import roughness_coefficient

PAPER = ROOT / "msg_config/paper_three_span.yaml"


def test_the_scenario_defaults_are_the_rows_defaults():
    assert Road().roughness_class == "damaged" == ROAD_CLASS.default
    assert Bridge.model_fields["damping"].default.kind == "rayleigh" == DAMPING_KIND.default
    assert BRIDGE_MODEL.default == "plate" and VEHICLE_DAMPING_SCALE.default == 1.0


def test_every_road_class_has_a_coefficient_and_nothing_else_is_one():
    coefficients = [roughness_coefficient(Road(roughness_class=name)) for name in ROAD_CLASS.choices]
    assert len(coefficients) == 11 and coefficients[3] == pytest.approx(16e-6 * 0.1**2)  # ISO 8608 A: Gd(n0) n0^2
    with pytest.raises(ScenarioError, match="road.roughness_class: Input should be .good., .ordinary., .damaged., .A."):
        parse_scenario({**load_scenario(PAPER).model_dump(), "road": {"roughness_class": "I"}}, "s")


def test_every_damping_kind_is_a_scenario_damping():
    data = load_scenario(PAPER).model_dump()
    bodies = {"rayleigh": {}, "explicit": {"ratios": [0.02] * 13}, "modal": {"ratio": 0.02}}
    assert set(bodies) == set(DAMPING_KIND.choices)
    for kind, body in bodies.items():
        data["bridge"]["damping"] = {"kind": kind, **body}
        assert Scenario.model_validate(data).bridge.damping.kind == kind


def test_every_bridge_model_builds_and_another_is_refused():
    bridge = load_scenario(PAPER).bridge
    for model in BRIDGE_MODEL.choices:
        assert bridge_modal_model(bridge, model).modal_frequencies_hz.size > 0
    with pytest.raises(ValueError, match="plate, beam"):
        bridge_modal_model(bridge, "shell")


def test_the_damping_scale_range_is_refused_alike_everywhere():
    vehicle = load_scenario(PAPER).vehicle
    vehicle_from_config(vehicle, 10.0)
    with pytest.raises(ValueError, match=r"\[0, 10\]"):
        vehicle_from_config(vehicle, 10.5)
    with pytest.raises(InputError, match=r"--vehicle-damping-scale: must be in \[0, 10\], got 10.5"):
        VEHICLE_DAMPING_SCALE.check(10.5, "--vehicle-damping-scale")


def test_the_nodes_and_the_cli_take_the_rows():
    assert NODE_PARAMETERS["bridge_node"]["bridge_model"] is CHOICES["bridge_model"]
    assert NODE_PARAMETERS["vehicle_node"]["vehicle_damping_scale"] is CHOICES["vehicle_damping_scale"]
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices
    model = next(action for action in commands["simulate"]._actions if action.dest == "model")
    road_class = next(action for action in commands["road"]._actions if action.dest == "road_class")
    assert tuple(model.choices) == ("plate", "beam") and model.default == "plate"
    assert tuple(road_class.choices) == ("good", "ordinary", "damaged", *"ABCDEFGH")


def test_the_road_surfaces_and_the_integrators_are_the_rows():
    assert Road().surface == "smooth" == ROAD_SURFACE.default
    assert set(ROAD_SURFACE.choices) == {"smooth", "rough", "csv"}
    assert NODE_PARAMETERS["vehicle_node"]["road"].choices == ("scenario", "smooth", "rough")
    assert NODE_PARAMETERS["vehicle_node"]["integration_method"] is INTEGRATION_METHOD
    commands = build_parser()._subparsers._group_actions[0].choices
    road = next(action for action in commands["simulate"]._actions if action.dest == "road")
    assert tuple(road.choices) == ("smooth", "rough")
    vehicle = vehicle_from_config(load_scenario(PAPER).vehicle)
    for method in INTEGRATION_METHOD.choices:
        assert VehicleIntegrator(vehicle, 1e-3, method).method == method
    with pytest.raises(ValueError, match="exact"):
        VehicleIntegrator(vehicle, 1e-3, "euler")
