"""Traffic: several vehicles on the deck at once, in both directions (scenario ``traffic:``), each result against
a number obtained independently of the traffic solve: linear superposition of constant forces, crossings that do
not overlap in time, the single-vehicle scenario, the deck's mirror symmetry, step-by-step coupling, the static
envelope computed here from the scenario's own numbers, and the scenario's validation of bad traffic input."""

from pathlib import Path

import numpy as np
import pytest

from test.cli_support import run_vbi
from vbi.coupling import build_crossing_model, solve_crossings, solve_traffic
from vbi_common.errors import ScenarioError
from vbi_common.input_files import read_yaml
from vbi_common.scenario import load_scenario, parse_scenario, with_overrides, with_sections

ROOT = Path(__file__).resolve().parent.parent
THREE_VEHICLES = ROOT / "msg_config" / "three_vehicle_traffic.yaml"
GRAVITY_M_S2 = 9.81


def traffic_scenario(base, traffic, **overrides):
    """The base scenario's deck, road, sensors and solver with ``traffic`` instead of its vehicle."""
    scenario = with_sections(base, vehicle=None, traffic=traffic)
    return with_overrides(scenario, **overrides) if overrides else scenario


def entry(name, vehicle, lane_m, direction, entry_s, speed_m_s):
    return dict(name=name, vehicle=vehicle, lane_offset_m=lane_m, direction=direction, entry_time_s=entry_s,
                speed_m_s=speed_m_s)


def relative(actual, expected):
    """max |actual - expected| / max |expected|."""
    return float(np.abs(np.asarray(actual) - np.asarray(expected)).max() / np.abs(expected).max())


def seven_dof(scenario):
    return scenario.vehicle.model_dump()


@pytest.fixture(scope="module")
def three_vehicles():
    return load_scenario(THREE_VEHICLES)


# --- the example file --------------------------------------------------------------------------------------------


def test_three_vehicle_example_loads(three_vehicles, paper_scenario):
    # The deck, road, sensors, solver and crossing sections are the paper's, unchanged.
    for section in ("bridge", "crossing", "road", "sensors", "solver"):
        assert getattr(three_vehicles, section) == getattr(paper_scenario, section), section
    assert three_vehicles.vehicle is None
    names = [vehicle.name for vehicle in three_vehicles.traffic]
    assert names == ["paper_car", "truck", "oncoming"]
    car, truck, oncoming = three_vehicles.traffic
    assert car.vehicle == paper_scenario.vehicle and oncoming.vehicle == paper_scenario.vehicle
    assert (car.direction, car.lane_offset_m, car.entry_time_s, car.speed_m_s) == ("+x", 1.0, 0.0, 20.0)
    assert truck.vehicle.model == "linear" and truck.direction == "+x" and truck.entry_time_s > 0
    assert oncoming.direction == "-x" and oncoming.entry_time_s > 0
    # Every lane on the deck with margin, and the three lanes do not overlap.
    model = build_crossing_model(three_vehicles)
    lanes = [(motion.tyre_y_m.min(), motion.tyre_y_m.max()) for motion in model.motions()]
    assert model.tyre_names()[4] == "truck/steer_left" and model.tyre_names()[14].startswith("oncoming/")
    width = three_vehicles.bridge.width_m
    assert all(0.5 <= low and high <= width - 0.5 for low, high in lanes)
    assert lanes[0][1] < lanes[1][0] and lanes[1][1] < lanes[2][0]


def test_simulate_runs_the_traffic_and_refuses_a_speed():
    code, stderr = run_vbi("simulate", THREE_VEHICLES)
    assert code == 0, stderr
    code, stderr = run_vbi("simulate", THREE_VEHICLES, "--speed-m-s", "20")
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "--speed-m-s" in lines[0], stderr


# --- superposition of constant forces ----------------------------------------------------------------------------


def test_constant_force_vehicles_superpose(paper_scenario):
    # Constant forces do not depend on the deflection, so the problem is linear in them: the two vehicles solved
    # together equal the sum of each solved alone (a traffic of one with the same kinematics, the bridge at rest
    # when it enters). Each event's samples are t = start + k dt, start its first entry; the entry times are
    # multiples of dt, so sample k of the pair is sample k of A and sample k - 300 of B (zero before B enters).
    # Compared over the samples all three windows cover: both crossings whole and part of the tails (A, the
    # longer crossing, is the pair's last exit, and B's tail of 2 s reaches past it).
    a = entry("a", dict(model="constant_forces", forces=[dict(x_offset_m=0.0, y_offset_m=0.0, load_n=6e4),
                                                          dict(x_offset_m=0.0, y_offset_m=1.8, load_n=6e4),
                                                          dict(x_offset_m=-4.5, y_offset_m=0.9, load_n=9e4)]),
              1.0, "+x", 0.0, 21.0)
    b = entry("b", dict(model="constant_forces", forces=[dict(x_offset_m=0.0, y_offset_m=0.0, load_n=4e4),
                                                          dict(x_offset_m=-3.0, y_offset_m=2.0, load_n=7e4)]),
              6.5, "-x", 0.3, 27.0)
    overrides = dict(crossing=dict(free_vibration_tail_s=2.0))
    (pair,) = solve_traffic(build_crossing_model(traffic_scenario(paper_scenario, [a, b], **overrides)))
    (alone_a,) = solve_traffic(build_crossing_model(traffic_scenario(paper_scenario, [a], **overrides)))
    (alone_b,) = solve_traffic(build_crossing_model(traffic_scenario(paper_scenario, [b], **overrides)))
    lag = 300
    assert pair.times_s[0] == alone_a.times_s[0] == 0.0
    assert alone_b.times_s[0] == pytest.approx(pair.times_s[lag], abs=1e-12)
    count = min(pair.times_s.size, alone_a.times_s.size, lag + alone_b.times_s.size)
    assert count > pair.times_s.size - 1000  # all but the end of the tail
    last_exit = max(motion.exit_time_s for motion in pair.plan.vehicles)
    assert pair.times_s[count - 1] > last_exit + 0.5

    def padded(result, shift, values):
        out = np.zeros((count,) + values.shape[1:])
        out[shift:] = values[: count - shift]
        return out

    expected_states = padded(alone_a, 0, alone_a.modal_states) + padded(alone_b, lag, alone_b.modal_states)
    assert relative(pair.modal_states[:count], expected_states) < 1e-9
    expected_displacement = (padded(alone_a, 0, alone_a.point_response().displacement_m)
                             + padded(alone_b, lag, alone_b.point_response().displacement_m))
    assert relative(pair.point_response().displacement_m[:count], expected_displacement) < 1e-9
    # Not trivially: B alone is not negligible.
    assert np.abs(alone_b.modal_states).max() > 0.3 * np.abs(alone_a.modal_states).max()


# --- crossings that do not overlap in time -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def one_after_the_other(paper_scenario):
    # A heavily damped deck (zeta = 0.3 in every mode) so that the first vehicle's residual vibration has decayed
    # below 1e-12 of its peak when the second enters; a tight tolerance so that the iteration's own error is far
    # below the 1e-9 compared.
    modes = paper_scenario.bridge.modal_basis.modes
    overrides = dict(bridge=dict(damping=dict(kind="explicit", ratios=[0.3] * modes)),
                     crossing=dict(free_vibration_tail_s=0.3), solver=dict(tolerance=1e-12))
    vehicle = seven_dof(paper_scenario)
    first = entry("first", vehicle, 1.0, "+x", 0.0, 30.0)
    second_entry_s = 7.5  # first exits at (79.2 + 4.73) / 30 = 2.80 s
    second = entry("second", vehicle, 6.0, "-x", second_entry_s, 25.0)
    (both,) = solve_traffic(build_crossing_model(traffic_scenario(paper_scenario, [first, second], **overrides)))
    (first_alone,) = solve_traffic(build_crossing_model(traffic_scenario(paper_scenario, [first], **overrides)))
    solo_second = dict(second, entry_time_s=0.0)
    (second_alone,) = solve_traffic(build_crossing_model(traffic_scenario(paper_scenario, [solo_second],
                                                                          **overrides)))
    return both, first_alone, second_alone, round(second_entry_s / paper_scenario.solver.time_step_s)


def test_first_vehicle_is_not_affected_by_a_later_one(one_after_the_other):
    # Until the second vehicle enters it waits on the approach road, off the deck: it exerts nothing on the deck
    # (the modal shapes vanish off it), so the first vehicle's crossing is its crossing alone, over its whole
    # window (its crossing and its tail).
    both, first_alone, _, _ = one_after_the_other
    count = first_alone.times_s.size
    np.testing.assert_array_equal(both.times_s[:count], first_alone.times_s)
    loads = both.tyre_loads_n[:count, :4]
    assert relative(loads, first_alone.tyre_loads_n) < 1e-9
    assert relative(both.vehicle_states["first"][:count], first_alone.vehicle_states["first"]) < 1e-9
    assert relative(both.modal_states[:count], first_alone.modal_states) < 1e-9
    # The dynamic part of the loads too, not only the static weight.
    static = first_alone.tyre_loads_n[0]
    assert relative(loads - static, first_alone.tyre_loads_n - static) < 1e-6


def test_second_vehicle_on_a_quiet_deck_is_its_crossing_alone(one_after_the_other):
    both, first_alone, second_alone, lag = one_after_the_other
    peak = np.abs(first_alone.modal_states).max()
    assert np.abs(both.modal_states[lag]).max() < 1e-12 * peak  # the deck is at rest again
    count = second_alone.times_s.size
    assert both.times_s.size == lag + count
    np.testing.assert_allclose(both.times_s[lag:], second_alone.times_s + both.times_s[lag], atol=1e-9)
    loads = both.tyre_loads_n[lag:, 4:]
    assert relative(loads, second_alone.tyre_loads_n) < 1e-9
    assert relative(both.vehicle_states["second"][lag:], second_alone.vehicle_states["second"]) < 1e-9
    assert relative(both.modal_states[lag:], second_alone.modal_states) < 1e-9
    static = second_alone.tyre_loads_n[0]
    assert relative(loads - static, second_alone.tyre_loads_n - static) < 1e-6


# --- one vehicle via traffic: is today's vehicle ----------------------------------------------------------------


@pytest.mark.parametrize("window_steps", [0, 50])
def test_traffic_of_one_is_the_single_vehicle_bit_for_bit(paper_scenario, window_steps):
    single = build_crossing_model(paper_scenario)
    (reference,) = solve_crossings(single, [20.0], seeds=[3], road_surface="rough", window_steps=window_steps)
    traffic = build_crossing_model(traffic_scenario(
        paper_scenario, [entry("vehicle", seven_dof(paper_scenario), 1.0, "+x", 0.0, 20.0)]))
    (result,) = solve_traffic(traffic, seeds=[3], road_surface="rough", window_steps=window_steps)
    assert result.seed == reference.seed == 3
    np.testing.assert_array_equal(result.times_s, reference.times_s)
    np.testing.assert_array_equal(result.tyre_x_m, reference.tyre_x_m)
    np.testing.assert_array_equal(result.tyre_loads_n, reference.tyre_loads_n)
    np.testing.assert_array_equal(result.modal_states, reference.modal_states)
    np.testing.assert_array_equal(result.vehicle_states["vehicle"], reference.vehicle_states["vehicle"])
    np.testing.assert_array_equal(result.vehicle_accelerations["vehicle"], reference.vehicle_accelerations["vehicle"])
    np.testing.assert_array_equal(result.amplification_factors, reference.amplification_factors)
    assert result.iterations == reference.iterations and result.windows == reference.windows
    # The rough road is in both (the smooth road's answer differs).
    (smooth,) = solve_crossings(single, [20.0], road_surface="smooth", window_steps=window_steps)
    assert relative(smooth.tyre_loads_n, reference.tyre_loads_n) > 1e-4


# --- mirror symmetry ---------------------------------------------------------------------------------------------


def test_driving_minus_x_is_the_mirrored_crossing(paper_scenario):
    # Three equal spans: the deck is symmetric in x -> L - x. Driving -x with lane 1.0 puts the vehicle's left
    # tyres at y = 1.0 and its right ones at 3.05: the same tyre lines as +x with lane 1.0, left and right
    # swapped, which does not matter for the Appendix A vehicle (symmetric left-right) on a smooth road. So the
    # deflection at (x, y) driving -x is the deflection at (L - x, y) driving +x, at the same times.
    assert len(set(paper_scenario.bridge.span_lengths_m)) == 1
    overrides = dict(road=dict(surface="smooth"), solver=dict(tolerance=1e-12))
    vehicle = seven_dof(paper_scenario)
    plus = build_crossing_model(traffic_scenario(paper_scenario, [entry("v", vehicle, 1.0, "+x", 0.0, 23.0)],
                                                 **overrides))
    minus = build_crossing_model(traffic_scenario(paper_scenario, [entry("v", vehicle, 1.0, "-x", 0.0, 23.0)],
                                                  **overrides))
    np.testing.assert_allclose(np.sort(minus.tyre_y_m), np.sort(plus.tyre_y_m), atol=1e-12)
    (forward,) = solve_traffic(plus)
    (backward,) = solve_traffic(minus)
    np.testing.assert_array_equal(forward.times_s, backward.times_s)
    length = paper_scenario.bridge.length_m
    x = np.array([5.0, 13.2, 20.0, 30.0, 39.6, 52.8, 70.0, 13.2, 66.0, 26.4])
    y = np.array([1.0, 2.0, 0.0, 3.05, 5.35, 8.0, 10.7, 10.7, 0.0, 2.0])
    shapes = minus.modal_model.shapes(x, y)
    mirrored = plus.modal_model.shapes(length - x, y)
    expected = forward.point_response(mirrored).displacement_m
    assert relative(backward.point_response(shapes).displacement_m, expected) < 1e-9
    # Not trivially: the response at a point is not the same in both directions.
    assert relative(backward.point_response(shapes).displacement_m, forward.point_response(shapes).displacement_m) > 0.1
    # Sensor points 1-9 (Figure 6): mid-spans 1 and 3 swap, mid-span 2 is its own mirror.
    order = [6, 7, 8, 3, 4, 5, 0, 1, 2]
    points = paper_scenario.sensor_points
    for index, image in enumerate(order):
        assert points[image].x_m == pytest.approx(length - points[index].x_m)
        assert points[image].y_m == points[index].y_m
    np.testing.assert_allclose(backward.amplification_factors, forward.amplification_factors[order], rtol=1e-4)


# --- step-by-step coupling ---------------------------------------------------------------------------------------


def test_three_vehicles_whole_crossing_and_step_by_step_agree(three_vehicles):
    # As test_interaction.test_whole_crossing_and_step_by_step_agree for one vehicle: tolerance 1e-9, a short
    # tail, agreement to 1e-7 of the peak.
    scenario = with_overrides(three_vehicles, road=dict(surface="smooth"), crossing=dict(free_vibration_tail_s=0.2),
                              solver=dict(tolerance=1e-9))
    model = build_crossing_model(scenario)
    (whole,) = solve_traffic(model, window_steps=0)
    (stepwise,) = solve_traffic(model, window_steps=1)
    assert whole.windows == 2 and stepwise.windows == whole.times_s.size - 1
    assert relative(stepwise.point_response().displacement_m, whole.point_response().displacement_m) < 1e-7
    np.testing.assert_allclose(stepwise.tyre_loads_n, whole.tyre_loads_n, rtol=1e-7)
    for name in ("paper_car", "truck", "oncoming"):
        assert relative(stepwise.vehicle_states[name], whole.vehicle_states[name]) < 1e-6


# --- the static envelope and the AF of a traffic event ----------------------------------------------------------


def independent_static_envelope(scenario, model, point_shapes, time_step_s):
    """Max downward static deflection at the points for the traffic moved quasi-statically, from the scenario's
    numbers only: each vehicle's tyre x from its speed, direction and entry time, its tyre y from its lane, the
    static loads (checked to sum to the weight) at those positions, on a grid of ``time_step_s``."""
    from bridge_sim.response import static_deflection_history

    length = scenario.bridge.length_m
    xs, ys, loads, ends = [], [], [], []
    for traffic, vehicle in zip(scenario.traffic, model.vehicles):
        ends.append(traffic.entry_time_s + (length + np.ptp(vehicle.tyre_x_offsets_m)) / traffic.speed_m_s)
    times = np.arange(0.0, max(ends) + time_step_s, time_step_s)
    for traffic, vehicle in zip(scenario.traffic, model.vehicles):
        x_off, y_off = vehicle.tyre_x_offsets_m, vehicle.tyre_y_offsets_m
        past_entry = traffic.speed_m_s * (times - traffic.entry_time_s)[:, None] - x_off.max() + x_off[None, :]
        if traffic.direction == "+x":
            xs.append(past_entry)
            ys.append(traffic.lane_offset_m + y_off - y_off.min())
        else:
            xs.append(length - past_entry)
            ys.append(traffic.lane_offset_m + y_off.max() - y_off)
        loads.append(vehicle.static_tyre_loads_n)
    history = static_deflection_history(model.modal_model, point_shapes, np.concatenate(xs, axis=1),
                                        np.concatenate(ys), np.concatenate(loads))
    return np.max(-history, axis=0)


def test_three_vehicle_static_envelope_and_af(three_vehicles):
    model = build_crossing_model(three_vehicles)
    # The static loads sum to each vehicle's weight: 7-DOF ms + m1 + m2 = 17000 + 600 + 1000 kg (m1, m2 are the
    # front and rear axles, rigid bodies with roll inertias Jx1, Jx2, Figure 3), truck 27,900 kg.
    for vehicle, mass in zip(model.vehicles, (18600.0, 27900.0, 18600.0)):
        assert vehicle.static_tyre_loads_n.sum() == pytest.approx(mass * GRAVITY_M_S2, rel=1e-6)
    (result,) = solve_traffic(model)
    envelope = independent_static_envelope(three_vehicles, model, model.point_shapes, 2e-4)
    np.testing.assert_allclose(result.static_max_deflection_m, envelope, rtol=1e-3)
    # The traffic's envelope is not the per-point maximum over the vehicles alone: on the continuous deck it is
    # larger where the vehicles' loads add (mid-span 2) and smaller where one vehicle loading the next span lifts
    # the span under another (mid-span 1: the truck alone bends it more than the traffic does).
    alone = []
    for vehicle in three_vehicles.traffic:
        single = with_sections(three_vehicles, traffic=[vehicle.model_dump()])
        alone.append(independent_static_envelope(single, build_crossing_model(single), model.point_shapes, 2e-4))
    largest_alone = np.max(alone, axis=0)
    assert np.all(envelope[3:6] > 1.3 * largest_alone[3:6])
    assert envelope[0] < 0.98 * largest_alone[0]
    dynamic = np.max(-result.point_response().displacement_m, axis=0)
    np.testing.assert_allclose(result.amplification_factors, dynamic / envelope, rtol=1e-3)
    assert np.all(result.amplification_factors > 1.0) and np.all(result.amplification_factors < 1.2)


# --- bad traffic input -------------------------------------------------------------------------------------------


def bad_traffic_data(change):
    data = read_yaml(THREE_VEHICLES.read_text())
    change(data)
    return data


def _set(path, value):
    def change(data):
        target = data
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
    return change


@pytest.mark.parametrize("change, start", [
    (_set(["traffic", 2, "name"], "paper_car"), "bad.yaml: traffic"),
    (_set(["traffic", 1, "name"], "Truck"), "bad.yaml: traffic[1].name"),
    (_set(["traffic", 2, "lane_offset_m"], 9.0), "bad.yaml: traffic[2].lane_offset_m"),
    (_set(["traffic", 0, "speed_m_s"], 0.0), "bad.yaml: traffic[0].speed_m_s"),
    (_set(["traffic", 1, "entry_time_s"], -0.5), "bad.yaml: traffic[1].entry_time_s"),
    (lambda data: data.update(vehicle=data["traffic"][0]["vehicle"]), "bad.yaml: traffic"),
    (lambda data: data.pop("traffic"), "bad.yaml: vehicle"),
])
def test_bad_traffic_is_one_line_naming_the_field(change, start):
    parse_scenario(bad_traffic_data(lambda data: None), "bad.yaml")  # the file itself is valid
    with pytest.raises(ScenarioError) as error:
        parse_scenario(bad_traffic_data(change), "bad.yaml")
    message = str(error.value)
    assert message.startswith(start), message
    assert "\n" not in message
