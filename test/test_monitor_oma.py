"""Issue 24's "real client": operational modal analysis (pyOMA2's covariance-driven SSI, docs/monitoring_example.py)
on the stores ``vbi monitor`` writes, against their ground truth (``state_frequencies_hz``: the eigenproblem of
each state interval's deck).

- A 10 min record of the ambient load and 300 vehicles an hour (05:00-05:10, the deck at ~4 degC): f1-f5
  within 0.5 % of the record's truth.
- A day of the ambient load with the daily temperature cycle (4-20 degC: f1 moves by +/- 1.2 %) and a damage event
  at 12:00 (span 2's middle third at 70 %: f1 falls by 4.8 %): f1 of every hour within 0.5 % of the hour's truth, and
  the damage's f1 shift within 0.1 % of f1 of the true shift.

Every check is also run against a wrong truth (the deck at the reference temperature, a constant temperature, the
other structure, no shift) and fails there, so none can pass trivially.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyoma2")
pytest.importorskip("xarray")

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "monitoring_example.py"
#: f1-f5 of a record, f1 of an hour
FREQUENCY_TOLERANCE = 0.005
#: the damage's f1 shift, as a fraction of f1
SHIFT_TOLERANCE = 0.001
HOUR_S = 3600.0


def _example():
    spec = importlib.util.spec_from_file_location("monitoring_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _store(folder: Path, **options):
    """The example's timeline with ``options`` written in ``folder``, run by ``run_monitor`` on one local worker
    (127.0.0.1, port 0), opened with xarray."""
    import xarray

    from vbi.monitor.run import run_monitor
    from vbi.monitor.timeline import load_timeline

    example = _example()
    timeline = load_timeline(example.write_timeline(folder, **options))
    run = run_monitor(timeline, folder / "monitor.zarr", workers=1, progress=False)
    assert run.completed == run.records and not run.errors
    return example, xarray.open_zarr(folder / "monitor.zarr")


@pytest.fixture(scope="module")
def traffic_record(tmp_path_factory):
    """One record of 600 s from 05:00 (solver step 5 ms, sensors at 100 Hz), the ambient load over 0.5-45 Hz (every
    mode) and one lane of 300 cars and trucks an hour; f1-f5 identified from its accelerations."""
    example, dataset = _store(tmp_path_factory.mktemp("traffic"), hours=600.0 / HOUR_S, time_step_s=0.005,
                              sample_rate_hz=100.0, band_hz=(0.5, 45.0), vehicles_per_hour=300.0, damage_hour=None,
                              start_time_of_day_h=5.0)
    truth = example.window_truth(dataset, 0.0, 600.0, modes=5)
    found, _ = example.identify_frequencies(example.window_series(dataset, 0.0, 600.0), 100.0, block_rows=40,
                                            max_order=60)
    return dataset, truth, example.match(found, truth["frequencies_hz"])


def test_a_record_under_traffic_gives_f1_to_f5_within_half_a_percent(traffic_record):
    dataset, truth, identified = traffic_record
    # the record holds traffic: vehicles on the deck for much of it
    on_deck_s = (np.minimum(dataset["exit_time_s"].values, 600.0) - dataset["entry_time_s"].values).clip(0.0).sum()
    assert dataset.sizes["vehicle_event"] >= 30 and on_deck_s > 100.0
    true_hz = truth["frequencies_hz"]
    assert np.isfinite(identified).all(), f"a mode not identified: {identified} against {true_hz}"
    error = np.abs(identified / true_hz - 1)
    assert (error <= FREQUENCY_TOLERANCE).all(), f"identified {identified}, true {true_hz}"
    # against the deck at the reference temperature (20 degC, E(T) / E = 1: no temperature) every mode fails
    assert truth["deck_c"] < 6.0 and truth["root_modulus_factor"] > 1.02
    wrong = truth["reference_frequencies_hz"]
    assert (np.abs(identified / wrong - 1) > FREQUENCY_TOLERANCE).all()


@pytest.fixture(scope="module")
def day(tmp_path_factory):
    """24 h from midnight (solver step 20 ms, sensors at 25 Hz), the ambient load over 0.5-10 Hz (f1-f3), the daily
    temperature cycle and the damage event at 12:00; f1 identified hour by hour."""
    example, dataset = _store(tmp_path_factory.mktemp("day"), hours=24.0, time_step_s=0.02, sample_rate_hz=25.0,
                              band_hz=(0.5, 10.0), vehicles_per_hour=0.0, damage_hour=12.0)
    rows = example.identify_windows(dataset, progress=False)
    return example, dataset, rows


def test_the_truth_is_the_eigenproblem_of_each_state(day):
    """The store's truth against the modal model built here: f1 of the scenario's deck and of the damaged deck at
    the reference temperature, scaled by sqrt(E(T) / E) in every interval."""
    import yaml

    from bridge_sim.modal import bridge_modal_model
    from vbi_common.bridge_schema import Bridge

    example, dataset, _ = day
    bridge = yaml.safe_load(dataset.attrs["scenario"])["bridge"]
    healthy = bridge_modal_model(Bridge.model_validate(bridge)).modal_frequencies_hz[0]
    damaged = bridge_modal_model(Bridge.model_validate({**bridge, "damage": example.DAMAGE})).modal_frequencies_hz[0]
    expected = np.where(dataset["state"].values == 0, healthy, damaged) * np.sqrt(dataset["modulus_factor"].values)
    assert np.allclose(dataset["state_frequencies_hz"].values[:, 0], expected, rtol=1e-9)
    assert damaged < 0.96 * healthy


def test_f1_of_every_hour_follows_the_truth_within_half_a_percent(day):
    example, _, rows = day
    identified, truth = rows["identified_hz"][:, 0], rows["frequencies_hz"][:, 0]
    assert identified.shape == (24,) and np.isfinite(identified).all(), identified
    error = np.abs(identified / truth - 1)
    assert (error <= FREQUENCY_TOLERANCE).all(), f"errors (%): {np.round(100 * error, 3)}"
    # a constant temperature (the day's mean, 12 degC) fails: the cycle moves f1 by up to 1.2 %
    temperature = example.TEMPERATURE
    factor = 1.0 + temperature["modulus_coefficient_per_c"] * (temperature["mean_c"] - temperature["reference_c"])
    constant = rows["reference_frequencies_hz"][:, 0] * np.sqrt(factor)
    assert (np.abs(identified / constant - 1) > FREQUENCY_TOLERANCE).sum() >= 6
    # so does the other structure at the same temperature: healthy after the event, damaged before it
    after = rows["start_s"] >= 12 * HOUR_S
    reference = rows["reference_frequencies_hz"][:, 0]
    swapped = np.where(after, reference[~after].mean(), reference[after].mean()) * rows["root_modulus_factor"]
    assert (np.abs(identified / swapped - 1) > FREQUENCY_TOLERANCE).all()


def test_the_damage_shift_of_f1_within_0_1_percent_of_f1(day):
    """The shift: the mean of the temperature-compensated f1 (f1 / sqrt(E(T) / E), the hour's modulus factor) over
    the 12 h after the event minus that over the 12 h before. Why 12 h: f1 identified from T seconds of ambient
    response scatters by about sqrt(zeta / (pi f1 T)) (zeta = 0.02, f1 = 4.9 Hz; measured here: 0.17 % over 36
    records of 600 s, 0.07 % for an hour), so each 12 h mean scatters by 0.02 % and the shift by 0.028 % of f1:
    the tolerance of 0.1 % is 3.5 of its standard deviations, while the shift itself is 4.8 % of f1."""
    example, dataset, rows = day
    shift = example.damage_shift(dataset, rows)
    f1 = shift["f1_hz"]
    assert shift["windows"] == (12, 12)
    assert shift["true_hz"] < -0.04 * f1
    assert abs(shift["identified_hz"] - shift["true_hz"]) <= SHIFT_TOLERANCE * f1, shift
    # no shift fails, and so does the shift with the temperature left in (the afternoon is 10 degC warmer)
    assert abs(shift["identified_hz"]) > SHIFT_TOLERANCE * f1
    truth = rows["frequencies_hz"][:, 0]
    raw = truth[12:].mean() - truth[:12].mean()
    assert abs(shift["identified_hz"] - raw) > SHIFT_TOLERANCE * f1


def test_identification_does_not_need_the_truth():
    """A decaying two-mode signal: the example's SSI gives its own frequencies (decimated too), and a true frequency
    with no mode near it is matched to nothing."""
    example = _example()
    fs, time = 100.0, np.arange(2400) / 100.0
    modes = [(4.0, 0.02, [1.0, 0.5, -0.3]), (7.5, 0.03, [0.2, -1.0, 0.8])]
    data = sum(np.exp(-z * 2 * np.pi * f * time)[:, None] * np.cos(2 * np.pi * f * np.sqrt(1 - z * z) * time)[:, None]
               * np.array(shape)[None, :] for f, z, shape in modes)
    for decimation in (1, 4):
        found, damping = example.identify_frequencies(data, fs, decimation=decimation)
        matched = example.match(found, np.array([4.0, 7.5, 10.0]))
        assert np.allclose(matched[:2], [4.0, 7.5], rtol=1e-3) and np.isnan(matched[2]), (decimation, found)


def test_the_truth_of_a_window_weights_each_interval_by_its_time_in_it():
    import xarray

    example = _example()
    dataset = xarray.Dataset({"interval_start_s": ("state_interval", [0.0, 30.0, 90.0]),
                              "interval_end_s": ("state_interval", [30.0, 90.0, 120.0])})
    values = np.array([[1.0, 10.0], [2.0, 20.0], [4.0, 40.0]])
    assert np.allclose(example.window_mean(dataset, 0.0, 60.0, values), [1.5, 15.0])
    assert np.allclose(example.window_mean(dataset, 60.0, 120.0, values), [3.0, 30.0])
    assert np.allclose(example.window_mean(dataset, 0.0, 120.0, values[:, 0]), (30 + 120 + 120) / 120)
