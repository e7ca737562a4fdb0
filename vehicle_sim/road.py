"""Road surface irregularities (§2.4): one Gaussian surface with the PSD of eq 16, read along any set of wheel lines
(the PSD, its classes and the coherence of eq 19: :mod:`vehicle_sim.road_spectrum`; profiles and their CSV files:
:mod:`vehicle_sim.road_profile`).

* Generation by spectral representation (the sum-of-cosines procedure of Hwang & Nowak, ref. 8): each frequency
  line has the PSD's amplitude and uniform random phases. For several wheel lines (lanes, both directions) each
  frequency combines one independent unit phasor per line through the lower Cholesky factor of the lines'
  coherence matrix C_ij = chi(gamma, |y_i - y_j|), so every pair of lines at separation dy has the coherence of
  eq 19 at dy. For two tracks this is the left track's phasor for the left track and chi of it plus
  sqrt(1 - chi^2) of an independent one for the right (:func:`generate_profile`).
* One surface per seed, whatever the stretch asked for: stations lie on one grid x = j dx (j integer, dx the
  road's ``sample_spacing_m``), and the surface is a sum of tiles fixed by the seed alone. Tile t is a spectral
  representation of n stations (:func:`tile_stations`: at least :data:`TILE_LONGEST_WAVELENGTHS` of the longest
  wavelength 1/gamma_0) with its phases from ``SeedSequence([seed, t'])`` (t' = 2t, or -2t - 1 for t < 0),
  covering stations (t - 1/2) n/2 to (t + 3/2) n/2, weighted by sin(pi u / n) at its station u; each station
  lies in two tiles whose weights are sine and cosine of one angle, so the variance and the coherence of eq 19
  hold everywhere and the surface is smooth. Two stations dx_lag apart share the tiles' weights up to
  cos(pi dx_lag / (n dx)), a PSD shifted by 1/(2 n dx) (0.0008 cycles/m at the defaults, 5 % of gamma_0). A
  stretch is the tiles' sum at its stations: equal on any common part of two stretches, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from vbi_common.errors import InputError
from vbi_common.scenario import Road
from vehicle_sim.road_profile import MAX_ROAD_STATIONS, RoadProfile, load_profile_csv, smooth_profile, station_count
from vehicle_sim.road_spectrum import isotropic_coherence, roughness_coefficient, roughness_psd

#: Most wheel lines of one road surface.
MAX_SURFACE_LINES = 64
#: Most lines × stations of one road surface (its elevations are held at once).
MAX_SURFACE_SAMPLES = 4 * MAX_ROAD_STATIONS
#: Lines y closer than this (m) are one line.
LINE_TOLERANCE_M = 1e-9
#: A tile of the synthesis holds at least this many of the longest wavelength 1/gamma_0 (:func:`tile_stations`).
TILE_LONGEST_WAVELENGTHS = 8
#: Fewest and most stations of a tile.
TILE_STATIONS_RANGE = (2**10, 2**20)
#: Most elements (lines^2 × frequencies) of the coherence matrices factored at once.
_FACTOR_BLOCK_ELEMENTS = 2**21
#: Most elements of a tile's coherence factors kept between calls (those of more lines are factored per tile).
_FACTOR_CACHE_ELEMENTS = 2**22
#: Tiles kept between calls, and their most elevations (lines × stations) each.
_TILE_CACHE_TILES = 16
_TILE_CACHE_ELEMENTS = 2**18


def _check_length(length_m: float) -> None:
    if not (length_m > 0 and np.isfinite(length_m)):
        raise InputError(f"road length must be positive and finite, got {length_m}")


def generate_profile(
    road: Road, length_m: float, track_width_m: float, seed: int | None = None, start_m: float = 0.0
) -> RoadProfile:
    """A seeded pair of rough tracks (eqs 16, 18–19), stations every ``sample_spacing_m``.

    The two-line :func:`generate_surface` with the left track at y = d and the right one at y = 0; ``road``,
    ``length_m``, ``seed`` and ``start_m`` are those of :func:`generate_surface`.

    Parameters
    ----------
    track_width_m : float
        d [m]; 0 gives one track (both sides equal).

    Returns
    -------
    RoadProfile
        The left track (y = d) and the right one (y = 0).

    Raises
    ------
    InputError
        For a length or trackwidth that is not positive and finite, or beyond the station limits.
    """
    _check_length(length_m)
    if not (track_width_m >= 0 and np.isfinite(track_width_m)):
        raise InputError(f"trackwidth must be zero (one track) or positive, got {track_width_m}")
    surface = generate_surface(road, length_m, [track_width_m, 0.0], seed, start_m)
    left = surface.elevation_m[0]
    right = surface.elevation_m[-1] if surface.line_count > 1 else left.copy()
    return RoadProfile(surface.x_m, left, right)


def road_profile(road: Road, length_m: float, track_width_m: float, start_m: float = 0.0,
                 seed: int | None = None) -> RoadProfile:
    """The scenario's road over [start, start + length]: smooth, generated (rough) or loaded from CSV.

    Parameters
    ----------
    road : Road
        The scenario's road.
    length_m, track_width_m, start_m : float
        Length, trackwidth d and start [m].
    seed : int, optional
        Default: the road's.

    Returns
    -------
    RoadProfile
        Both tracks over the stretch (a CSV profile: the file's stations).

    Raises
    ------
    InputError
        As :func:`generate_profile` and :func:`~vehicle_sim.road_profile.load_profile_csv`.
    """
    if road.surface == "smooth":
        return smooth_profile(start_m, length_m, road.sample_spacing_m)
    if road.surface == "csv":
        return load_profile_csv(road.profile_csv)
    return generate_profile(road, length_m, track_width_m, seed, start_m)


@dataclass(frozen=True)
class RoadSurface:
    """Elevation (m, up) of wheel lines at lateral positions y (m, from the largest down) on the deck, at stations
    x (m, increasing, evenly spaced); ``elevation_m`` is lines × stations."""

    x_m: np.ndarray
    lines_y_m: np.ndarray
    elevation_m: np.ndarray

    def __post_init__(self):
        if self.elevation_m.shape != (self.lines_y_m.size, self.x_m.size):
            raise InputError(
                f"road surface elevation_m is {self.elevation_m.shape}, lines × stations "
                f"({self.lines_y_m.size}, {self.x_m.size}) expected"
            )
        if np.any(np.diff(self.lines_y_m) >= 0):
            raise InputError(f"road surface lines_y_m must decrease strictly, got {self.lines_y_m.tolist()}")

    @property
    def spacing_m(self) -> float:
        return float(self.x_m[1] - self.x_m[0]) if self.x_m.size > 1 else 0.0

    @property
    def line_count(self) -> int:
        return int(self.lines_y_m.size)

    def line_index(self, y_m: float) -> int:
        """The line at lateral position ``y_m``.

        Parameters
        ----------
        y_m : float
            Lateral position [m].

        Returns
        -------
        int
            The index of the line in ``lines_y_m``.

        Raises
        ------
        InputError
            If no line lies within :data:`LINE_TOLERANCE_M`.
        """
        distance = np.abs(self.lines_y_m - y_m)
        index = int(np.argmin(distance))
        if not distance[index] <= LINE_TOLERANCE_M:
            raise InputError(
                f"no road surface line at y = {y_m:.9g} m; "
                f"lines at y = {', '.join(f'{y:.9g}' for y in self.lines_y_m)} m"
            )
        return index

    def _check_line(self, line: int) -> int:
        if not 0 <= line < self.line_count:
            raise InputError(f"road surface line {line} out of range, {self.line_count} lines")
        return line

    def elevation(self, x_m, line: int) -> np.ndarray:
        """r(x) on one line, linear between stations; zero outside the surface.

        Parameters
        ----------
        x_m : array_like
            Positions [m].
        line : int
            The line's index.

        Returns
        -------
        numpy.ndarray
            Elevation [m], up.
        """
        return np.interp(x_m, self.x_m, self.elevation_m[self._check_line(line)], left=0.0, right=0.0)

    @cached_property
    def _gradients(self) -> np.ndarray:
        if self.x_m.size < 2:
            return np.zeros_like(self.elevation_m)
        return np.gradient(self.elevation_m, self.x_m, axis=1)

    def slope(self, x_m, line: int) -> np.ndarray:
        """dr/dx on one line (central differences, linear between stations): the convective input V dr/dx.

        The parameters are those of :meth:`elevation`; the slope is in m/m.
        """
        return np.interp(x_m, self.x_m, self._gradients[self._check_line(line)], left=0.0, right=0.0)


def _wheel_lines(lines_y_m, stations: int) -> np.ndarray:
    """Lateral positions sorted from the largest down, those within :data:`LINE_TOLERANCE_M` merged; InputError on
    no line, non-finite y, more than :data:`MAX_SURFACE_LINES` lines or :data:`MAX_SURFACE_SAMPLES` elements."""
    try:
        y = np.asarray(lines_y_m, dtype=float).reshape(-1)
    except (TypeError, ValueError) as error:
        raise InputError(f"road surface lines_y_m must be numbers ({error})") from None
    if y.size == 0:
        raise InputError("road surface lines_y_m: at least one wheel line needed, got none")
    if not np.all(np.isfinite(y)):
        raise InputError(f"road surface lines_y_m must be finite, got {y.tolist()}")
    y = np.sort(y)[::-1]
    kept = [y[0]]
    for value in y[1:]:
        if kept[-1] - value > LINE_TOLERANCE_M:
            kept.append(value)
    if len(kept) > MAX_SURFACE_LINES:
        raise InputError(f"road surface lines_y_m: {len(kept)} distinct lines, at most {MAX_SURFACE_LINES} allowed")
    if len(kept) * stations > MAX_SURFACE_SAMPLES:
        raise InputError(
            f"road surface: {len(kept)} lines × {stations:,} stations = {len(kept) * stations:,} elevations, "
            f"at most {MAX_SURFACE_SAMPLES:,} allowed"
        )
    return np.array(kept)


def _coherence_factor(frequency_cycles_m: np.ndarray, lines_y_m: np.ndarray) -> np.ndarray:
    """Lower-triangular L (lines × lines × frequencies) with L L^T = C, C_ij = chi(gamma, |y_i - y_j|) of eq 19.

    Column-wise Cholesky recursion vectorised over the frequencies (for two lines L = [[1, 0], [chi,
    sqrt(1 - chi^2)]] exactly). At frequencies where it breaks down (a negative pivot, or a zero one before the
    last column: lines so close, or gamma so low, that C is singular to rounding), L comes instead from C's
    eigen-decomposition with its negative eigenvalues set to zero, made triangular by a QR factorisation; L L^T
    then differs from C by those eigenvalues, rounding of order lines × 1e-16."""
    count = lines_y_m.size
    separation = np.abs(lines_y_m[:, None] - lines_y_m[None, :])
    distances, inverse = np.unique(separation, return_inverse=True)
    coherence = isotropic_coherence(frequency_cycles_m[None, :], distances[:, None])
    matrix = coherence[inverse.reshape(count, count)]
    factor = np.zeros_like(matrix)
    with np.errstate(invalid="ignore", divide="ignore"):
        for column in range(count):
            pivot = matrix[column, column] - np.sum(factor[column, :column] ** 2, axis=0)
            factor[column, column] = np.sqrt(pivot)
            below = matrix[column + 1 :, column] - np.sum(factor[column + 1 :, :column] * factor[column, :column],
                                                          axis=1)
            factor[column + 1 :, column] = below / factor[column, column]
    failed = ~np.all(np.isfinite(factor), axis=(0, 1))
    if np.any(failed):
        stacked = np.moveaxis(matrix[:, :, failed], -1, 0)
        values, vectors = np.linalg.eigh(stacked)
        root = vectors * np.sqrt(np.clip(values, 0.0, None))[:, None, :]
        upper = np.linalg.qr(np.swapaxes(root, 1, 2), mode="r")
        lower = np.swapaxes(upper, 1, 2) * np.where(np.diagonal(upper, axis1=1, axis2=2) < 0, -1.0, 1.0)[:, None, :]
        factor[:, :, failed] = np.moveaxis(lower, 0, -1)
    return factor


def tile_stations(road: Road) -> int:
    """Stations n of a tile of the synthesis.

    The least power of two of at least :data:`TILE_LONGEST_WAVELENGTHS` / (gamma_0 dx), within
    :data:`TILE_STATIONS_RANGE` (2^15, 655 m, at the defaults).

    Parameters
    ----------
    road : Road
        The scenario's road (gamma_0, dx).

    Returns
    -------
    int
    """
    wanted = TILE_LONGEST_WAVELENGTHS / (road.cutoff_low_cycles_m * road.sample_spacing_m)
    low, high = TILE_STATIONS_RANGE
    return int(np.clip(2.0 ** np.ceil(np.log2(max(wanted, 1.0))), low, high))


def grid_stations(start_m: float, length_m: float, spacing_m: float) -> np.ndarray:
    """Indices j of the road grid x = j dx covering [start, start + length].

    Parameters
    ----------
    start_m, length_m, spacing_m : float
        Start, length and dx [m].

    Returns
    -------
    numpy.ndarray
        From the first index at or before the start to the last at or after the end.

    Raises
    ------
    InputError
        Beyond :data:`MAX_ROAD_STATIONS`, before anything is allocated.
    """
    station_count(length_m, spacing_m)
    first = int(np.floor(start_m / spacing_m + 1e-9))
    last = max(int(np.ceil((start_m + length_m) / spacing_m - 1e-9)), first + 1)
    station_count((last - first) * spacing_m, spacing_m)
    return np.arange(first, last + 1)


def _factor_blocks(lines_y_m: np.ndarray, tile: int, spacing_m: float):
    """(frequency slice, coherence factor) over a tile's frequencies, :data:`_FACTOR_BLOCK_ELEMENTS` at a time."""
    frequency = np.fft.rfftfreq(tile, d=spacing_m)
    block = max(1, _FACTOR_BLOCK_ELEMENTS // lines_y_m.size**2)
    for start in range(0, frequency.size, block):
        part = slice(start, start + block)
        yield part, _coherence_factor(frequency[part], lines_y_m)


@lru_cache(maxsize=4)
def _kept_factor_blocks(lines_y_m: tuple[float, ...], tile: int, spacing_m: float, block_elements: int) -> tuple:
    """:func:`_factor_blocks` kept, keyed also by ``block_elements``, the :data:`_FACTOR_BLOCK_ELEMENTS` they were
    made with."""
    return tuple(_factor_blocks(np.array(lines_y_m), tile, spacing_m))


def _tile_factor_blocks(lines_y_m: np.ndarray, tile: int, spacing_m: float):
    """The factor blocks of :func:`_factor_blocks`, kept between calls up to :data:`_FACTOR_CACHE_ELEMENTS`."""
    if lines_y_m.size**2 * (tile // 2 + 1) <= _FACTOR_CACHE_ELEMENTS:
        return _kept_factor_blocks(tuple(lines_y_m.tolist()), tile, spacing_m, _FACTOR_BLOCK_ELEMENTS)
    return _factor_blocks(lines_y_m, tile, spacing_m)


def _tile_key(tile: int) -> int:
    """A tile index as the non-negative integer of its SeedSequence: 0, 1, 2, ... to 0, 2, 4, ... and -1, -2,
    ... to 1, 3, ..."""
    return 2 * tile if tile >= 0 else -2 * tile - 1


def _tile_elevation(spectrum: tuple, seed: int, tile: int, lines_y_m: tuple[float, ...]) -> np.ndarray:
    """One tile's spectral representation (lines × n, read-only) for ``spectrum`` = (n, dx, a, gamma_0, gamma_J):
    line k's spectrum is the PSD's amplitude times sum_j L_kj exp(i phase_j), one uniform phase per line and
    frequency drawn line by line from the largest y down from ``SeedSequence([seed, tile])``."""
    samples, spacing, coefficient, cutoff_low, cutoff_high = spectrum
    frequency = np.fft.rfftfreq(samples, d=spacing)
    psd = roughness_psd(frequency, coefficient, cutoff_low, cutoff_high)
    amplitude = np.sqrt(2.0 * psd * frequency[1]) * (samples / 2.0)
    lines = np.array(lines_y_m)
    generator = np.random.default_rng(np.random.SeedSequence([seed, _tile_key(tile)]))
    phasors = np.empty((lines.size, frequency.size), dtype=complex)
    for line in phasors:
        phase = generator.uniform(0.0, 2.0 * np.pi, frequency.size)
        np.cos(phase, out=line.real)
        np.sin(phase, out=line.imag)
    spectrum_lines = np.empty_like(phasors)
    for part, factor in _tile_factor_blocks(lines, samples, spacing):
        combined = factor[:, 0] * phasors[0, part]
        for other in range(1, lines.size):
            combined[other:] += factor[other:, other] * phasors[other, part]
        spectrum_lines[:, part] = amplitude[part] * combined
    elevation = np.array([np.fft.irfft(line_spectrum, n=samples) for line_spectrum in spectrum_lines])
    elevation.flags.writeable = False
    return elevation


_kept_tile_elevation = lru_cache(maxsize=_TILE_CACHE_TILES)(_tile_elevation)


def _tile(spectrum: tuple, seed: int, tile: int, lines_y_m: np.ndarray) -> np.ndarray:
    """:func:`_tile_elevation`, kept between calls up to :data:`_TILE_CACHE_ELEMENTS` (a campaign's speeds run on
    a profile's tiles)."""
    lines = tuple(lines_y_m.tolist())
    if lines_y_m.size * spectrum[0] <= _TILE_CACHE_ELEMENTS:
        return _kept_tile_elevation(spectrum, seed, tile, lines)
    return _tile_elevation(spectrum, seed, tile, lines)


def generate_surface(
    road: Road, length_m: float, lines_y_m, seed: int | None = None, start_m: float = 0.0
) -> RoadSurface:
    """The seed's Gaussian surface (eqs 16, 18–19) read along wheel lines, at the stations x = j ``sample_spacing_m``.

    The sum over tiles of the module docstring, each tile (:func:`_tile_elevation`) weighted by sin(pi u / n) at its
    station u. The same seed, road and lines give the same elevation at a station whatever the stretch asked for.

    Parameters
    ----------
    road : Road
        The scenario's road (PSD, cut-offs, spacing, seed).
    length_m : float
        Length covered [m].
    lines_y_m : array_like
        Lateral positions of the wheel lines [m].
    seed : int, optional
        Default: the road's.
    start_m : float
        Start of the stretch [m].

    Returns
    -------
    RoadSurface
        The lines' elevations at the stations covering the stretch.

    Raises
    ------
    InputError
        For a length that is not positive and finite, bad lines, or beyond the station and sample limits.
    """
    _check_length(length_m)
    spacing = road.sample_spacing_m
    stations = grid_stations(start_m, length_m, spacing)
    lines = _wheel_lines(lines_y_m, stations.size)
    tile = tile_stations(road)
    stride = tile // 2
    origin = -(stride // 2)  # tile t covers stations t stride + origin onwards
    spectrum = (tile, spacing, roughness_coefficient(road), road.cutoff_low_cycles_m, road.cutoff_high_cycles_m)
    weight = np.sin(np.pi * np.arange(tile) / tile)
    seed = road.seed if seed is None else seed
    first, last = int(stations[0]), int(stations[-1])
    elevation = np.zeros((lines.size, stations.size))
    for index in range((first - origin) // stride - 1, (last - origin) // stride + 1):
        begin = index * stride + origin
        low, high = max(first, begin + 1), min(last + 1, begin + tile)  # its weight is 0 at its first station
        if low >= high:
            continue
        values = _tile(spectrum, seed, index, lines)[:, low - begin : high - begin]
        elevation[:, low - first : high - first] += weight[low - begin : high - begin] * values
    return RoadSurface(stations * spacing, lines, elevation)


def smooth_surface(start_m: float, length_m: float, spacing_m: float, lines_y_m) -> RoadSurface:
    """A flat surface (zero elevation) on the given wheel lines.

    Parameters
    ----------
    start_m, length_m, spacing_m : float
        First station, length and station spacing [m].
    lines_y_m : array_like
        Lateral positions of the wheel lines [m].

    Returns
    -------
    RoadSurface
        Zero on every line.

    Raises
    ------
    InputError
        For bad lines or beyond the station and sample limits.
    """
    x = start_m + spacing_m * np.arange(station_count(length_m, spacing_m))
    lines = _wheel_lines(lines_y_m, x.size)
    return RoadSurface(x, lines, np.zeros((lines.size, x.size)))


def surface_from_profile(profile: RoadProfile, left_y_m: float, right_y_m: float) -> RoadSurface:
    """The two tracks of a profile (generated or measured) as a two-line surface.

    Parameters
    ----------
    profile : RoadProfile
        The tracks.
    left_y_m, right_y_m : float
        Lateral positions of the left and right tracks [m].

    Returns
    -------
    RoadSurface
        The left track as line 0, the right one as line 1.

    Raises
    ------
    InputError
        Unless both are finite and the left lies above the right.
    """
    if not (np.isfinite(left_y_m) and np.isfinite(right_y_m) and left_y_m - right_y_m > LINE_TOLERANCE_M):
        raise InputError(
            f"left_y_m must be finite and above right_y_m, got left_y_m = {left_y_m}, right_y_m = {right_y_m}"
        )
    return RoadSurface(profile.x_m, np.array([left_y_m, right_y_m], dtype=float),
                       np.array([profile.left_m, profile.right_m]))
