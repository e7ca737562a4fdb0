"""vbi.measurement against independent numbers: the sensor-rate rows of a known signal, the accelerometer's g,
the noise's statistics (chi-square bounds on its variance, its mean against the bias) and its alignment across
windows, the deflection maxima and AF of a closed-form history, the points table as written by hand."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from bridge_sim.response import PointResponse
from vbi.measurement import (
    NonFiniteMeasurement,
    PointSensors,
    SensorSamples,
    VehicleSamples,
    measured_quantities,
    point_maxima,
    points_table,
    sensor_rows,
    sensor_sample_count,
)
from vbi_common.scenario import SensorPoint, with_overrides

G = 9.81  # m/s^2, written here on purpose: the convention, not the code's constant


def response_of(displacement: np.ndarray, velocity=None, acceleration=None) -> PointResponse:
    """A point response (samples, points) from given histories (zeros where not given)."""
    zeros = np.zeros_like(displacement)
    return PointResponse(displacement, zeros if velocity is None else velocity,
                         zeros if acceleration is None else acceleration)


def sensors(point_ids=(1, 2), decimation=4, own_step_count=30, noise=None, offset=0.0) -> PointSensors:
    return PointSensors(tuple(point_ids), decimation, own_step_count, noise or {}, offset)


def test_sensor_rows_are_the_own_multiples_of_the_decimation():
    samples = np.arange(3, 23)
    assert samples[sensor_rows(samples, 17, 5)].tolist() == [5, 10, 15]
    assert sensor_rows(np.arange(0, 4), 10, 5).tolist() == [0]
    assert sensor_sample_count(20, 5) == 5 and sensor_sample_count(19, 5) == 4 and sensor_sample_count(0, 7) == 1


def test_observe_decimates_a_known_signal_and_adds_g_to_the_acceleration():
    samples = np.arange(3, 41)  # a window from step 3; own samples end at step 30
    t = samples * 1e-3
    displacement = np.column_stack([np.sin(2 * np.pi * 7 * t), 2 * np.cos(2 * np.pi * 3 * t)])
    acceleration = -displacement
    measured = sensors(offset=G).observe(samples, response_of(displacement, acceleration=acceleration))
    kept = np.array([4, 8, 12, 16, 20, 24, 28])
    assert measured.samples.tolist() == kept.tolist()
    np.testing.assert_allclose(measured.values[1, "displacement"], np.sin(2 * np.pi * 7 * kept * 1e-3), atol=1e-15)
    np.testing.assert_allclose(measured.values[2, "displacement"], 2 * np.cos(2 * np.pi * 3 * kept * 1e-3),
                               atol=1e-15)
    np.testing.assert_allclose(measured.values[1, "acceleration"], G - np.sin(2 * np.pi * 7 * kept * 1e-3),
                               rtol=0, atol=1e-15)
    assert list(measured.values) == [(1, "displacement"), (1, "velocity"), (1, "acceleration"),
                                     (2, "displacement"), (2, "velocity"), (2, "acceleration")]


def test_the_deflection_maximum_and_af_of_a_half_sine_crossing():
    """w(s) = -A sin(pi s / N) at one point over the own samples 0..N (N even) and a larger one after them (the
    run-out, not counted): the maximum deflection is A at s = N/2, the AF A / static."""
    n, amplitude, static = 40, 3.0e-3, 2.5e-3
    steps = np.arange(0, n + 11)
    displacement = -amplitude * np.sin(np.pi * steps / n)[:, None]
    displacement[n + 1:] = -10 * amplitude
    run = sensors(point_ids=(5,), own_step_count=n)
    for window in (steps[:17], steps[17:33], steps[33:]):  # window by window, as committed
        run.observe(window, response_of(displacement[window]))
    assert run.max_deflection_m.tolist() == [amplitude]
    point = SensorPoint(id=5, x_m=12.5, y_m=1.0)
    (record,) = point_maxima([point], [static], run.max_deflection_m)
    assert record == {"id": 5, "x_m": 12.5, "y_m": 1.0, "max_static_deflection_m": static,
                      "max_dynamic_deflection_m": amplitude, "amplification_factor": pytest.approx(1.2, rel=1e-15)}


def test_the_noise_has_the_configured_bias_and_density_and_follows_the_sample(paper_scenario):
    density, bias, rate = 2.0e-6, 1.0e-5, paper_scenario.sensors.sample_rate_hz
    scenario = with_overrides(paper_scenario, sensors={"noise": {"seed": 4, "displacement": {"density": density,
                                                                                              "bias": bias}}})
    decimation = scenario.sensor_decimation
    count = 20_000
    steps = np.arange(0, decimation * (count - 1) + 1)
    run = PointSensors.for_run(scenario, steps[-1], steps[-1], includes_gravity=False)
    zero = np.zeros((steps.size, len(run.point_ids)))
    whole = run.observe(steps, response_of(zero))
    sigma = density * np.sqrt(rate / 2)
    values = whole.values[run.point_ids[0], "displacement"]
    assert values.size == count
    low, high = stats.chi2.ppf([1e-6, 1 - 1e-6], count - 1) / (count - 1)
    assert low < np.var(values, ddof=1) / sigma**2 < high
    assert abs(values.mean() - bias) < 5 * sigma / np.sqrt(count)
    assert np.all(whole.values[run.point_ids[0], "velocity"] == 0.0)
    split = [run.observe(part, response_of(zero[part])) for part in (steps[:1001], steps[1001:])]
    np.testing.assert_array_equal(np.concatenate([part.values[run.point_ids[2], "displacement"] for part in split]),
                                  whole.values[run.point_ids[2], "displacement"])


def test_measured_quantities_add_the_noise_at_the_sample_index_and_g_and_nothing_zero():
    """Two points, noise on the velocity only, indexed by the sensor sample; g on the acceleration. An exact
    -0.0 of a noise-free quantity stays -0.0 (nothing zero is added), also without g."""
    series = {"displacement": np.array([[-0.0, 1.0], [2.0, -0.0]]), "velocity": np.array([[1.0, 2.0], [3.0, 4.0]]),
              "acceleration": np.array([[-0.0, 0.5], [0.25, 1.0]])}
    noise = {(7, "velocity"): np.array([10.0, 20.0, 30.0]), (9, "velocity"): np.array([100.0, 200.0, 300.0])}
    measured = measured_quantities(series, np.array([2, 0]), noise, (7, 9), G)
    assert measured["velocity"].tolist() == [[31.0, 302.0], [13.0, 104.0]]
    assert measured["acceleration"].tolist() == [[G, G + 0.5], [G + 0.25, G + 1.0]]
    assert np.signbit(measured["displacement"]).tolist() == [[True, False], [False, True]]
    exact = measured_quantities(series, np.array([2, 0]), {}, (7, 9), 0.0)
    assert np.signbit(exact["acceleration"][0, 0]) and exact["velocity"].tolist() == [[1.0, 2.0], [3.0, 4.0]]


def test_a_non_finite_value_names_its_point_and_quantity():
    values = {(1, "displacement"): np.zeros(3), (4, "velocity"): np.array([0.0, np.nan, 1.0])}
    with pytest.raises(NonFiniteMeasurement, match=r"non-finite velocity at point 4 from t = 1.5 s"):
        SensorSamples(np.arange(3), values).check_finite(1.5)
    SensorSamples(np.arange(3), {(1, "displacement"): np.zeros(3)}).check_finite(0.0)


def test_the_points_table_as_written_by_hand():
    points = [{"id": 5, "x_m": 12.5, "y_m": 1.0, "max_static_deflection_m": 1.0e-3,
               "max_dynamic_deflection_m": 1.1e-3, "amplification_factor": 1.1}]
    assert points_table(points) == [
        "point      x_m     y_m  static_mm  dynamic_mm       AF",
        "    5    12.50    1.00     1.0000      1.1000   1.1000",
    ]


def test_a_vehicles_streams_from_its_commits():
    """Two windows' new samples of a vehicle with a body heave z and pitch theta and one tyre: the sensor-rate
    rows in order, the body Imu a + g with no roll rate, the DOFs q, q', q'' and the tyre's u, u', N = -P."""
    from types import SimpleNamespace

    def commit(samples):
        k = samples.astype(float)[:, None]
        return SimpleNamespace(samples=samples, states=np.hstack([k, 2 * k, 3 * k, 4 * k]),
                               accelerations=np.hstack([5 * k, 6 * k]), contact_displacement_m=7 * k,
                               contact_velocity_m_s=8 * k, tyre_loads_n=-9 * k)

    taken = VehicleSamples.of_commits([commit(np.arange(0, 7)), commit(np.arange(7, 15))], 12, 3)
    assert taken.samples.tolist() == [0, 3, 6, 9, 12]
    values = taken.stream_values(["body", "dofs", "tyre_loads"], ("z", "theta"))
    k = np.array([0.0, 3, 6, 9, 12])
    np.testing.assert_array_equal(values["body"], np.column_stack([5 * k + G, 0 * k, 4 * k]))
    np.testing.assert_array_equal(values["dofs"], np.column_stack([k, 2 * k, 3 * k, 4 * k, 5 * k, 6 * k]))
    np.testing.assert_array_equal(values["tyre_loads"], np.column_stack([7 * k, 8 * k, 9 * k]))
    broken = commit(np.arange(0, 7))
    broken.accelerations[3, 0] = np.inf
    with pytest.raises(NonFiniteMeasurement, match="non-finite vehicle response from sample 0"):
        VehicleSamples.of_commits([broken], 12, 3)
