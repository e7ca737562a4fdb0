"""The ambient modal forces against independent numbers: the PSD S_p A_c / m inside the band by Welch, independence
of the modes, bit-for-bit range independence, the documented definition (seeded blocks through the band-pass,
continuous across blocks), and a single mode's displacement variance against the random-vibration integral."""

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.signal

from bridge_sim.ambient import FILTER_ORDER, NOISE_STREAM_KEY, AmbientLoad
from bridge_sim.response import ModalOscillators


def ambient(band_hz=(0.5, 50.0), time_step_s=2e-3, seed=11, pressure=2.0, area=0.5, mass=400.0) -> AmbientLoad:
    return AmbientLoad(pressure_psd_pa2_per_hz=pressure, band_hz=band_hz, correlation_area_m2=area,
                       mass_per_area_kg_m2=mass, time_step_s=time_step_s, seed=seed)


def test_psd_is_pressure_psd_times_area_over_mass_inside_the_band():
    load = ambient()
    expected = 2.0 * 0.5 / 400.0  # S_p A_c / m
    forces = load.modal_forces(2, 0, 300_000)  # 600 s at 500 Hz
    frequency, psd = scipy.signal.welch(forces, fs=500.0, nperseg=10_000, axis=-1)
    interior = (frequency >= 1.0) & (frequency <= 25.0)  # Butterworth gain^2 > 0.996 there
    # ~120 segments per bin (rel. error 0.09 each), ~480 bins per mode: the mean is good to ~0.5 %.
    assert np.mean(psd[:, interior]) == pytest.approx(expected, rel=0.03)
    assert np.max(psd[:, frequency >= 100.0]) < 0.01 * expected  # 1 / (1 + 2^8) of S_F at 2 high
    assert np.max(psd[:, (frequency > 0.0) & (frequency <= 0.125)]) < 0.01 * expected


def test_modes_are_uncorrelated():
    load = ambient()
    steps = 300_000
    forces = load.modal_forces(13, 0, steps)
    forces /= forces.std(axis=1, keepdims=True)
    # Two independent processes of one band [f1, f2]: var r = int rho^2 dtau / T = 1 / (2 (f2 - f1) T).
    bound = 5.0 * np.sqrt(1.0 / (2.0 * 49.5 * steps * 2e-3))
    upper = np.triu_indices(13, 1)
    for lag in (0, 5, 50):
        correlation = forces[:, lag:] @ forces[:, : steps - lag].T / (steps - lag)
        assert np.max(np.abs(correlation[upper])) < bound
        assert np.max(np.abs(correlation.T[upper])) < bound


@pytest.mark.parametrize("band_hz", [(0.5, 20.0), (0.02, 20.0)])  # a warm-up shorter / ten times longer than a block
def test_any_range_gives_the_same_values_bit_for_bit(band_hz):
    load = ambient(band_hz=band_hz, time_step_s=0.01)
    size = load.block_steps
    assert size == 6000
    whole = load.modal_forces(13, 0, 4 * size)
    for first, count in ((0, 1), (size - 7, 20), (size, size), (2 * size + 3, 2 * size - 10), (5, 4 * size - 5)):
        assert np.array_equal(load.modal_forces(13, first, count), whole[:, first : first + count])
    assert np.array_equal(load.modal_forces(5, size - 100, 300), whole[:5, size - 100 : size + 200])
    assert not np.any(ambient(band_hz=band_hz, time_step_s=0.01, seed=12).modal_forces(1, 0, 10) == whole[:1, :10])


def test_series_is_the_seeded_noise_through_the_band_pass_continuously():
    """The documented definition rebuilt here: block b of mode k is sqrt(S_F / (2 dt)) times standard normals of
    default_rng([seed, NOISE_STREAM_KEY, k, 2 b + 1 (b >= 0) or -2 b]), drawn in single precision; one filter run
    over all blocks from far back agrees with the block-wise series up to rounding (the warm-up's transient is
    below 1e-12)."""
    load = ambient(band_hz=(0.5, 20.0), time_step_s=0.01)
    size, modes = load.block_steps, 3
    sigma = np.sqrt(load.modal_force_psd_n2_per_kg_hz / (2.0 * 0.01))
    blocks = range(-3, 3)
    noise = np.concatenate([[np.random.default_rng([11, NOISE_STREAM_KEY, k, 2 * b + 1 if b >= 0 else -2 * b])
                             .standard_normal(size, dtype=np.float32) for k in range(modes)] for b in blocks], axis=1)
    band_pass = scipy.signal.butter(FILTER_ORDER, [0.5, 20.0], btype="bandpass", fs=100.0, output="sos")
    continuous = scipy.signal.sosfilt(band_pass, sigma * noise, axis=-1)[:, 3 * size :]
    blockwise = load.modal_forces(modes, 0, 3 * size)
    # Rounding: the two runs' filter states differ by ~1e-13 of the rms (their sums started at other samples).
    assert np.max(np.abs(blockwise - continuous)) < 1e-11 * np.std(continuous)


def oscillator_variance(load: AmbientLoad, frequency_hz: float, damping_ratio: float, seconds: float) -> float:
    """Var T of 8 identical modes (independent replicates) driven by the ambient forces from rest, after 20 s."""
    replicas, dt = 8, load.time_step_s
    model = SimpleNamespace(angular_frequencies_rad_s=np.full(replicas, 2.0 * np.pi * frequency_hz),
                            damping_ratios=np.full(replicas, damping_ratio), mode_count=replicas)
    steps = round((seconds + 20.0) / dt)
    forces = load.modal_forces(replicas, 0, steps)
    displacement, _ = ModalOscillators(model, dt).propagate(np.zeros((1, 2 * replicas)), forces[None])
    return float(np.mean(displacement[0, :, round(20.0 / dt) :] ** 2))


def variance_integral(load: AmbientLoad, frequency_hz: float, damping_ratio: float) -> float:
    """int_0^{fs/2} S_F |G(f)|^2 |H(f)|^2 sinc^4(f dt) df, H = 1 / (w_k^2 - w^2 + 2 i zeta w_k w), G the band-pass
    (the Butterworth of the documented order and band), sinc^4 the spectrum of the first-order hold's linear
    interpolation between steps."""
    dt = load.time_step_s
    frequency = np.linspace(0.0, 0.5 / dt, 1_000_001)
    band_pass = scipy.signal.butter(FILTER_ORDER, list(load.band_hz), btype="bandpass", fs=1.0 / dt, output="sos")
    _, gain = scipy.signal.sosfreqz(band_pass, worN=frequency, fs=1.0 / dt)
    omega, omega_k = 2.0 * np.pi * frequency, 2.0 * np.pi * frequency_hz
    transfer = 1.0 / (omega_k**2 - omega**2 + 2j * damping_ratio * omega_k * omega)
    spectrum = load.modal_force_psd_n2_per_kg_hz * np.abs(gain * transfer) ** 2 * np.sinc(frequency * dt) ** 4
    return float(np.trapezoid(spectrum, frequency))


def test_single_mode_variance_matches_random_vibration_theory():
    # Var of T from 600 s x 8 replicas: relative std sqrt(1 / (zeta w_k T)) / sqrt(8) = 0.9 %.
    frequency_hz, zeta = 8.0, 0.05
    wide = ambient(band_hz=(0.5, 50.0), time_step_s=1e-3)
    # White forces of one-sided PSD S_F: Var T = S_F int_0^inf |H|^2 df = S_F / (2 pi) * pi / (4 zeta w_k^3)
    # = S_F / (8 zeta w_k^3).
    white = wide.modal_force_psd_n2_per_kg_hz / (8.0 * zeta * (2.0 * np.pi * frequency_hz) ** 3)
    # The band removes the quasi-static part below 0.5 Hz, ~0.5 Hz S_F / w_k^4 = 0.4 % of it.
    assert variance_integral(wide, frequency_hz, zeta) == pytest.approx(white, rel=0.01)
    assert oscillator_variance(wide, frequency_hz, zeta, 600.0) == pytest.approx(white, rel=0.04)
    edge = ambient(band_hz=(0.5, frequency_hz), time_step_s=1e-3)  # the mode at the band's -3 dB edge
    expected = variance_integral(edge, frequency_hz, zeta)
    assert expected == pytest.approx(0.5 * white, rel=0.1)
    assert oscillator_variance(edge, frequency_hz, zeta, 600.0) == pytest.approx(expected, rel=0.04)


@pytest.mark.parametrize(("changes", "field"), [
    ({"band_hz": (0.0, 10.0)}, "ambient.band_hz"),
    ({"band_hz": (10.0, 5.0)}, "ambient.band_hz"),
    ({"band_hz": (0.5, 250.0)}, r"ambient.band_hz .* 250 Hz"),  # the Nyquist frequency at dt = 2 ms
    ({"pressure": 0.0}, "ambient.pressure_psd_pa2_per_hz"),
    ({"pressure": -1.0}, "ambient.pressure_psd_pa2_per_hz"),
    ({"area": 0.0}, "ambient.correlation_area_m2"),
])
def test_bad_values_name_the_field(changes, field):
    with pytest.raises(ValueError, match=field):
        ambient(**changes)
