"""Road roughness (§2.4): PSD of eq 16, isotropic coherence of eqs 18-19, generation and CSV files."""

import json
import subprocess
import sys

import numpy as np
import pytest

from test.conftest import PAPER_SCENARIO
from vbi_common.errors import InputError
from vehicle_sim.road import generate_profile, road_profile
from vehicle_sim.road_profile import MAX_PROFILE_CSV_BYTES, MAX_PROFILE_CSV_STATIONS, RoadProfile, load_profile_csv
from vehicle_sim.road_spectrum import (
    estimate_spectra,
    isotropic_coherence,
    isotropic_coherence_integral,
    roughness_coefficient,
    roughness_psd,
)


@pytest.fixture(scope="module")
def rough_road(paper_scenario):
    return paper_scenario.road.model_copy(update={"surface": "rough"})


@pytest.fixture(scope="module")
def long_profiles(rough_road):
    return [generate_profile(rough_road, 2000.0, 2.05, seed=seed) for seed in range(10)]


def test_coherence_closed_form_equals_eq_19_integral():
    for gamma in (0.001, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0):
        assert isotropic_coherence(gamma, 2.05) == pytest.approx(isotropic_coherence_integral(gamma, 2.05), abs=1e-8)
    assert isotropic_coherence(0.0, 2.05) == 1.0
    # Monotone decay from 1 towards 0 (Figure 5).
    values = isotropic_coherence(np.linspace(0, 2, 200), 2.05)
    assert np.all(np.diff(values) < 0) and values[-1] < 1e-3


def test_class_coefficients(paper_scenario):
    road = paper_scenario.road
    assert 0.64e-6 < roughness_coefficient(road) < 1e-6
    assert roughness_coefficient(road.model_copy(update={"roughness_class": "good"})) < 0.4e-6
    assert 0.4e-6 < roughness_coefficient(road.model_copy(update={"roughness_class": "ordinary"})) < 0.64e-6
    # ISO 8608: Gd(0.1 cycles/m) = 16e-6 m^3 for class A, x4 per class.
    assert roughness_coefficient(road.model_copy(update={"roughness_class": "A"})) == pytest.approx(16e-6 * 0.01)
    assert roughness_coefficient(road.model_copy(update={"roughness_class": "C"})) == pytest.approx(256e-6 * 0.01)
    assert roughness_coefficient(road.model_copy(update={"roughness_coefficient_m_cycle": 3e-7})) == 3e-7


def test_variance_matches_integral_of_psd(rough_road, long_profiles):
    a = roughness_coefficient(rough_road)
    expected = a * (1 / rough_road.cutoff_low_cycles_m - 1 / rough_road.cutoff_high_cycles_m)
    variances = [np.var(p.left_m) for p in long_profiles] + [np.var(p.right_m) for p in long_profiles]
    assert np.mean(variances) == pytest.approx(expected, rel=0.1)


def test_welch_psd_within_15_percent(rough_road, long_profiles):
    spectra = estimate_spectra(long_profiles)
    frequency = spectra["frequency_cycles_m"]
    band = (frequency >= 0.05) & (frequency <= 5.0)
    target = roughness_psd(frequency[band], roughness_coefficient(rough_road), 0.015, 10.0)
    for side in ("left_psd", "right_psd"):
        ratio = spectra[side][band] / target
        assert np.all(np.abs(ratio - 1) < 0.15), (ratio.min(), ratio.max())


def test_estimated_coherence_follows_eq_19(long_profiles):
    spectra = estimate_spectra(long_profiles)
    for gamma in (0.05, 0.1, 0.2, 0.5):
        estimate = np.interp(gamma, spectra["frequency_cycles_m"], spectra["coherence"])
        assert estimate == pytest.approx(isotropic_coherence(gamma, 2.05), abs=0.07)


def test_seeded_and_any_length_and_spacing(rough_road):
    first = generate_profile(rough_road, 123.4, 2.05, seed=7)
    again = generate_profile(rough_road, 123.4, 2.05, seed=7)
    other = generate_profile(rough_road, 123.4, 2.05, seed=8)
    np.testing.assert_array_equal(first.left_m, again.left_m)
    assert not np.allclose(first.left_m, other.left_m)
    assert first.x_m[-1] >= 123.4 and first.x_m[0] == 0.0
    fine = generate_profile(rough_road.model_copy(update={"sample_spacing_m": 0.005}), 10.0, 2.05, seed=1, start_m=-5.0)
    assert fine.spacing_m == pytest.approx(0.005) and fine.x_m[0] == -5.0
    same_track = generate_profile(rough_road, 50.0, 0.0, seed=1)
    np.testing.assert_allclose(same_track.left_m, same_track.right_m, atol=1e-15)


def test_smooth_road_is_flat(paper_scenario):
    profile = road_profile(paper_scenario.road, 100.0, 2.05)
    assert np.all(profile.left_m == 0) and np.all(profile.right_m == 0)


def test_csv_round_trip_and_interpolation(rough_road, tmp_path):
    profile = generate_profile(rough_road, 30.0, 2.05, seed=2)
    path = tmp_path / "road.csv"
    profile.write_csv(path)
    loaded = load_profile_csv(path)
    np.testing.assert_allclose(loaded.left_m, profile.left_m, rtol=1e-8, atol=1e-14)
    x = 0.5 * (profile.x_m[10] + profile.x_m[11])
    assert loaded.elevation(x, "right") == pytest.approx(0.5 * (profile.right_m[10] + profile.right_m[11]), rel=1e-6)
    csv_road = rough_road.model_copy(update={"surface": "csv", "profile_csv": str(path)})
    np.testing.assert_allclose(road_profile(csv_road, 30.0, 2.05).right_m, loaded.right_m)


@pytest.mark.parametrize(
    "content, message",
    [
        ("x,left,right\n0,0,0\n1,0,0\n", "header must be x_m,left_m,right_m"),
        ("x_m,left_m,right_m\n0,0,0\n0,0,0\n", "strictly increasing"),
        ("x_m,left_m,right_m\n0,0,a\n1,0,0\n", "must be numbers"),
        ("x_m,left_m,right_m\n0,0,nan\n1,0,0\n", "finite"),
        ("x_m,left_m,right_m\n0,0,0\n", "at least two rows"),
        ("x_m,left_m,right_m\n0,0,0\n1,0,0\n3,0,0\n4,0,0\n",
         "evenly spaced: the step after x = 1 m is 2 m, the others 1 m"),
        ("x_m,left_m,right_m\n0,0,0\n0.02,0,0\n0.0400001,0,0\n0.06,0,0\n", "evenly spaced"),
    ],
)
def test_bad_csv(tmp_path, content, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(InputError, match=message):
        load_profile_csv(path)


def test_csv_steps_rounded_to_9_digits_are_even(tmp_path):
    """x written with 9 significant digits far from the origin (steps 0.02 m at x ~ 1e5 m) is accepted."""
    path = tmp_path / "far.csv"
    x = 99000.0 + 0.02 * np.arange(50)
    path.write_text("x_m,left_m,right_m\n" + "".join(f"{value:.9g},0,0\n" for value in x))
    np.testing.assert_allclose(load_profile_csv(path).x_m, x, rtol=0, atol=1e-9)


def test_the_longest_profile_csv_reads_back_and_a_longer_one_is_not_written(tmp_path):
    """MAX_PROFILE_CSV_STATIONS rows of the longest numbers %.9g writes fit the loader's 32 MiB; one more station is
    refused before anything is written."""
    count = MAX_PROFILE_CSV_STATIONS
    x = -99999.9999 + 1e-4 * np.arange(count)
    values = np.full(count, -1.23456789e-100)
    path = tmp_path / "longest.csv"
    RoadProfile(x, values, values).write_csv(path)
    assert path.stat().st_size <= MAX_PROFILE_CSV_BYTES
    loaded = load_profile_csv(path)
    assert loaded.x_m.size == count and loaded.left_m[-1] == -1.23456789e-100
    longer = tmp_path / "longer.csv"
    with pytest.raises(InputError, match=f"holds at most {count:,} stations .* got {count + 1:,}"):
        RoadProfile(np.arange(count + 1.0), np.zeros(count + 1), np.zeros(count + 1)).write_csv(longer)
    assert not longer.exists()


def test_vbi_road_refuses_a_road_whose_csv_would_not_read_back(tmp_path):
    out = tmp_path / "road.csv"
    length = f"{MAX_PROFILE_CSV_STATIONS * 0.02:.10g}"
    result = vbi("road", str(PAPER_SCENARIO), "--length-m", length, "--out", str(out))
    assert result.returncode == 2 and not out.exists()
    assert result.stderr.strip() == (
        f"vbi: error: --length-m: {MAX_PROFILE_CSV_STATIONS * 0.02:g} m at road.sample_spacing_m = 0.02 m is "
        f"{MAX_PROFILE_CSV_STATIONS + 1:.3g} road stations, at most {MAX_PROFILE_CSV_STATIONS:,} (12.91 km) allowed in "
        "a profile CSV (road.profile_csv reads at most 32 MiB)")


def vbi(*args):
    return subprocess.run([sys.executable, "-m", "vbi.cli", *args], capture_output=True, text=True)


def test_vbi_road_writes_csv_and_plot(tmp_path):
    out, plot = tmp_path / "road.csv", tmp_path / "road.png"
    result = vbi("road", str(PAPER_SCENARIO), "--length-m", "300", "--seed", "4", "--out", str(out), "--plot",
                 str(plot), "--class", "ordinary")
    assert result.returncode == 0, result.stderr
    assert out.read_text().splitlines()[0] == "x_m,left_m,right_m"
    assert load_profile_csv(out).x_m[-1] >= 300.0
    assert plot.read_bytes()[:4] == b"\x89PNG"


def test_vbi_road_seed_defaults_to_the_scenario_s(tmp_path):
    text = PAPER_SCENARIO.read_text()
    assert "  seed: 0\n" in text
    scenario = tmp_path / "seeded.yaml"
    scenario.write_text(text.replace("  seed: 0\n", "  seed: 7\n"))
    csv = {}
    for name, seed in (("default", ()), ("seed_7", ("--seed", "7")), ("seed_0", ("--seed", "0"))):
        csv[name] = tmp_path / f"{name}.csv"
        result = vbi("road", str(scenario), "--length-m", "50", *seed, "--out", str(csv[name]))
        assert result.returncode == 0, result.stderr
    assert csv["default"].read_bytes() == csv["seed_7"].read_bytes()
    assert csv["default"].read_bytes() != csv["seed_0"].read_bytes()


def test_vbi_vehicle_modes_json():
    result = vbi("vehicle-modes", str(PAPER_SCENARIO), "--json")
    modes = json.loads(result.stdout)
    assert [m["name"] for m in modes][:3] == ["body roll", "body pitch", "body heave"]
    assert set(modes[0]) == {"name", "frequency_hz", "damping_ratio"}


@pytest.mark.parametrize(
    "old, new, field",
    [
        ("ms_kg: 17000.0", "ms_kg: -17000.0", "vehicle.ms_kg"),
        ("k1_n_m: 785.0e3", "k1_n_m: 0.0", "vehicle.k1_n_m"),
        ("roughness_class: damaged", "roughness_class: horrible", "road.roughness_class"),
        ("cutoff_low_cycles_m: 0.015", "cutoff_low_cycles_m: 10.0", "cutoff_low_cycles_m must be below"),
        ("d_m: 2.05", "d_m: 0.0", "vehicle.d_m"),
    ],
)
def test_bad_vehicle_and_road_input_exit_2(tmp_path, old, new, field):
    text = PAPER_SCENARIO.read_text()
    assert old in text
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace(old, new))
    out = tmp_path / "road.csv"
    for args in (("vehicle-modes", str(bad)), ("road", str(bad), "--length-m", "100", "--out", str(out))):
        result = vbi(*args)
        assert result.returncode == 2
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and field in lines[0], result.stderr
        assert "Traceback" not in result.stderr
    assert not out.exists()
