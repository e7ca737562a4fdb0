"""One Gaussian road surface on many wheel lines (§2.4, eqs 16, 18-19): coherence of every pair, PSD of every
line, and bit-for-bit agreement of two lines with the two-track formula."""

import itertools

import numpy as np
import pytest
import scipy.signal

from vbi_common.errors import InputError
from vehicle_sim import road as road_module
from vehicle_sim.road import (
    MAX_SURFACE_LINES,
    MAX_SURFACE_SAMPLES,
    generate_profile,
    generate_surface,
    smooth_surface,
    surface_from_profile,
    tile_stations,
)
from vehicle_sim.road_profile import MAX_ROAD_STATIONS, station_count
from vehicle_sim.road_spectrum import isotropic_coherence, roughness_coefficient, roughness_psd

FOUR_LINES_Y_M = [7.0, 5.2, 3.0, 1.2]
#: Welch estimates of the statistical tests: 30 surfaces of 400 m, Hann segments of 2048 stations (40.96 m).
SURFACES, SURFACE_LENGTH_M, SEGMENT = 30, 400.0, 2048
BAND_CYCLES_M = (0.05, 2.0)


@pytest.fixture(scope="module")
def rough_road(paper_scenario):
    return paper_scenario.road.model_copy(update={"surface": "rough"})


def two_track_formula(road, length_m, track_width_m, seed, start_m=0.0):
    """The two-track generation (left, right) written out here: stations x = j dx covering the stretch; tiles of
    n stations starting at station t n/2 - n/4, each the two-track spectral representation (left phasor, chi of
    it plus sqrt(1 - chi^2) of an own one for the right) with phases from SeedSequence([seed, t >= 0 ? 2t :
    -2t - 1]), weighted by sin(pi u / n) at its station u and summed."""
    spacing = road.sample_spacing_m
    first = int(np.floor(start_m / spacing + 1e-9))
    last = int(np.ceil((start_m + length_m) / spacing - 1e-9))
    stations = np.arange(first, last + 1)
    n = tile_stations(road)
    frequency = np.fft.rfftfreq(n, d=spacing)
    psd = roughness_psd(frequency, roughness_coefficient(road), road.cutoff_low_cycles_m, road.cutoff_high_cycles_m)
    amplitude = np.sqrt(2.0 * psd * frequency[1]) * (n / 2.0)
    coherence = isotropic_coherence(frequency, track_width_m)
    left, right = np.zeros(stations.size), np.zeros(stations.size)
    for tile in range(-1000, 1000):
        begin = tile * (n // 2) - n // 4
        inside = (stations >= begin) & (stations < begin + n)
        if not inside.any():
            continue
        generator = np.random.default_rng(np.random.SeedSequence([seed, 2 * tile if tile >= 0 else -2 * tile - 1]))
        phase_left = generator.uniform(0.0, 2.0 * np.pi, frequency.size)
        phase_own = generator.uniform(0.0, 2.0 * np.pi, frequency.size)
        left_phasor = np.cos(phase_left) + 1j * np.sin(phase_left)
        own_phasor = np.cos(phase_own) + 1j * np.sin(phase_own)
        left_lines = amplitude * left_phasor
        right_lines = amplitude * (coherence * left_phasor + np.sqrt(1.0 - coherence**2) * own_phasor)
        u = stations[inside] - begin
        weight = np.sin(np.pi * np.arange(n) / n)[u]
        left[inside] += weight * np.fft.irfft(left_lines, n=n)[u]
        right[inside] += weight * np.fft.irfft(right_lines, n=n)[u]
    return stations * spacing, left, right


@pytest.mark.parametrize(
    "seed, track_width_m, length_m",
    [(0, 1.8, 300.0), (3, 2.05, 123.4), (11, 0.0, 250.0), (5, 1e-6, 100.0), (2, 3.7, 50.0)]
)
def test_two_lines_equal_two_track_formula_bit_for_bit(rough_road, seed, track_width_m, length_m):
    x, left, right = two_track_formula(rough_road, length_m, track_width_m, seed, start_m=-4.0)
    profile = generate_profile(rough_road, length_m, track_width_m, seed=seed, start_m=-4.0)
    np.testing.assert_array_equal(profile.x_m, x)
    np.testing.assert_array_equal(profile.left_m, left)
    np.testing.assert_array_equal(profile.right_m, right)
    surface = generate_surface(rough_road, length_m, [track_width_m, 0.0], seed=seed, start_m=-4.0)
    np.testing.assert_array_equal(surface.elevation_m[0], left)
    np.testing.assert_array_equal(surface.elevation_m[-1], right)
    if track_width_m == 0.0:
        assert surface.line_count == 1
        np.testing.assert_array_equal(right, left)


def test_two_lines_anywhere_on_the_deck_and_in_frequency_blocks(rough_road, monkeypatch):
    left_y, right_y = 3.5, 1.7
    _, left, right = two_track_formula(rough_road, 80.0, left_y - right_y, seed=9)
    monkeypatch.setattr(road_module, "_FACTOR_BLOCK_ELEMENTS", 4 * 777)
    for kept in (road_module._FACTOR_CACHE_ELEMENTS, 0):  # factors kept between calls, or made per tile
        monkeypatch.setattr(road_module, "_FACTOR_CACHE_ELEMENTS", kept)
        road_module._kept_tile_elevation.cache_clear()
        surface = generate_surface(rough_road, 80.0, [right_y, left_y], seed=9)
        assert surface.lines_y_m.tolist() == [left_y, right_y]
        np.testing.assert_array_equal(surface.elevation_m[surface.line_index(left_y)], left)
        np.testing.assert_array_equal(surface.elevation_m[surface.line_index(right_y)], right)


def test_two_line_factor_is_chi_and_its_complement_bit_for_bit():
    frequency = np.fft.rfftfreq(4096, d=0.02)
    factor = road_module._coherence_factor(frequency, np.array([1.8, 0.0]))
    chi = isotropic_coherence(frequency, 1.8)
    np.testing.assert_array_equal(factor[0, 0], np.ones_like(frequency))
    np.testing.assert_array_equal(factor[0, 1], np.zeros_like(frequency))
    np.testing.assert_array_equal(factor[1, 0], chi)
    np.testing.assert_array_equal(factor[1, 1], np.sqrt(1.0 - chi**2))


def coherence_matrix(frequency, lines_y_m):
    y = np.asarray(lines_y_m)
    separation = np.abs(y[:, None] - y[None, :])
    return np.array([[isotropic_coherence(frequency, d) for d in row] for row in separation])


@pytest.mark.parametrize("lines_y_m",
                         [FOUR_LINES_Y_M, [1 + 1e-6, 1.0, 1 - 1e-6, -0.8], list(np.linspace(10.0, 0.0, 12))])
def test_coherence_matrix_positive_semidefinite_and_factored(lines_y_m):
    """chi(gamma, |dy|) is the Fourier transform in y of the positive F of eq 18, so C is positive semidefinite
    at every frequency: that makes C = L L^T valid."""
    frequency = np.array([0.0, 1e-4, 0.015, 0.05, 0.2, 1.0, 5.0, 10.0])
    matrix = coherence_matrix(frequency, lines_y_m)
    eigenvalues = np.linalg.eigvalsh(np.moveaxis(matrix, -1, 0))
    assert eigenvalues.min() >= -1e-12
    factor = road_module._coherence_factor(frequency, np.array(lines_y_m))
    assert np.all(np.triu(np.moveaxis(factor, -1, 0), 1) == 0)
    np.testing.assert_allclose(np.einsum("ikf,jkf->ijf", factor, factor), matrix, rtol=0, atol=1e-13)


@pytest.fixture(scope="module")
def four_line_spectra(rough_road):
    """Welch auto- and cross-spectra of the four lines averaged over the surfaces, and the Welch estimate's
    expected smoothing kernel for the PSD of eq 16."""
    spacing = rough_road.sample_spacing_m
    options = {"fs": 1.0 / spacing, "nperseg": SEGMENT, "window": "hann", "detrend": False}
    auto, cross = 0.0, {}
    for seed in range(SURFACES):
        surface = generate_surface(rough_road, SURFACE_LENGTH_M, FOUR_LINES_Y_M, seed=100 + seed)
        frequency, psd = scipy.signal.welch(surface.elevation_m, axis=-1, **options)
        auto = auto + psd / SURFACES
        for i, j in itertools.combinations(range(4), 2):
            _, value = scipy.signal.csd(surface.elevation_m[i], surface.elevation_m[j], **options)
            cross[i, j] = cross.get((i, j), 0.0) + value / SURFACES
    stations = station_count(SURFACE_LENGTH_M, spacing)
    segments = SURFACES * ((stations - SEGMENT) // (SEGMENT // 2) + 1)
    # Hann segments overlapping by half are correlated; their effective count is segments / (1 + 2 rho^2),
    # rho = 0.167 the overlap correlation of the Hann window.
    effective = segments / (1 + 2 * 0.167**2)
    return {"frequency": frequency, "auto": auto, "cross": cross, "effective_segments": effective, "spacing": spacing}


def welch_expectation(frequency, spacing_m, weight):
    """E of a Hann Welch estimate at ``frequency`` for a one-sided spectrum ``weight(nu)``: its integral against
    the window's normalised spectral kernel |W(f - nu)|^2 dx / sum(w^2) (sidelobes beyond 40 bins neglected)."""
    window = scipy.signal.get_window("hann", SEGMENT)
    oversample = 16
    kernel = np.abs(np.fft.fft(window, n=oversample * SEGMENT)) ** 2 * spacing_m / np.sum(window**2)
    offsets = np.arange(-40 * oversample, 40 * oversample + 1)
    kernel = kernel[offsets % kernel.size]
    step = 1.0 / (oversample * SEGMENT * spacing_m)
    nu = frequency[:, None] - offsets[None, :] * step
    return np.sum(weight(np.abs(nu)) * kernel[None, :], axis=1) * step


def band_and_psd(road, spectra):
    """The estimate's frequencies, the band compared, and eq 16 for the road."""
    frequency = spectra["frequency"]
    band = (frequency >= BAND_CYCLES_M[0]) & (frequency <= BAND_CYCLES_M[1])

    def psd(nu):
        return roughness_psd(nu, roughness_coefficient(road), road.cutoff_low_cycles_m, road.cutoff_high_cycles_m)

    return frequency, band, psd


def test_every_pair_has_the_coherence_of_eq_19_at_its_separation(rough_road, four_line_spectra):
    """|S_ij| / sqrt(S_ii S_jj) against b K1(b) at the pair's separation (smoothed by the Welch kernel, which
    matters in the lowest bins only); the estimate's standard deviation is (1 - chi^2) / sqrt(2 N) for N effective
    segments (Rayleigh-distributed about zero where chi ~ 0), allowed 5 of them in every bin."""
    spectra = four_line_spectra
    frequency, band, psd = band_and_psd(rough_road, spectra)

    reference_auto = welch_expectation(frequency[band], spectra["spacing"], psd)
    separations = set()
    for (i, j), cross in spectra["cross"].items():
        separation = FOUR_LINES_Y_M[i] - FOUR_LINES_Y_M[j]
        separations.add(round(separation, 9))
        cross_psd = welch_expectation(frequency[band], spectra["spacing"],
                                      lambda nu, d=separation: isotropic_coherence(nu, d) * psd(nu))
        expected = cross_psd / reference_auto
        above = frequency[band] >= 0.1
        np.testing.assert_allclose(expected[above], isotropic_coherence(frequency[band][above], separation), atol=0.02)
        normalised = cross[band] / np.sqrt(spectra["auto"][i][band] * spectra["auto"][j][band])
        sigma = (1 - expected**2) / np.sqrt(2 * spectra["effective_segments"])
        error = np.abs(np.abs(normalised) - expected)
        assert np.all(error <= 5 * sigma), (separation, np.max(error / sigma))
        # Isotropy makes the cross-spectrum real and positive: zero phase, imaginary part noise only.
        assert np.all(np.abs(normalised.imag) <= 5 * sigma), separation
        coherent = expected >= 0.2
        phase = np.angle(normalised[coherent])
        phase_sigma = np.mean(sigma[coherent] / expected[coherent]) / np.sqrt(coherent.sum())
        assert abs(np.mean(phase)) <= 5 * phase_sigma, separation
    assert separations == {1.8, 2.2, 4.0, 5.8}


def test_every_line_has_the_psd_of_eq_16(rough_road, four_line_spectra):
    """Welch PSD of each line against eq 16 (smoothed by the Welch kernel), within 3 relative standard deviations
    1 / sqrt(N) for N effective segments in every bin (the deviation of Gaussian amplitudes, an upper bound here
    since the spectral representation's amplitudes are fixed)."""
    spectra = four_line_spectra
    frequency, band, psd = band_and_psd(rough_road, spectra)

    expected = welch_expectation(frequency[band], spectra["spacing"], psd)
    np.testing.assert_allclose(expected, psd(frequency[band]), rtol=0.4)
    tolerance = 3 / np.sqrt(spectra["effective_segments"])
    for line in range(len(FOUR_LINES_Y_M)):
        ratio = spectra["auto"][line][band] / expected
        assert np.all(np.abs(ratio - 1) <= tolerance), (line, ratio.min(), ratio.max())


def test_seeded_and_duplicate_lines_collapse(rough_road):
    first = generate_surface(rough_road, 60.0, FOUR_LINES_Y_M, seed=4)
    again = generate_surface(rough_road, 60.0, FOUR_LINES_Y_M, seed=4)
    other = generate_surface(rough_road, 60.0, FOUR_LINES_Y_M, seed=5)
    np.testing.assert_array_equal(first.elevation_m, again.elevation_m)
    assert not np.any(np.isclose(first.elevation_m, other.elevation_m).all(axis=1))
    duplicated = generate_surface(rough_road, 60.0, [1.2, 7.0, 5.2, 3.0, 7.0 - 1e-12, 5.2, 1.2 - 1e-10], seed=4)
    assert duplicated.lines_y_m.tolist() == FOUR_LINES_Y_M
    np.testing.assert_array_equal(duplicated.elevation_m, first.elevation_m)
    assert first.line_index(5.2 + 5e-10) == 1
    with pytest.raises(InputError, match=r"y = 4 m; lines at y = 7, 5.2, 3, 1.2 m"):
        first.line_index(4.0)


def test_near_coincident_lines_are_finite_and_nearly_equal(rough_road):
    """Lines 1e-6 m apart: C is singular to rounding at the lowest frequencies (eigen-based factor there); the
    lines differ by the rms that eq 19 predicts, sqrt(int S 2 (1 - chi) / int S), about 1e-5 relative."""
    lines_y = [1.0 + 1e-6, 1.0, 1.0 - 1e-6, -0.8]
    surface = generate_surface(rough_road, 200.0, lines_y, seed=6)
    assert np.all(np.isfinite(surface.elevation_m))
    gamma = np.linspace(rough_road.cutoff_low_cycles_m, rough_road.cutoff_high_cycles_m, 200001)
    psd = roughness_psd(gamma, roughness_coefficient(rough_road), 0.0, np.inf)
    predicted = np.sqrt(np.sum(psd * 2 * (1 - isotropic_coherence(gamma, 1e-6))) / np.sum(psd))
    assert 5e-6 < predicted < 2e-5
    scale = np.std(surface.elevation_m[1])
    for neighbour in (0, 2):
        relative = np.std(surface.elevation_m[neighbour] - surface.elevation_m[1]) / scale
        assert predicted / 2 < relative < 2 * predicted, (relative, predicted)
    assert np.std(surface.elevation_m[3] - surface.elevation_m[1]) / scale > 0.1


def test_interpolation_smooth_and_measured_surfaces(rough_road):
    profile = generate_profile(rough_road, 30.0, 1.8, seed=2)
    surface = surface_from_profile(profile, 0.9, -0.9)
    x = np.linspace(-1.0, 31.0, 997)
    for line, side in ((0, "left"), (1, "right")):
        np.testing.assert_array_equal(surface.elevation(x, line), profile.elevation(x, side))
        np.testing.assert_allclose(surface.slope(x, line), profile.slope(x, side), rtol=1e-12, atol=1e-15)
    assert surface.elevation(-0.5, 0) == 0.0 and surface.slope(30.5, 1) == 0.0
    assert surface.spacing_m == pytest.approx(rough_road.sample_spacing_m)
    with pytest.raises(InputError, match="left_y_m must be finite and above right_y_m"):
        surface_from_profile(profile, -0.9, 0.9)
    flat = smooth_surface(5.0, 20.0, 0.05, [0.0, 3.5, 3.5])
    assert flat.elevation_m.shape == (2, 401) and not np.any(flat.elevation_m)
    assert flat.x_m[0] == 5.0 and flat.lines_y_m.tolist() == [3.5, 0.0]


@pytest.mark.parametrize(
    "length_m, lines_y_m, message",
    [
        (100.0, [], "lines_y_m: at least one wheel line needed"),
        (100.0, [1.0, float("nan")], "lines_y_m must be finite"),
        (100.0, [0.0, float("inf")], "lines_y_m must be finite"),
        (100.0, list(np.arange(MAX_SURFACE_LINES + 1) * 0.5),
         f"{MAX_SURFACE_LINES + 1} distinct lines, at most {MAX_SURFACE_LINES}"),
        (100.0, ["left"], "lines_y_m must be numbers"),
        (-5.0, [0.0], "road length must be positive"),
        (float("nan"), [0.0], "road length must be positive"),
        (MAX_ROAD_STATIONS * 0.02 * 2, [0.0], "road stations"),
        (MAX_ROAD_STATIONS // 2 * 0.02, list(range(8)), f"8 lines × .* elevations, at most {MAX_SURFACE_SAMPLES:,}"),
    ],
)
def test_bad_input(rough_road, length_m, lines_y_m, message):
    assert MAX_SURFACE_SAMPLES < 8 * MAX_ROAD_STATIONS
    with pytest.raises(InputError, match=message) as error:
        generate_surface(rough_road, length_m, lines_y_m, seed=1)
    assert "\n" not in str(error.value)
