"""One road surface per seed (issue 22 item 12): the same elevation at a station whatever stretch, crossing length
or speed asked for it, and the tiles of the synthesis leave no seam in its variance."""

import subprocess
import sys

import numpy as np
import pytest

from test.conftest import PAPER_SCENARIO
from vbi_common.crossing import plan_traffic, vehicle_motion
from vbi_common.scenario import with_overrides
from vehicle_sim import road as road_module
from vehicle_sim.crossing import traffic_surface
from vehicle_sim.models import vehicle_from_config
from vehicle_sim.road import generate_profile, generate_surface, tile_stations
from vehicle_sim.road_spectrum import roughness_coefficient, roughness_psd

LINES_Y_M = [6.1, 3.05, 1.0]


@pytest.fixture(scope="module")
def rough_road(paper_scenario):
    return paper_scenario.road.model_copy(update={"surface": "rough"})


def common_part(first, second):
    """The two surfaces' elevations at the stations they share (x equal to rounding)."""
    spacing = first.spacing_m
    offset = int(round((second.x_m[0] - first.x_m[0]) / spacing))
    assert offset >= 0
    count = min(first.x_m.size - offset, second.x_m.size)
    assert count > 0
    np.testing.assert_allclose(first.x_m[offset : offset + count], second.x_m[:count], rtol=0, atol=1e-9)
    return first.elevation_m[:, offset : offset + count], second.elevation_m[:, :count]


@pytest.mark.parametrize(
    "short, long",
    [((0.0, 100.0), (0.0, 300.0)), ((0.0, 100.0), (0.0, 2000.0)), ((-37.3, 55.0), (-412.9, 1800.0)),
     ((250.0, 10.0), (-10.0, 400.0)), ((-5000.0, 700.0), (-5600.0, 1600.0))],
)
def test_a_seed_is_one_surface_on_any_stretch(rough_road, short, long):
    """Equal where two stretches overlap (acceptance: 1e-12; it is bit for bit), and another seed differs."""
    whole = generate_surface(rough_road, long[1], LINES_Y_M, seed=5, start_m=long[0])
    road_module._kept_tile_elevation.cache_clear()  # the tiles made again, not the ones kept
    part = generate_surface(rough_road, short[1], LINES_Y_M, seed=5, start_m=short[0])
    expected, got = common_part(whole, part)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got, expected)
    other = generate_surface(rough_road, short[1], LINES_Y_M, seed=6, start_m=short[0])
    assert np.std(other.elevation_m - part.elevation_m) > 0.5 * np.std(part.elevation_m)


def test_the_class_scales_one_surface(rough_road):
    """The coefficient a scales the amplitudes only: the ISO class H road of a seed is the damaged one times
    sqrt(a_H / a_damaged)."""
    heavy = rough_road.model_copy(update={"roughness_class": "H"})
    ratio = np.sqrt(roughness_coefficient(heavy) / roughness_coefficient(rough_road))
    damaged = generate_profile(rough_road, 150.0, 2.05, seed=3, start_m=-10.0)
    class_h = generate_profile(heavy, 150.0, 2.05, seed=3, start_m=-10.0)
    np.testing.assert_allclose(class_h.left_m, ratio * damaged.left_m, rtol=1e-12, atol=1e-15)


def single_vehicle_plan(scenario, speed_m_s):
    (entry,) = scenario.vehicles(speed_m_s)
    vehicle = vehicle_from_config(entry.vehicle)
    motion = vehicle_motion(scenario, entry, vehicle.tyre_x_offsets_m, vehicle.tyre_y_offsets_m)
    return plan_traffic(scenario, [motion])


@pytest.mark.parametrize("approach_m", [0.0, 60.0])
def test_a_crossing_runs_on_the_seed_s_road_at_every_speed(paper_scenario, approach_m):
    """The road under the tyres of crossings at 10, 27.5 and 45 m/s (stretches of different lengths, and with
    an approach) is one surface, and the `vbi road` profile of the seed."""
    scenario = with_overrides(paper_scenario, road={"surface": "rough"}, crossing={"approach_length_m": approach_m})
    surfaces = []
    for speed in (10.0, 27.5, 45.0):
        road_module._kept_tile_elevation.cache_clear()  # each crossing makes its tiles
        surfaces.append(traffic_surface(scenario.road, single_vehicle_plan(scenario, speed), seed=4))
    assert surfaces[0].x_m[-1] < surfaces[1].x_m[-1] < surfaces[2].x_m[-1]
    for surface in surfaces[1:]:
        expected, got = common_part(surface, surfaces[0])
        np.testing.assert_array_equal(got, expected)
    profile = generate_profile(scenario.road, 50.0, scenario.vehicle.d_m, seed=4)
    offset = int(round(-surfaces[0].x_m[0] / profile.spacing_m))
    count = profile.x_m.size
    np.testing.assert_array_equal(surfaces[0].elevation_m[0, offset : offset + count], profile.left_m)
    np.testing.assert_array_equal(surfaces[0].elevation_m[1, offset : offset + count], profile.right_m)


def test_vbi_road_profiles_of_two_lengths_agree_on_the_first_100_m(tmp_path):
    rows = {}
    for length in (100, 300):
        out = tmp_path / f"road_{length}.csv"
        result = subprocess.run([sys.executable, "-m", "vbi.cli", "road", str(PAPER_SCENARIO), "--length-m",
                                 str(length), "--seed", "5", "--out", str(out)], capture_output=True, text=True)
        assert result.returncode == 0, result.stderr
        rows[length] = out.read_text().splitlines()
    assert len(rows[100]) == 1 + 5001 and len(rows[300]) == 1 + 15001
    assert rows[100] == rows[300][: len(rows[100])]


def test_no_seam_where_tiles_meet(rough_road):
    """E[r^2] at stations across one tile stride, from where one tile's weight is zero to where the next one's
    is: the variance of the spectral representation, sum S(gamma_k) dgamma over a tile's frequencies, at every
    station (a linear cross-fade would halve it midway). 150 seeds x 4 lines 40 m apart (uncorrelated: chi < 0.04
    at gamma_0): relative standard deviation sqrt(2 / 600) of the mean of r^2, allowed 4 of them."""
    tile = tile_stations(rough_road)
    spacing = rough_road.sample_spacing_m
    frequency = np.fft.rfftfreq(tile, d=spacing)
    variance = np.sum(roughness_psd(frequency, roughness_coefficient(rough_road), rough_road.cutoff_low_cycles_m,
                                    rough_road.cutoff_high_cycles_m)) * frequency[1]
    start, length = -tile // 4 * spacing, tile // 2 * spacing
    positions = np.arange(0, tile // 2 + 1, tile // 16)
    squares = np.zeros(positions.size)
    seeds = 150
    for seed in range(seeds):
        surface = generate_surface(rough_road, length, [120.0, 80.0, 40.0, 0.0], seed=1000 + seed, start_m=start)
        squares += np.sum(surface.elevation_m[:, positions] ** 2, axis=0)
    ratio = squares / (4 * seeds) / variance
    assert np.all(np.abs(ratio - 1) < 4 * np.sqrt(2 / (4 * seeds))), ratio
