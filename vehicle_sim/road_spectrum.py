"""Road roughness in the frequency domain (§2.4): the PSD of eq 16 and its classes, the coherence of eq 19 between
two wheel lines, and Welch estimates of both from tracks (no synthesis here: :mod:`vehicle_sim.road`).

* PSD (eq 16), one-sided in the spatial frequency gamma (cycles/m): S(gamma) = a gamma^-2 for
  gamma_0 < gamma < gamma_J, else 0; the variance is a (1/gamma_0 - 1/gamma_J).
* Classes: the paper's good / ordinary / damaged ranges of a, or ISO 8608 classes A–H (Gd(n0) at
  n0 = 0.1 cycles/m, waviness 2, so a = Gd(n0) n0^2).
* Two lines a distance d apart on an isotropic surface (eq 18) have the coherence of eq 19,
  chi = |S_lr| / S, whose closed form for this PSD is chi = 2 pi gamma d K1(2 pi gamma d).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from vbi_common.choices import ISO_8608_ROAD_CLASSES, PAPER_ROAD_CLASSES
from vbi_common.errors import InputError
from vbi_common.scenario import Road

if TYPE_CHECKING:
    from vehicle_sim.road_profile import RoadProfile

#: Default coefficient a (m^2 cycles/m, i.e. S in m^2/(cycles/m) times gamma^2) per class of §2.4: the middle of
#: each range (good: a < 0.4e-6; ordinary 0.4e-6..0.64e-6; damaged 0.64e-6..1e-6).
PAPER_CLASS_COEFFICIENTS = dict(zip(PAPER_ROAD_CLASSES, (0.2e-6, 0.52e-6, 0.82e-6)))
ISO_REFERENCE_FREQUENCY_CYCLES_M = 0.1
#: ISO 8608 geometric-mean Gd(n0) in m^3 for classes A..H (16e-6 * 4^k).
ISO_CLASS_GD_N0 = {name: 16e-6 * 4.0**index for index, name in enumerate(ISO_8608_ROAD_CLASSES)}
#: Fewest samples per segment of a Welch estimate (:func:`estimate_spectra`).
MIN_WELCH_SEGMENT_SAMPLES = 64


def roughness_coefficient(road: Road) -> float:
    """The coefficient a of eq 16 for the scenario's road.

    Parameters
    ----------
    road : Road
        The scenario's road: its ``roughness_coefficient_m_cycle`` if given, else its class's (the paper's or ISO 8608).

    Returns
    -------
    float
        a [m^2 cycles/m].
    """
    if road.roughness_coefficient_m_cycle is not None:
        return road.roughness_coefficient_m_cycle
    if road.roughness_class in PAPER_CLASS_COEFFICIENTS:
        return PAPER_CLASS_COEFFICIENTS[road.roughness_class]
    return ISO_CLASS_GD_N0[road.roughness_class] * ISO_REFERENCE_FREQUENCY_CYCLES_M**2


def roughness_psd(frequency_cycles_m, coefficient: float, cutoff_low: float, cutoff_high: float) -> np.ndarray:
    """S(gamma) of eq 16, one-sided: a gamma^-2 between the cut-offs, else 0.

    Parameters
    ----------
    frequency_cycles_m : array_like
        Spatial frequencies gamma [cycles/m].
    coefficient : float
        a [m^2 cycles/m].
    cutoff_low, cutoff_high : float
        gamma_0 and gamma_J [cycles/m].

    Returns
    -------
    numpy.ndarray
        S [m^2 per cycle/m].
    """
    gamma = np.asarray(frequency_cycles_m, dtype=float)
    inside = (gamma > cutoff_low) & (gamma < cutoff_high)
    with np.errstate(divide="ignore"):
        return np.where(inside, coefficient / np.where(inside, gamma, 1.0) ** 2, 0.0)


def isotropic_coherence(frequency_cycles_m, track_width_m: float) -> np.ndarray:
    """chi(gamma) of eq 19 in closed form: b K1(b) with b = 2 pi gamma d (1 at gamma = 0).

    Parameters
    ----------
    frequency_cycles_m : array_like
        Spatial frequencies gamma [cycles/m].
    track_width_m : float
        Distance d between the two lines [m].

    Returns
    -------
    numpy.ndarray
        chi in [0, 1].
    """
    import scipy.special

    b = 2.0 * np.pi * np.asarray(frequency_cycles_m, dtype=float) * track_width_m
    with np.errstate(invalid="ignore", over="ignore"):
        value = b * scipy.special.k1(np.where(b > 0, b, 1.0))
    return np.where(b > 0, value, 1.0)


def isotropic_coherence_integral(frequency_cycles_m: float, track_width_m: float) -> float:
    """chi(gamma) of eq 19 by direct quadrature of the Fourier integral (QUADPACK's QAWF): the closed form's check.

    The parameters and the result are those of :func:`isotropic_coherence`, for one frequency.
    """
    b = 2.0 * np.pi * frequency_cycles_m * track_width_m
    if b == 0:
        return 1.0
    import scipy.integrate

    value, _ = scipy.integrate.quad(lambda lam: (1.0 + lam**2) ** -1.5, 0.0, np.inf, weight="cos", wvar=b)
    return float(value)


def estimate_spectra(profiles: list[RoadProfile], segment_m: float = 80.0) -> dict[str, np.ndarray]:
    """Welch estimates averaged over profiles: PSD of each track and the coherence |S_lr| / sqrt(S_ll S_rr).

    Parameters
    ----------
    profiles : list of RoadProfile
        Profiles with one station spacing.
    segment_m : float
        Length of a Welch segment [m] (rounded to a power of two of stations).

    Returns
    -------
    dict
        ``frequency_cycles_m``, ``left_psd``, ``right_psd`` [m^2 per cycle/m] and ``coherence``.

    Raises
    ------
    InputError
        If a segment holds fewer than :data:`MIN_WELCH_SEGMENT_SAMPLES` stations.
    """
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
