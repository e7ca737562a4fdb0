"""Road surface irregularities (§2.4): Gaussian roughness with the PSD of eq 16 on two correlated tracks.

* PSD (eq 16), one-sided in the spatial frequency gamma (cycles/m): S(gamma) = a gamma^-2 for
  gamma_0 < gamma < gamma_J, else 0; the variance is a (1/gamma_0 - 1/gamma_J).
* Classes: the paper's good / ordinary / damaged ranges of a, or ISO 8608 classes A–H (Gd(n0) at
  n0 = 0.1 cycles/m, waviness 2, so a = Gd(n0) n0^2).
* Left and right tracks a trackwidth d apart on an isotropic surface (eq 18) have the coherence of eq 19,
  chi = |S_lr| / S, whose closed form for this PSD is chi = 2 pi gamma d K1(2 pi gamma d).
* Generation by spectral representation (the sum-of-cosines procedure of Hwang & Nowak, ref. 8) on an FFT
  grid: each frequency line has the PSD's amplitude and a uniform random phase; the right track takes chi of
  the left track's line plus sqrt(1 - chi^2) of an independent one, so its cross-spectrum is chi S.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from vbi_common.errors import InputError
from vbi_common.files import atomic_output
from vbi_common.scenario import Road, read_input_file

#: Default coefficient a (m^2 cycles/m, i.e. S in m^2/(cycles/m) times gamma^2) per class of §2.4: the middle of
#: each range (good: a < 0.4e-6; ordinary 0.4e-6..0.64e-6; damaged 0.64e-6..1e-6).
PAPER_CLASS_COEFFICIENTS = {"good": 0.2e-6, "ordinary": 0.52e-6, "damaged": 0.82e-6}
PAPER_CLASS_RANGES = {"good": (0.0, 0.4e-6), "ordinary": (0.4e-6, 0.64e-6), "damaged": (0.64e-6, 1.0e-6)}
ISO_REFERENCE_FREQUENCY_CYCLES_M = 0.1
#: ISO 8608 geometric-mean Gd(n0) in m^3 for classes A..H (16e-6 * 4^k).
ISO_CLASS_GD_N0 = {name: 16e-6 * 4.0**index for index, name in enumerate("ABCDEFGH")}
#: Most stations of a generated profile (335 km at the default 0.02 m; its time and memory in bench/README.md).
MAX_ROAD_STATIONS = 2**24
#: Largest road profile CSV read (about 800,000 stations, 16 km at 0.02 m; its parse in bench/README.md).
MAX_PROFILE_CSV_BYTES = 32 * 2**20
#: Fewest samples per segment of a Welch estimate (:func:`estimate_spectra`).
MIN_WELCH_SEGMENT_SAMPLES = 64


def roughness_coefficient(road: Road) -> float:
    """The coefficient a of eq 16 for the scenario's road (explicit value, paper class or ISO class)."""
    if road.roughness_coefficient_m_cycle is not None:
        return road.roughness_coefficient_m_cycle
    if road.roughness_class in PAPER_CLASS_COEFFICIENTS:
        return PAPER_CLASS_COEFFICIENTS[road.roughness_class]
    return ISO_CLASS_GD_N0[road.roughness_class] * ISO_REFERENCE_FREQUENCY_CYCLES_M**2


def roughness_psd(frequency_cycles_m, coefficient: float, cutoff_low: float, cutoff_high: float) -> np.ndarray:
    """S(gamma) of eq 16 (one-sided, m^2 per cycle/m)."""
    gamma = np.asarray(frequency_cycles_m, dtype=float)
    inside = (gamma > cutoff_low) & (gamma < cutoff_high)
    with np.errstate(divide="ignore"):
        return np.where(inside, coefficient / np.where(inside, gamma, 1.0) ** 2, 0.0)


def isotropic_coherence(frequency_cycles_m, track_width_m: float) -> np.ndarray:
    """chi(gamma) of eq 19 in closed form: b K1(b) with b = 2 pi gamma d (1 at gamma = 0)."""
    import scipy.special

    b = 2.0 * np.pi * np.asarray(frequency_cycles_m, dtype=float) * track_width_m
    with np.errstate(invalid="ignore", over="ignore"):
        value = b * scipy.special.k1(np.where(b > 0, b, 1.0))
    return np.where(b > 0, value, 1.0)


def isotropic_coherence_integral(frequency_cycles_m: float, track_width_m: float) -> float:
    """chi(gamma) of eq 19 by direct quadrature of the Fourier integral (QUADPACK's QAWF)."""
    b = 2.0 * np.pi * frequency_cycles_m * track_width_m
    if b == 0:
        return 1.0
    import scipy.integrate

    value, _ = scipy.integrate.quad(lambda lam: (1.0 + lam**2) ** -1.5, 0.0, np.inf, weight="cos", wvar=b)
    return float(value)


@dataclass(frozen=True)
class RoadProfile:
    """Elevation of the left and right wheel tracks (m, up) at stations x (m, increasing)."""

    x_m: np.ndarray
    left_m: np.ndarray
    right_m: np.ndarray

    @property
    def spacing_m(self) -> float:
        return float(self.x_m[1] - self.x_m[0]) if self.x_m.size > 1 else 0.0

    def track(self, side: str) -> np.ndarray:
        return self.left_m if side == "left" else self.right_m

    def elevation(self, x_m, side: str) -> np.ndarray:
        """r(x) on one track, linear between stations; zero outside the profile."""
        return np.interp(x_m, self.x_m, self.track(side), left=0.0, right=0.0)

    @cached_property
    def _gradients(self) -> dict[str, np.ndarray]:
        if self.x_m.size < 2:
            return {"left": np.zeros(1), "right": np.zeros(1)}
        return {side: np.gradient(self.track(side), self.x_m) for side in ("left", "right")}

    def slope(self, x_m, side: str) -> np.ndarray:
        """dr/dx on one track (central differences, linear between stations): the convective input V dr/dx."""
        return np.interp(x_m, self.x_m, self._gradients[side], left=0.0, right=0.0)

    def write_csv(self, path: Path) -> None:
        """Columns x_m,left_m,right_m; written atomically."""
        with atomic_output(path) as temporary, open(temporary, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["x_m", "left_m", "right_m"])
            writer.writerows(
                [f"{x:.9g}", f"{left:.9g}", f"{right:.9g}"] for x, left, right in zip(self.x_m, self.left_m, self.right_m)
            )


def station_count(length_m: float, spacing_m: float, option: str = "road length") -> int:
    """Stations of a profile covering ``length_m`` every ``spacing_m`` (both ends included); InputError naming
    ``option`` beyond :data:`MAX_ROAD_STATIONS`, before anything is allocated."""
    stations = np.ceil(length_m / spacing_m) + 1
    if not stations <= MAX_ROAD_STATIONS:
        raise InputError(
            f"{option}: {length_m:g} m at road.sample_spacing_m = {spacing_m:g} m is {stations:.3g} road stations, "
            f"at most {MAX_ROAD_STATIONS:,} ({(MAX_ROAD_STATIONS - 1) * spacing_m / 1e3:.4g} km) allowed"
        )
    return int(stations)


def smooth_profile(start_m: float, length_m: float, spacing_m: float) -> RoadProfile:
    x = start_m + spacing_m * np.arange(station_count(length_m, spacing_m))
    return RoadProfile(x, np.zeros_like(x), np.zeros_like(x))


def generate_profile(
    road: Road, length_m: float, track_width_m: float, seed: int | None = None, start_m: float = 0.0
) -> RoadProfile:
    """A seeded pair of rough tracks of the given length (eqs 16, 18–19), stations every ``sample_spacing_m``."""
    if not (length_m > 0 and np.isfinite(length_m)):
        raise InputError(f"road length must be positive and finite, got {length_m}")
    if not (track_width_m >= 0 and np.isfinite(track_width_m)):
        raise InputError(f"trackwidth must be zero (one track) or positive, got {track_width_m}")
    spacing = road.sample_spacing_m
    count = station_count(length_m, spacing)
    samples = 1 << int(np.ceil(np.log2(max(count, 2))))
    generator = np.random.default_rng(road.seed if seed is None else seed)
    frequency = np.fft.rfftfreq(samples, d=spacing)
    resolution = frequency[1]
    psd = roughness_psd(frequency, roughness_coefficient(road), road.cutoff_low_cycles_m, road.cutoff_high_cycles_m)
    amplitude = np.sqrt(2.0 * psd * resolution)
    coherence = isotropic_coherence(frequency, track_width_m)
    phase_left = generator.uniform(0.0, 2.0 * np.pi, frequency.size)
    phase_own = generator.uniform(0.0, 2.0 * np.pi, frequency.size)
    left_lines = amplitude * np.exp(1j * phase_left)
    right_lines = amplitude * (coherence * np.exp(1j * phase_left) + np.sqrt(1.0 - coherence**2) * np.exp(1j * phase_own))
    scale = samples / 2.0
    left = np.fft.irfft(left_lines * scale, n=samples)[:count]
    right = np.fft.irfft(right_lines * scale, n=samples)[:count]
    x = start_m + spacing * np.arange(count)
    return RoadProfile(x, left, right)


def load_profile_csv(path: str | Path) -> RoadProfile:
    """A measured profile: CSV with header x_m,left_m,right_m, x strictly increasing and evenly spaced; a regular
    file of at most :data:`MAX_PROFILE_CSV_BYTES`."""
    path = Path(path)
    content = read_input_file(path, MAX_PROFILE_CSV_BYTES, "road profile CSV (road.profile_csv)", InputError)
    try:
        reader = csv.reader(io.StringIO(content.decode("utf-8"), newline=""))
        header = [name.strip() for name in next(reader, [])]
        rows = [row for row in reader if row]
    except (UnicodeDecodeError, csv.Error) as error:
        raise InputError(f"{path}: road profile CSV is not UTF-8 text in CSV form ({error})") from None
    if header != ["x_m", "left_m", "right_m"]:
        raise InputError(f"{path}: header must be x_m,left_m,right_m, got {','.join(header)}")
    try:
        data = np.array(rows, dtype=float)
    except ValueError as error:
        raise InputError(f"{path}: road profile values must be numbers ({error})") from None
    if data.ndim != 2 or data.shape[1] != 3 or data.shape[0] < 2:
        raise InputError(f"{path}: need at least two rows of three columns x_m,left_m,right_m")
    if not np.all(np.isfinite(data)):
        raise InputError(f"{path}: road profile values must be finite")
    x = data[:, 0]
    steps = np.diff(x)
    if np.any(steps <= 0):
        raise InputError(f"{path}: x_m must be strictly increasing")
    return RoadProfile(x, data[:, 1], data[:, 2])


def road_profile(road: Road, length_m: float, track_width_m: float, start_m: float = 0.0, seed: int | None = None) -> RoadProfile:
    """The scenario's road over [start, start + length]: smooth, generated (rough) or loaded from CSV."""
    if road.surface == "smooth":
        return smooth_profile(start_m, length_m, road.sample_spacing_m)
    if road.surface == "csv":
        return load_profile_csv(road.profile_csv)
    return generate_profile(road, length_m, track_width_m, seed, start_m)


def estimate_spectra(profiles: list[RoadProfile], segment_m: float = 80.0) -> dict[str, np.ndarray]:
    """Welch estimates averaged over profiles: PSD of each track and the coherence |S_lr| / sqrt(S_ll S_rr)."""
    import scipy.signal

    spacing = profiles[0].spacing_m
    per_segment = segment_m / spacing
    if not per_segment >= MIN_WELCH_SEGMENT_SAMPLES * (1 - 1e-9):
        raise InputError(
            f"Welch segment of {segment_m:g} m holds {per_segment:.3g} stations {spacing:g} m apart, at least "
            f"{MIN_WELCH_SEGMENT_SAMPLES} ({MIN_WELCH_SEGMENT_SAMPLES * spacing:g} m) needed"
        )
    segment = 1 << int(round(np.log2(per_segment)))
    options = dict(fs=1.0 / spacing, nperseg=segment, window="hann", detrend=False)
    left = right = cross = 0.0
    for profile in profiles:
        frequency, left_psd = scipy.signal.welch(profile.left_m, **options)
        _, right_psd = scipy.signal.welch(profile.right_m, **options)
        _, cross_psd = scipy.signal.csd(profile.left_m, profile.right_m, **options)
        left, right, cross = left + left_psd, right + right_psd, cross + cross_psd
    count = len(profiles)
    left, right, cross = left / count, right / count, cross / count
    with np.errstate(invalid="ignore", divide="ignore"):
        coherence = np.abs(cross) / np.sqrt(left * right)
    return {"frequency_cycles_m": frequency, "left_psd": left, "right_psd": right, "coherence": coherence}
