"""A crossing starts with the vehicle in static equilibrium on the road under its tyres (issue 22 item 11): at
t = 0 its tyre loads are the static loads on those road heights, not those of a level road."""

from pathlib import Path

import numpy as np
import pytest

from vbi.coupling import build_crossing_model, solve_crossings
from vbi_common.crossing import plan_traffic, vehicle_motion
from vbi_common.input_files import read_yaml
from vbi_common.scenario import with_overrides, with_sections
from vehicle_sim.crossing import VehicleHalf, approach_state, road_input, traffic_surface
from vehicle_sim.integrators import VehicleIntegrator
from vehicle_sim.models import vehicle_from_config

FIVE_AXLE = Path(__file__).resolve().parents[1] / "msg_config" / "vehicles" / "five_axle_articulated.yaml"
ROAD_CLASSES = ["damaged", "H"]  # the paper's class, and ISO 8608's roughest
SPEED_M_S = 20.0


def scenario_with(paper_scenario, model, road_class, approach_m=0.0):
    scenario = paper_scenario
    if model == "linear":
        scenario = with_sections(scenario, vehicle=read_yaml(FIVE_AXLE.read_text())["vehicle"])
    return with_overrides(scenario, road={"surface": "rough", "roughness_class": road_class},
                          crossing={"approach_length_m": approach_m})


def start_of_crossing(scenario, seed=3):
    """The vehicle half as the in-process coupling and the vehicle node build it, the tyres' road input at
    t = 0 and the tyre loads it answers with there (those of the vehicle's hello)."""
    (entry,) = scenario.vehicles(SPEED_M_S)
    vehicle = vehicle_from_config(entry.vehicle)
    motion = vehicle_motion(scenario, entry, vehicle.tyre_x_offsets_m, vehicle.tyre_y_offsets_m)
    plan = plan_traffic(scenario, [motion])
    surface = traffic_surface(scenario.road, plan, seed)
    integrator = VehicleIntegrator(vehicle, scenario.solver.time_step_s)
    half = VehicleHalf.on_surfaces(integrator, [plan], 0, [surface])
    tyres = vehicle.tyre_count
    first = half.solve(0, np.zeros((1, 1, tyres)), np.zeros((1, 1, tyres)))
    return vehicle, half, half.road_elevation_m[0, 0], half.road_rate_m_s[0, 0], first.tyre_loads_n[0, 0]


def seven_dof_static_loads(vehicle, config, contact_m):
    """Closed form for the 7-DOF vehicle at rest on tyre heights u (1l, 1r, 2l, 2r): with two axles the bounce
    and pitch of the body follow any heights (statically determinate), so only the roll moments load the
    tyres. Axle i's tyres (roll stiffness k_i d^2 / 2) and suspensions (ks_i s^2 / 2) act in series, K_i; the
    rigid body balances them, so axle 1 carries M = K_1 K_2 (rho_1 - rho_2) / (K_1 + K_2) and axle 2 -M,
    rho_i the road's roll under axle i; each tyre adds +-M_i / d to its static load."""
    d, s = config.d_m, config.s_m
    series = [1.0 / (1.0 / (k * d**2 / 2) + 1.0 / (ks * s**2 / 2))
              for k, ks in ((config.k1_n_m, config.ks1_n_m), (config.k2_n_m, config.ks2_n_m))]
    roll = [(contact_m[0] - contact_m[1]) / d, (contact_m[2] - contact_m[3]) / d]
    moment = series[0] * series[1] * (roll[0] - roll[1]) / (series[0] + series[1])
    dynamic = np.array([moment / d, -moment / d, -moment / d, moment / d])
    return -(vehicle.static_tyre_loads_n + dynamic)


def relaxed_loads(vehicle, contact_m, contact_rate_m_s):
    """A second method: from the level road's rest (q = 0) under the t = 0 input held, integrated until every
    mode of the vehicle has decayed by e^-40; the tyre loads then."""
    slowest = min(mode.damping_ratio * 2 * np.pi * mode.frequency_hz for mode in vehicle.modal_analysis())
    duration = 40.0 / slowest
    steps = 20000
    integrator = VehicleIntegrator(vehicle, duration / steps)
    held = np.broadcast_to(contact_m, (steps + 1, contact_m.size))
    held_rate = np.broadcast_to(contact_rate_m_s, held.shape)
    return integrator.simulate(held, held_rate).tyre_loads_n[0, -1]


@pytest.mark.parametrize("road_class", ROAD_CLASSES)
@pytest.mark.parametrize("model", ["seven_dof", "linear"])
def test_tyre_loads_at_the_start_are_the_static_loads_on_the_road(paper_scenario, model, road_class):
    scenario = scenario_with(paper_scenario, model, road_class)
    vehicle, half, contact, rate, loads = start_of_crossing(scenario)
    level = -vehicle.static_tyre_loads_n
    assert np.max(np.abs(contact)) > 1e-3  # the road under the tyres is not level
    np.testing.assert_allclose(loads, relaxed_loads(vehicle, contact, rate), rtol=1e-9, atol=0)
    # Equilibrium of the whole vehicle: the loads still sum to the weight and balance it in pitch (and in roll,
    # for the 7-DOF vehicle: the linear truck is planar, without a roll DOF).
    scale = np.abs(level).sum()
    assert loads.sum() == pytest.approx(level.sum(), rel=1e-12)
    assert np.dot(loads - level, vehicle.tyre_x_offsets_m) == pytest.approx(0.0, abs=1e-9 * scale)
    # No jolt: every DOF starts at rest and unaccelerated.
    assert np.all(half.state[:, vehicle.dof_count:] == 0)
    accelerations = half.integrator.accelerations(half.state[:, None], np.concatenate([contact, rate])[None, None])
    assert np.max(np.abs(accelerations)) < 1e-9
    if model == "seven_dof":
        assert np.dot(loads - level, vehicle.tyre_y_offsets_m) == pytest.approx(0.0, abs=1e-9 * scale)
        # the tyre dampers' c u' at t = 0 acts as a height c u' / k more under each tyre
        effective = contact + rate * vehicle.tyre_damping_n_s_m / vehicle.tyre_stiffness_n_m
        closed_form = seven_dof_static_loads(vehicle, scenario.vehicle, effective)
        np.testing.assert_allclose(loads, closed_form, rtol=1e-9, atol=0)


@pytest.mark.parametrize("road_class", ROAD_CLASSES)
def test_a_crossing_s_first_loads_are_the_static_loads_on_the_road(paper_scenario, road_class):
    """The same through the whole in-process coupling (`vbi simulate`): the first logged loads."""
    scenario = scenario_with(paper_scenario, "seven_dof", road_class)
    (result,) = solve_crossings(build_crossing_model(scenario), [SPEED_M_S], seeds=[3], road_surface="rough")
    vehicle, _, contact, rate, _ = start_of_crossing(scenario, seed=3)
    effective = contact + rate * vehicle.tyre_damping_n_s_m / vehicle.tyre_stiffness_n_m
    np.testing.assert_allclose(result.tyre_loads_n[0], seven_dof_static_loads(vehicle, scenario.vehicle, effective),
                               rtol=1e-9, atol=0)


@pytest.mark.parametrize("approach_m", [0.0, 40.0])
@pytest.mark.parametrize("model", ["seven_dof", "linear"])
def test_a_smooth_road_starts_from_the_level_rest_bit_for_bit(paper_scenario, model, approach_m):
    scenario = with_overrides(scenario_with(paper_scenario, model, "damaged", approach_m), road={"surface": "smooth"})
    vehicle, half, contact, rate, loads = start_of_crossing(scenario)
    assert not np.any(contact) and not np.any(rate)
    np.testing.assert_array_equal(half.state, np.zeros((1, vehicle.state_size)))
    assert not np.any(np.signbit(half.state))
    np.testing.assert_array_equal(loads, -vehicle.static_tyre_loads_n)


def test_an_approach_starts_from_the_static_loads_on_the_road_at_its_start(paper_scenario):
    """With an approach the vehicle is put down at the approach's first sample: a state that driving over the
    approach from there reaches, and from which the loads at that first sample are the static ones there."""
    scenario = scenario_with(paper_scenario, "seven_dof", "damaged", approach_m=30.0)
    (entry,) = scenario.vehicles(SPEED_M_S)
    vehicle = vehicle_from_config(entry.vehicle)
    motion = vehicle_motion(scenario, entry, vehicle.tyre_x_offsets_m, vehicle.tyre_y_offsets_m)
    plan = plan_traffic(scenario, [motion])
    surface = traffic_surface(scenario.road, plan, 3)
    integrator = VehicleIntegrator(vehicle, scenario.solver.time_step_s)
    steps = motion.approach_steps(plan.start_time_s, plan.time_step_s)
    assert steps == int(np.ceil(30.0 / (SPEED_M_S * plan.time_step_s)))
    times = plan.start_time_s + plan.time_step_s * np.arange(-steps, 1)
    contact, rate = road_input(surface, motion, times)
    effective = contact[0] + rate[0] * vehicle.tyre_damping_n_s_m / vehicle.tyre_stiffness_n_m
    start = integrator.equilibrium_state(contact[:1], rate[:1])
    over = integrator.simulate(contact, rate, initial_state=start)
    np.testing.assert_allclose(over.tyre_loads_n[0, 0], seven_dof_static_loads(vehicle, scenario.vehicle, effective),
                               rtol=1e-9, atol=0)
    np.testing.assert_array_equal(approach_state(integrator, surface, motion, plan), over.final_state)
