"""Monitoring timelines (issue 24, docs/monitoring.md): a scheduled crossing equals ``vbi simulate``'s in the middle
of a record and across a record boundary (through the float32 store, to 1e-6 of the peak); the model is linear,
so for constant-force vehicles ambient-only plus vehicles-only equals both together (1e-9); records computed
apart join a sequential run to 1e-6 of the series' RMS; the store's ground truth against independent numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from vbi.monitor.model import TimelineModel
from vbi.monitor.record import solve_record
from vbi.monitor.timeline import load_timeline

ROOT = Path(__file__).resolve().parents[1]
PAPER_VEHICLE = yaml.safe_load((ROOT / "msg_config" / "paper_three_span.yaml").read_text())["vehicle"]
FLOW = {"lane_offset_m": 1.0, "direction": "+x", "vehicles_per_hour": 400.0, "mix": {"car": 0.7, "truck": 0.3},
        "speed_m_s": {"mean": 22.0, "std": 2.0, "min": 15.0, "max": 30.0}, "min_headway_s": 1.5}
ONCOMING = {**FLOW, "lane_offset_m": 7.6, "direction": "-x", "vehicles_per_hour": 200.0}
AMBIENT = {"pressure_psd_pa2_per_hz": 4.0, "band_hz": [0.5, 50.0]}


def write_timeline(folder: Path, name: str = "timeline.yaml", **fields) -> Path:
    """A timeline on the paper's deck with the given fields (vehicles: the paper's car and the five-axle truck)."""
    data = {"scenario": "paper_three_span.yaml", "seed": 3, "duration_s": 120.0, "record_s": 60.0,
            "vehicles": {"car": {}, "truck": "msg_config/vehicles/five_axle_articulated.yaml"}, **fields}
    path = folder / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def solved(path: Path) -> dict[str, np.ndarray]:
    """Every record of a timeline solved in this process, joined: name -> (samples, points)."""
    timeline = load_timeline(path)
    model = TimelineModel(timeline)
    records = [solve_record(model, record) for record in range(timeline.record_count)]
    return {name: np.concatenate([getattr(r, name) for r in records])
            for name in ("displacement_m", "velocity_m_s", "acceleration_m_s2")}


def simulate(scenario_path: Path, speed_m_s: float) -> dict[str, np.ndarray]:
    """``vbi simulate``'s crossing: the point response at the sensor samples of its own window."""
    from vbi.coupling import build_crossing_model, solve_crossings
    from vbi.measurement import sensor_rows
    from vbi_common.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    result = solve_crossings(build_crossing_model(scenario), [speed_m_s])[0]
    rows = sensor_rows(np.arange(result.plan.sample_count), result.plan.own_step_count, scenario.sensor_decimation)
    response = result.point_response()
    return {"displacement_m": response.displacement_m[rows], "velocity_m_s": response.velocity_m_s[rows],
            "acceleration_m_s2": response.acceleration_m_s2[rows]}


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A rough-road timeline with two scheduled crossings of the paper's vehicle, one in the middle of record 0
    (t = 20 s) and one across the boundary at 60 s (t = 58 s), through ``vbi monitor`` on two workers."""
    import xarray

    from vbi.cli import main

    folder = tmp_path_factory.mktemp("monitor")
    scenario = yaml.safe_load((ROOT / "msg_config" / "paper_three_span.yaml").read_text())
    scenario["road"]["surface"] = "rough"
    (folder / "rough.yaml").write_text(yaml.safe_dump(scenario, sort_keys=False))
    scheduled = [{"time_s": t, "variant": "car", "lane_offset_m": 1.0, "direction": "+x", "speed_m_s": 20.0}
                 for t in (20.0, 58.0)]
    path = write_timeline(folder, scenario="rough.yaml", scheduled=scheduled)
    assert main(["monitor", str(path), "--out", str(folder / "t.zarr"), "--workers", "2", "--quiet"]) == 0
    return xarray.open_zarr(folder / "t.zarr"), folder


@pytest.mark.parametrize("entry_s", [20.0, 58.0], ids=["mid_record", "across_the_boundary"])
def test_a_scheduled_crossing_equals_vbi_simulate(store, entry_s):
    dataset, folder = store
    reference = simulate(folder / "rough.yaml", 20.0)
    first = int(round(entry_s * dataset.attrs["sample_rate_hz"]))
    for name, variable in (("displacement_m", "displacement"), ("velocity_m_s", "velocity"),
                           ("acceleration_m_s2", "acceleration")):
        expected = reference[name]
        mine = dataset[variable].values[first:first + expected.shape[0]]
        assert np.abs(mine - expected).max() <= 1e-6 * np.abs(expected).max(), name
    # at rest before the first vehicle (no ambient load); moving after it
    assert not dataset["displacement"].values[:int(20.0 * dataset.attrs["sample_rate_hz"])].any()
    assert dataset["record_completed"].values.all() and dataset["record_start_s"].values[1] > 0.0


def test_the_store_is_continuous_and_labelled(store):
    dataset, _ = store
    rate = dataset.attrs["sample_rate_hz"]
    assert dataset.sizes["time"] == int(120.0 * rate) and dataset.sizes["point"] == 9
    assert np.allclose(dataset["time_s"].values, np.arange(dataset.sizes["time"]) / rate)
    assert dataset["displacement"].encoding["chunks"] == (int(60.0 * rate), 9)  # one record to a chunk
    assert np.isfinite(dataset["displacement"].values).all()
    assert dataset.attrs["acceleration_includes_gravity"] is False
    assert list(dataset["entry_time_s"].values) == [20.0, 58.0]
    assert list(dataset["lane"].values) == [-1, -1] and list(dataset["variant"].values) == ["car", "car"]
    # the paper's vehicle: its weight (g (ms + m1 + m2)) on its two axles, shared as its stiffnesses share it
    weight = 9.81 * (PAPER_VEHICLE["ms_kg"] + PAPER_VEHICLE["m1_kg"] + PAPER_VEHICLE["m2_kg"])
    loads = dataset["static_axle_loads_n"].values[0]
    assert np.isclose(np.nansum(loads), weight, rtol=1e-12) and int(dataset["axle_count"].values[0]) == 2


def test_ambient_plus_vehicles_equals_both_for_constant_forces(tmp_path):
    """The model is linear: with vehicles whose loads do not respond (constant forces), the response to the
    ambient load and to the traffic add up."""
    forces = {"model": "constant_forces", "forces": [{"x_offset_m": 0.0, "y_offset_m": 0.0, "load_n": 9e4},
                                                     {"x_offset_m": -4.0, "y_offset_m": 0.0, "load_n": 1.1e5}]}
    flow = {**FLOW, "mix": {"block": 1.0}}
    common = {"vehicles": {"block": forces}, "duration_s": 90.0, "record_s": 30.0}
    both = solved(write_timeline(tmp_path, "both.yaml", traffic_flow=[flow], ambient=AMBIENT, **common))
    ambient = solved(write_timeline(tmp_path, "ambient.yaml", ambient=AMBIENT, **common))
    traffic = solved(write_timeline(tmp_path, "traffic.yaml", traffic_flow=[flow], **common))
    for name, values in both.items():
        assert np.abs(ambient[name]).max() > 0.0 and np.abs(traffic[name]).max() > 0.0
        assert np.abs(ambient[name] + traffic[name] - values).max() <= 1e-9 * np.abs(values).max(), name


def test_records_apart_join_a_sequential_run(tmp_path):
    """Ambient load, two lanes of traffic, a temperature cycle and a damage event: four records computed apart
    equal one sequential record to 1e-6 of the series' RMS (their warm-up lets the left-out state decay)."""
    fields = {"duration_s": 240.0, "traffic_flow": [FLOW, ONCOMING], "ambient": AMBIENT,
              "temperature": {"modulus_coefficient_per_c": -0.003, "mean_c": 12.0, "daily_amplitude_c": 8.0,
                              "start_time_of_day_h": 11.0},
              "events": [{"time_s": 130.0, "damage": [{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7],
                                                       "stiffness_factor": 0.7}]}]}
    apart = solved(write_timeline(tmp_path, "apart.yaml", record_s=60.0, **fields))
    sequential = solved(write_timeline(tmp_path, "sequential.yaml", record_s=240.0, **fields))
    for name, values in sequential.items():
        rms = np.sqrt(np.mean(values**2))
        assert np.abs(apart[name] - values).max() <= 1e-6 * rms, name
    # the records really started apart (after t = 0, from rest) and traffic crossed the seams
    timeline = load_timeline(tmp_path / "apart.yaml")
    model = TimelineModel(timeline)
    assert [solve_record(model, r).start_step > 0 for r in (1, 2, 3)] == [True] * 3


def test_state_frequencies_are_the_eigenproblem_at_each_temperature(tmp_path):
    """Each interval's truth equals the modal model of the scenario's bridge at that deck temperature, solved
    afresh (not scaled), and the held temperature is the daily sinusoid's at the interval's midpoint."""
    from bridge_sim.modal import bridge_modal_model
    from vbi_common.bridge_schema import Temperature

    temperature = {"reference_c": 20.0, "modulus_coefficient_per_c": -0.003, "mean_c": 12.0,
                   "daily_amplitude_c": 8.0, "start_time_of_day_h": 3.0, "interval_s": 30.0}
    timeline = load_timeline(write_timeline(tmp_path, duration_s=600.0, record_s=300.0, temperature=temperature))
    model = TimelineModel(timeline)
    intervals = model.states.intervals
    assert len(intervals) == 20
    for index in (0, 7, 19):
        interval = intervals[index]
        middle_h = 3.0 + (interval.start_step + min(interval.stop_step, 600000)) / 2 * 1e-3 / 3600.0
        deck_c = 12.0 - 8.0 * np.cos(2 * np.pi * (middle_h - 5.0) / 24.0)
        assert np.isclose(interval.deck_c, deck_c, atol=1e-9)
        bridge = timeline.scenario.bridge.model_copy(update={"temperature": Temperature(
            reference_c=20.0, deck_c=deck_c, modulus_coefficient_per_c=-0.003)})
        expected = bridge_modal_model(bridge).modal_frequencies_hz
        assert np.allclose(model.states.model(index).modal_frequencies_hz, expected, rtol=1e-12, atol=0.0)


def test_a_state_change_keeps_the_deck_moving_continuously(tmp_path):
    """Free vibration across a temperature change follows each mode's closed form with the new frequency from the
    same [T, T'] (nothing is lost at the switch); across a damage event the deflection field at the points is
    continuous to the part of the old field the new modes leave out (below 1 % for the paper's 13 of 45)."""
    from vbi.monitor.record import free_run

    temperature = {"modulus_coefficient_per_c": -0.01, "mean_c": 0.0, "interval_s": 10.0,
                   "daily_amplitude_c": 10.0, "start_time_of_day_h": 11.0}
    events = [{"time_s": 30.0, "damage": [{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.7}]}]
    model = TimelineModel(load_timeline(write_timeline(tmp_path, duration_s=60.0, record_s=60.0,
                                                       temperature=temperature, events=events)))
    states = model.states
    count = states.mode_count
    start = np.concatenate([np.full(count, 1e-4), np.zeros(count)])
    switch = 10000  # the first temperature change, t = 10 s
    before, interval, _ = free_run(model, 5000, switch, start, states.interval_at(5000), None)
    after, interval_after, _ = free_run(model, switch, switch + 2000, before, interval, None)
    assert interval_after == interval + 1 and states.intervals[interval].modulus_factor != \
        states.intervals[interval_after].modulus_factor
    new = states.model(interval_after)
    omega, zeta, t = new.angular_frequencies_rad_s, new.damping_ratios, 2000 * 1e-3
    damped = omega * np.sqrt(1 - zeta**2)
    position, velocity = before[:count], before[count:]
    expected = np.exp(-zeta * omega * t) * (position * np.cos(damped * t)
                                            + (velocity + zeta * omega * position) / damped * np.sin(damped * t))
    assert np.abs(after[:count] - expected).max() <= 1e-9 * np.abs(position).max()
    event = 30000
    at_event, interval, _ = free_run(model, event - 500, event, start, states.interval_at(event - 500), None)
    carried = states.carry(at_event, interval, states.interval_at(event + 1))
    for part in (slice(0, count), slice(count, 2 * count)):  # deflection and velocity
        old_points = states.point_shapes(0) @ at_event[part]
        new_points = states.point_shapes(1) @ carried[part]
        assert np.abs(new_points - old_points).max() <= 0.01 * np.abs(old_points).max()
    assert np.abs(carried - at_event).max() > 0.01 * np.abs(at_event).max()  # the modes did change


def test_resume_recomputes_a_lost_record_the_same(tmp_path):
    """A record whose completion is lost (an interrupted run) is solved again by --resume, to the same values."""
    import zarr

    from vbi.cli import main

    path = write_timeline(tmp_path, duration_s=60.0, record_s=20.0, traffic_flow=[FLOW], ambient=AMBIENT)
    out = tmp_path / "t.zarr"
    assert main(["monitor", str(path), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    group = zarr.open_group(str(out), mode="r+")
    before = group["acceleration"][...]
    group["record_completed"][1] = False
    group["acceleration"][4000:8000] = np.nan  # record 1: 20 s at 200 Hz
    assert main(["monitor", str(path), "--out", str(out), "--workers", "1", "--quiet", "--resume"]) == 0
    after = zarr.open_group(str(out), mode="r")["acceleration"][...]
    assert np.isfinite(after).all()
    assert np.abs(after - before).max() <= 1e-6 * np.abs(before).max()  # the float32 store's rounding
