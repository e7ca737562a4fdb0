"""The vehicle (§2.3, Table 2, Appendix A): modes, static loads, and the two integrators."""

import numpy as np
import pytest

from vbi_common.constants import GRAVITY_M_S2
from vbi_common.vehicle_schema import ConstantForceVehicle, SprungMassVehicle
from vehicle_sim.integrators import VehicleIntegrator
from vehicle_sim.models import constant_force_vehicle, sprung_mass_vehicle, vehicle_from_config

TABLE_2 = [
    ("body roll", 0.95, 0.33),
    ("body pitch", 1.06, 0.59),
    ("body heave", 1.19, 0.28),
    ("front axle bounce", 7.69, 0.87),
    ("front axle roll", 8.90, 0.41),
    ("rear axle bounce", 9.54, 0.60),
    ("rear axle roll", 12.32, 0.38),
]


@pytest.fixture(scope="module")
def truck(paper_scenario):
    return vehicle_from_config(paper_scenario.vehicle)


def test_table_2(truck):
    modes = truck.modal_analysis()
    assert [mode.name for mode in modes] == [name for name, _, _ in TABLE_2]
    for mode, (_, frequency, ratio) in zip(modes, TABLE_2):
        assert mode.frequency_hz == pytest.approx(frequency, rel=5e-3)
        assert mode.damping_ratio == pytest.approx(ratio, abs=0.01)


def test_fourteen_state_equations(truck):
    a, b = truck.state_matrices()
    assert a.shape == (14, 14) and b.shape == (14, 8)


def test_static_tyre_loads(truck, paper_scenario):
    config = paper_scenario.vehicle
    weight = (config.ms_kg + config.m1_kg + config.m2_kg) * GRAVITY_M_S2
    loads = truck.static_tyre_loads_n
    assert loads.sum() == pytest.approx(weight, rel=1e-12)
    # Lever rule for the body, each axle carries its own weight; left = right by symmetry.
    front = config.ms_kg * GRAVITY_M_S2 * config.a2_m / (config.a1_m + config.a2_m) + config.m1_kg * GRAVITY_M_S2
    assert loads[0] + loads[1] == pytest.approx(front, rel=1e-12)
    assert loads[0] == pytest.approx(loads[1]) and loads[2] == pytest.approx(loads[3])
    assert [tyre.name for tyre in truck.tyres] == ["front_left", "front_right", "rear_left", "rear_right"]


def test_sprung_mass_closed_form():
    vehicle = sprung_mass_vehicle(SprungMassVehicle(model="sprung_mass", mass_kg=5750.0, stiffness_n_m=1595e3,
                                                    damping_n_s_m=3e4))
    (mode,) = vehicle.modal_analysis()
    omega = np.sqrt(1595e3 / 5750.0)
    assert mode.frequency_hz == pytest.approx(omega / (2 * np.pi), rel=1e-12)
    assert mode.damping_ratio == pytest.approx(3e4 / (2 * np.sqrt(1595e3 * 5750.0)), rel=1e-12)


def test_exact_integrator_free_vibration_closed_form():
    vehicle = sprung_mass_vehicle(SprungMassVehicle(model="sprung_mass", mass_kg=5750.0, stiffness_n_m=1595e3))
    dt, steps = 0.004, 3000
    integrator = VehicleIntegrator(vehicle, dt, "exact")
    zeros = np.zeros((steps, 1))
    response = integrator.simulate(zeros, zeros, initial_state=np.array([[0.01, 0.0]]))
    t = dt * np.arange(steps)
    omega = np.sqrt(1595e3 / 5750.0)
    np.testing.assert_allclose(response.states[0, :, 0], 0.01 * np.cos(omega * t), atol=1e-12)
    spring = 1595e3 * 0.01 * np.cos(omega * t)
    np.testing.assert_allclose(response.tyre_loads_n[0, :, 0], -(5750.0 * GRAVITY_M_S2 + spring * -1.0), rtol=1e-10)


def _bump_input(dt, duration=3.0, lag_s=4.73 / 20.0):
    t = np.arange(0.0, duration, dt)

    def bump(start):
        phase = np.clip((t - start) / 0.1, 0.0, 1.0)
        inside = (t > start) & (t < start + 0.1)
        return 0.01 * (1 - np.cos(2 * np.pi * phase)), 0.01 * 2 * np.pi / 0.1 * np.sin(2 * np.pi * phase) * inside

    displacement, velocity = np.zeros((t.size, 4)), np.zeros((t.size, 4))
    displacement[:, 0], velocity[:, 0] = bump(0.5)
    displacement[:, 2], velocity[:, 2] = bump(0.5 + lag_s)
    return displacement, velocity


def test_rk4_and_exact_agree_on_a_bump(truck):
    displacement, velocity = _bump_input(1e-3)
    exact = VehicleIntegrator(truck, 1e-3, "exact").simulate(displacement, velocity)
    rk4 = VehicleIntegrator(truck, 1e-3, "rk4").simulate(displacement, velocity)
    scale = np.abs(exact.states).max()
    assert np.abs(rk4.states - exact.states).max() / scale < 1e-6
    assert np.abs(rk4.tyre_loads_n - exact.tyre_loads_n).max() / np.abs(exact.tyre_loads_n).max() < 1e-6


def test_rk4_converges_at_fourth_order(truck):
    # Smooth input; the error of RK4 against the exact discrete solution for the same input falls as dt^4.
    errors = []
    for dt in (8e-3, 4e-3, 2e-3):
        t = np.arange(0.0, 2.0, dt)
        displacement = np.outer(0.01 * np.sin(2 * np.pi * 3.0 * t), [1.0, 0.5, -0.3, 0.2])
        velocity = np.outer(0.01 * 2 * np.pi * 3.0 * np.cos(2 * np.pi * 3.0 * t), [1.0, 0.5, -0.3, 0.2])
        exact = VehicleIntegrator(truck, dt, "exact").simulate(displacement, velocity).states
        rk4 = VehicleIntegrator(truck, dt, "rk4").simulate(displacement, velocity).states
        errors.append(np.abs(rk4 - exact).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.7), orders


@pytest.mark.parametrize("method", ["exact", "rk4"])
def test_batch_equals_single_runs(truck, method):
    displacement, velocity = _bump_input(2e-3, duration=1.5)
    batch_displacement = np.stack([displacement, 2 * displacement, -displacement])
    batch_velocity = np.stack([velocity, 2 * velocity, -velocity])
    integrator = VehicleIntegrator(truck, 2e-3, method)
    batch = integrator.simulate(batch_displacement, batch_velocity)
    for index in range(3):
        single = integrator.simulate(batch_displacement[index], batch_velocity[index])
        np.testing.assert_allclose(batch.states[index], single.states[0], atol=1e-15)
    np.testing.assert_allclose(batch.states[1], 2 * batch.states[0], rtol=1e-9, atol=1e-15)


def test_window_continuation_equals_one_run(truck):
    displacement, velocity = _bump_input(1e-3, duration=2.0)
    integrator = VehicleIntegrator(truck, 1e-3, "exact")
    whole = integrator.simulate(displacement, velocity)
    first = integrator.simulate(displacement[:700], velocity[:700])
    second = integrator.simulate(displacement[699:], velocity[699:], initial_state=first.final_state)
    np.testing.assert_allclose(second.states[0], whole.states[0, 699:], atol=1e-14)


def test_constant_forces_never_change():
    vehicle = constant_force_vehicle(
        ConstantForceVehicle(model="constant_forces",
                             forces=[{"x_offset_m": 0.0, "load_n": 1e5}, {"x_offset_m": -4.0, "load_n": 5e4}])
    )
    response = VehicleIntegrator(vehicle, 1e-3).simulate(np.ones((10, 2)), np.ones((10, 2)))
    np.testing.assert_array_equal(response.tyre_loads_n[0], np.tile([-1e5, -5e4], (10, 1)))
    assert vehicle.modal_analysis() == []


def test_damping_scale(paper_scenario):
    light = vehicle_from_config(paper_scenario.vehicle, damping_scale=0.1)
    full = vehicle_from_config(paper_scenario.vehicle)
    np.testing.assert_allclose(light.total_damping(), 0.1 * full.total_damping(), rtol=1e-12, atol=1e-9)
    with pytest.raises(ValueError, match="damping scale"):
        vehicle_from_config(paper_scenario.vehicle, damping_scale=-1.0)
