"""The ambient (stochastic) load on the deck as modal forces (eq 6 for a distributed pressure).

A pressure p(x, y, t), white in time inside a band and uncorrelated in space beyond a correlation area A_c
(cross-spectral density S_p A_c delta(r - r'), one-sided S_p [Pa^2/Hz]), gives the modal forces
F_k = int p Phi_k dA. Their cross-spectral densities are
S_jk = int int S_p A_c delta(r - r') Phi_j(r) Phi_k(r') dA dA' = S_p A_c int Phi_j Phi_k dA = (S_p A_c / m) delta_jk
by the mass normalisation int m Phi_j Phi_k dA = delta_jk (eq 3) with a uniform m: the F_k are mutually independent,
each with the one-sided PSD S_F = S_p A_c / m [N^2 kg^-1 Hz^-1] inside the band. That holds for every bridge state
(damage changes the shapes, not the mass), so the k-th mode's series is the same in every state: it depends only on
(seed, k, step index n), never on the state or the mode count.

The series is defined block by block, so that any range of steps gives the same values bit for bit as the same steps
inside any other range (records computed on different workers join seamlessly). The time axis is cut into blocks of
:data:`BLOCK_DURATION_S` (``round(BLOCK_DURATION_S / dt)`` steps). Block b of mode k is Gaussian white noise of
variance S_F / (2 dt) (one-sided PSD 2 sigma^2 dt = S_F), drawn by
``numpy.random.default_rng([seed, NOISE_STREAM_KEY, k, 2 b + 1 if b >= 0 else -2 b])`` (the last word never 0, so no
key here equals a shorter key elsewhere, which SeedSequence pads with zeros). F_k over block b is that noise through a
Butterworth band-pass of order :data:`FILTER_ORDER` (``scipy.signal.butter``, second-order sections) run from rest
over a warm-up, the last W noise samples before the block (blocks b - 1, b - 2, ...; negative blocks exist for
that), keeping the block's part. The transient of starting from rest decays as |z|^n, z the slowest pole, so
W = ceil(ln(TRANSIENT_TOLERANCE) / ln|z|max) steps bring it below :data:`TRANSIENT_TOLERANCE` of its start: 23.3 s
for the band [0.5, 50] Hz, after which the impulse response's remaining energy is 1.5e-13 of the whole, in rms.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.signal

from vbi_common.errors import InputError

BLOCK_DURATION_S = 60.0
"""The duration of one block of the noise (the last block of a range is generated whole)."""

BLOCKS_KEPT = 4
"""Filtered blocks an ambient load keeps (a record's stretches ask for them in time order)."""

FILTER_ORDER = 4
"""Order of the Butterworth band-pass's low-pass prototype (8 poles: a roll-off of 24 dB per octave at each edge)."""

TRANSIENT_TOLERANCE = 1e-12
"""Bound on |z|max^W, the decay of the filter's start from rest over the warm-up of W steps."""

NOISE_STREAM_KEY = 0x414D42
"""The second word of every ambient noise key (ASCII "AMB"), apart from the other seeded streams."""


def _block_key(block: int) -> int:
    """Block index b as a non-negative, non-zero key word: 2 b + 1 for b >= 0, -2 b for b < 0."""
    return 2 * block + 1 if block >= 0 else -2 * block


@dataclass(frozen=True)
class AmbientLoad:
    """Band-limited white modal forces of an ambient pressure, independent per mode, seeded per (mode, block).

    Parameters
    ----------
    pressure_psd_pa2_per_hz : float
        One-sided PSD S_p of the pressure inside the band [Pa^2/Hz], > 0.
    band_hz : tuple of float
        The band [low, high], 0 < low < high < 1 / (2 time_step_s).
    correlation_area_m2 : float
        The pressure's correlation area A_c [m^2], > 0.
    mass_per_area_kg_m2 : float
        The deck's uniform mass per area m, the mass normalisation's [kg/m^2], > 0.
    time_step_s : float
        The solver's time step dt [s]: step n is t = n dt on the timeline.
    seed : int
        The timeline's seed, 0 <= seed < 2^32.

    Raises
    ------
    InputError
        A ValueError naming the field (``ambient.band_hz``, ...) and its allowed range.
    """

    pressure_psd_pa2_per_hz: float
    band_hz: tuple[float, float]
    correlation_area_m2: float
    mass_per_area_kg_m2: float
    time_step_s: float
    seed: int

    def __post_init__(self):
        for name, value in (("ambient.pressure_psd_pa2_per_hz", self.pressure_psd_pa2_per_hz),
                            ("ambient.correlation_area_m2", self.correlation_area_m2),
                            ("bridge.mass_per_area_kg_m2", self.mass_per_area_kg_m2),
                            ("solver.time_step_s", self.time_step_s)):
            if not np.isfinite(value) or value <= 0.0:
                raise InputError(f"{name} must be a finite number > 0, got {value!r}")
        if not 0 <= self.seed < 2**32:
            raise InputError(f"seed must be in [0, 2^32), got {self.seed!r}")
        nyquist_hz = 0.5 / self.time_step_s
        low, high = (float(edge) for edge in self.band_hz)
        if not 0.0 < low < high < nyquist_hz:
            raise InputError(f"ambient.band_hz must be [low, high] with 0 < low < high < 1 / (2 solver.time_step_s) "
                             f"= {nyquist_hz:g} Hz, got {list(self.band_hz)!r}")

    @property
    def modal_force_psd_n2_per_kg_hz(self) -> float:
        """S_F = S_p A_c / m, the one-sided PSD of every F_k inside the band [N^2 kg^-1 Hz^-1]."""
        return self.pressure_psd_pa2_per_hz * self.correlation_area_m2 / self.mass_per_area_kg_m2

    @cached_property
    def filter_sos(self) -> np.ndarray:
        """The band-pass as second-order sections (``scipy.signal.sosfilt``)."""
        return scipy.signal.butter(FILTER_ORDER, [float(edge) for edge in self.band_hz], btype="bandpass",
                                   fs=1.0 / self.time_step_s, output="sos")

    @cached_property
    def block_steps(self) -> int:
        """Steps per block: round(BLOCK_DURATION_S / dt), at least 1."""
        return max(1, round(BLOCK_DURATION_S / self.time_step_s))

    @cached_property
    def warmup_steps(self) -> int:
        """W = ceil(ln(TRANSIENT_TOLERANCE) / ln|z|max), z the filter's poles."""
        _, poles, _ = scipy.signal.sos2zpk(self.filter_sos)
        return int(np.ceil(np.log(TRANSIENT_TOLERANCE) / np.log(np.abs(poles).max())))

    @cached_property
    def scaled_sos(self) -> np.ndarray:
        """:attr:`filter_sos` with the noise's standard deviation sqrt(S_F / (2 dt)) folded into its first section's
        numerator (the filter is linear: the same series, one pass over the noise fewer)."""
        sos = self.filter_sos.copy()
        sos[0, :3] *= np.sqrt(self.modal_force_psd_n2_per_kg_hz / (2.0 * self.time_step_s))
        return sos

    @functools.lru_cache(maxsize=BLOCKS_KEPT)  # noqa: B019 (a block is the next block's warm-up: drawn once)
    def _noise_block(self, mode_count: int, block: int) -> np.ndarray:
        """The standard normals of block b for modes 0..mode_count-1, (modes, block_steps), drawn in single
        precision (twice as fast; seven digits of a random number are as random as sixteen), read-only."""
        noise = np.empty((mode_count, self.block_steps), dtype=np.float32)
        for mode in range(mode_count):
            generator = np.random.default_rng([self.seed, NOISE_STREAM_KEY, mode, _block_key(block)])
            generator.standard_normal(out=noise[mode], dtype=np.float32)
        noise.flags.writeable = False
        return noise

    def modal_forces(self, mode_count: int, first_step: int, step_count: int) -> np.ndarray:
        """F_k at the solver steps n = first_step .. first_step + step_count - 1, the same values whatever the range.

        Parameters
        ----------
        mode_count : int
            Modes 0..mode_count-1 (mode k's series does not depend on mode_count).
        first_step : int
            The first global step, >= 0.
        step_count : int
            Steps, >= 0.

        Returns
        -------
        numpy.ndarray
            (mode_count, step_count) [N kg^-1/2].

        Raises
        ------
        ValueError
            If a count or first_step is negative.
        """
        if mode_count < 0 or first_step < 0 or step_count < 0:
            raise ValueError(f"mode_count, first_step and step_count must be >= 0, got {mode_count}, {first_step}, "
                             f"{step_count}")
        forces = np.empty((mode_count, step_count))
        if mode_count == 0 or step_count == 0:
            return forces
        size, stop_step = self.block_steps, first_step + step_count
        for block in range(first_step // size, (stop_step - 1) // size + 1):
            start = block * size
            low, high = max(first_step, start), min(stop_step, start + size)
            forces[:, low - first_step : high - first_step] = self.block_forces(mode_count, block)[:, low - start :
                                                                                                   high - start]
        return forces

    @functools.lru_cache(maxsize=BLOCKS_KEPT)  # noqa: B019 (a few blocks of one load: a record asks in time order)
    def block_forces(self, mode_count: int, block: int) -> np.ndarray:
        """F_k over block b's steps: its noise and the W steps before it filtered from rest, the warm-up dropped.

        Parameters
        ----------
        mode_count : int
            Modes 0..mode_count-1.
        block : int
            The block (steps b B .. (b + 1) B - 1).

        Returns
        -------
        numpy.ndarray
            (mode_count, B), read-only (kept for the next range asked).
        """
        size, warmup = self.block_steps, self.warmup_steps
        before = -(-warmup // size)
        pieces = [self._noise_block(mode_count, index) for index in range(block - before, block + 1)]
        pieces[0] = pieces[0][:, before * size - warmup :]
        filtered = scipy.signal.sosfilt(self.scaled_sos, np.concatenate(pieces, axis=1), axis=-1)[:, warmup:]
        filtered.flags.writeable = False
        return filtered
