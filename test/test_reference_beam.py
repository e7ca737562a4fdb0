"""Self-tests of the exact continuous-beam reference (test/reference_beam.py) against closed forms, classical
tabulated values and an independent fine finite-element beam."""

import math

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.linalg
from scipy.optimize import brentq

from test.reference_beam import continuous_beam_frequencies_hz, mode_shapes, piecewise_ei, static_deflection

EI_N_M2 = 1.0e10
MASS_KG_M = 1.0e4


def frequency_parameters(frequencies_hz, span_m, ei_n_m2=EI_N_M2, mass_kg_m=MASS_KG_M):
    """beta l = l (m omega^2 / EI)^(1/4) of each frequency."""
    return span_m * (mass_kg_m * (2.0 * math.pi * np.asarray(frequencies_hz)) ** 2 / ei_n_m2) ** 0.25


def hermite_fe_frequencies_hz(span_lengths_m, ei_segments, mass_kg_m, element_m, count):
    """Independent check: cubic Hermite beam elements with the consistent mass matrix (frequencies converge as
    h^4, from above), on a uniform mesh whose nodes fall on every support and every change of EI; the lowest
    modes by shift-invert Lanczos about 0 (a dense eigensolver loses digits to the h^-4 conditioning)."""
    supports = np.concatenate([[0.0], np.cumsum(span_lengths_m)])
    elements = int(round(supports[-1] / element_m))
    x = np.linspace(0.0, supports[-1], elements + 1)
    h = x[1] - x[0]
    breakpoints = np.concatenate([supports, [end for _, end, _ in ei_segments]])
    assert np.allclose(breakpoints / h, np.rint(breakpoints / h), atol=1e-9), "mesh must hit every breakpoint"
    unit_k = np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                       [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]]) / h**3
    unit_m = np.array([[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
                       [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]]) * h / 420
    middles = 0.5 * (x[:-1] + x[1:])
    ei = np.array([next(value for start, end, value in ei_segments if start <= middle <= end) for middle in middles])
    dofs = 2 * np.arange(elements)[:, None] + np.arange(4)
    rows = np.broadcast_to(dofs[:, :, None], (elements, 4, 4)).ravel()
    columns = np.broadcast_to(dofs[:, None, :], (elements, 4, 4)).ravel()
    shape = (2 * elements + 2,) * 2
    stiffness = scipy.sparse.csc_matrix(((ei[:, None, None] * unit_k).ravel(), (rows, columns)), shape=shape)
    mass = scipy.sparse.csc_matrix((np.tile(mass_kg_m * unit_m.ravel(), elements), (rows, columns)), shape=shape)
    free = np.setdiff1d(np.arange(shape[0]), 2 * np.rint(supports / h).astype(int))
    omega_squared = scipy.sparse.linalg.eigsh(stiffness[free][:, free], k=count, M=mass[free][:, free], sigma=0.0,
                                              which="LM", return_eigenvectors=False)
    return np.sqrt(np.sort(omega_squared)) / (2.0 * math.pi)


def periodic_band_parameter(lam):
    """g(lambda) = (cos sinh - sin cosh) / (sinh - sin): -K22 / K24 of one span's exact rotational dynamic
    stiffness with w = 0 at both ends."""
    return (np.cos(lam) * np.sinh(lam) - np.sin(lam) * np.cosh(lam)) / (np.sinh(lam) - np.sin(lam))


def test_single_uniform_span_matches_closed_form():
    """f_n = (n pi / L)^2 sqrt(EI / m) / 2 pi."""
    span = 30.0
    n = np.arange(1, 11)
    expected = (n * math.pi / span) ** 2 * math.sqrt(EI_N_M2 / MASS_KG_M) / (2.0 * math.pi)
    computed = continuous_beam_frequencies_hz([span], [(0.0, span, EI_N_M2)], MASS_KG_M, 10)
    np.testing.assert_allclose(computed, expected, rtol=1e-12)


def test_two_equal_spans_match_tan_equals_tanh():
    """Two equal spans: antisymmetric modes beta l = n pi, symmetric ones the roots of tan(beta l) = tanh(beta l)
    (3.9266, 7.0686, 10.2102)."""
    span = 20.0
    tan_tanh = [brentq(lambda x: math.tan(x) - math.tanh(x), n * math.pi + 0.1, n * math.pi + 1.5, xtol=1e-15)
                for n in (1, 2, 3)]
    expected = [math.pi, tan_tanh[0], 2 * math.pi, tan_tanh[1], 3 * math.pi, tan_tanh[2]]
    np.testing.assert_allclose(tan_tanh, [3.9266, 7.0686, 10.2102], atol=5e-5)
    computed = continuous_beam_frequencies_hz([span, span], [(0.0, 2 * span, EI_N_M2)], MASS_KG_M, 6)
    np.testing.assert_allclose(frequency_parameters(computed, span), expected, rtol=1e-12)


def test_three_equal_spans_match_tabulated_values():
    """Three equal spans: beta l = pi, 3.5564, 4.2975, 2 pi, 6.7076, 7.4295 (the classical values to 4 decimals;
    the next test checks the same numbers to 1e-10 through the periodic-support formula)."""
    span = 26.4
    computed = continuous_beam_frequencies_hz([span] * 3, [(0.0, 3 * span, EI_N_M2)], MASS_KG_M, 6)
    np.testing.assert_allclose(frequency_parameters(computed, span),
                               [math.pi, 3.5564, 4.2975, 2 * math.pi, 6.7076, 7.4295], atol=5e-5)


@pytest.mark.parametrize("spans", [3, 12])
def test_equal_spans_match_periodic_support_formula(spans):
    """N equal spans (Miles 1956; Mead 1970): with the rotations theta_n = cos(n eps) at the supports, node
    equilibrium K24 theta_(n-1) + 2 K22 theta_n + K24 theta_(n+1) = 0 and the two end conditions hold iff
    cos(eps) = g(beta l) and eps = k pi / N. The first band has beta l = pi and the roots of g = cos(k pi / N),
    k = 1..N-1, in (pi, 4.7300); the second 2 pi and the roots in (2 pi, 7.8532): 2N frequencies, clustered
    near the band edges (near-coincident roots)."""
    span = 15.0
    roots = [math.pi, 2 * math.pi]
    for low, high in ((math.pi, 4.730040745), (2 * math.pi, 7.853204624)):
        roots += [brentq(lambda x, k=k: periodic_band_parameter(x) - math.cos(k * math.pi / spans), low + 1e-12,
                         high - 1e-9, xtol=1e-15) for k in range(1, spans)]
    computed = continuous_beam_frequencies_hz([span] * spans, [(0.0, spans * span, EI_N_M2)], MASS_KG_M,
                                              2 * spans)
    np.testing.assert_allclose(frequency_parameters(computed, span), sorted(roots), rtol=1e-10)


def test_scaling_ei_by_c_scales_frequencies_by_sqrt_c():
    """omega ~ sqrt(EI): multiplying every EI (uniform, and with reduced pieces) by c scales every frequency by
    sqrt(c)."""
    spans = [20.0, 26.0, 20.0]
    factor = 2.7
    for segments in (piecewise_ei(66.0, EI_N_M2), piecewise_ei(66.0, EI_N_M2, [(8.0, 12.0, 0.5), (18.0, 24.0, 0.7)])):
        base = continuous_beam_frequencies_hz(spans, segments, MASS_KG_M, 13)
        scaled = continuous_beam_frequencies_hz(spans, [(a, b, factor * ei) for a, b, ei in segments], MASS_KG_M,
                                                13)
        np.testing.assert_allclose(scaled, math.sqrt(factor) * base, rtol=1e-12)


def test_single_span_with_reduced_segment_matches_fine_fe():
    """One span, EI halved on [10, 14] m: the first 5 frequencies equal the fine Hermite FE (h = 0.2 m) ones."""
    span = 30.0
    segments = piecewise_ei(span, EI_N_M2, [(10.0, 14.0, 0.5)])
    exact = continuous_beam_frequencies_hz([span], segments, MASS_KG_M, 5)
    fe = hermite_fe_frequencies_hz([span], segments, MASS_KG_M, 0.2, 5)
    np.testing.assert_allclose(exact, fe, rtol=1e-6)


def test_three_spans_with_reduced_segments_across_support_match_fine_fe():
    """Three spans, EI x 0.5 on [10, 14] m and x 0.7 on [24, 29] m (across the support at 26.4 m): the first 13
    frequencies equal the fine Hermite FE (h = 0.2 m) ones."""
    spans = [26.4, 26.4, 26.4]
    segments = piecewise_ei(79.2, EI_N_M2, [(10.0, 14.0, 0.5), (24.0, 29.0, 0.7)])
    exact = continuous_beam_frequencies_hz(spans, segments, MASS_KG_M, 13)
    fe = hermite_fe_frequencies_hz(spans, segments, MASS_KG_M, 0.2, 13)
    np.testing.assert_allclose(exact, fe, rtol=1e-6)


def test_static_point_load_on_simply_supported_span():
    """P at midspan: w(L/2) = P L^3 / 48 EI; P at a (b = L - a): w(x) = P b x (L^2 - b^2 - x^2) / 6 EI L, x <= a."""
    span, load = 30.0, 1.0e5
    segments = [(0.0, span, EI_N_M2)]
    midspan = static_deflection([span], segments, [span / 2], [load], [span / 2])
    np.testing.assert_allclose(midspan, load * span**3 / (48.0 * EI_N_M2), rtol=1e-12)
    a = 21.0
    b = span - a
    x = np.linspace(0.0, a, 15)
    expected = load * b * x * (span**2 - b**2 - x**2) / (6.0 * EI_N_M2 * span)
    np.testing.assert_allclose(static_deflection([span], segments, [a], [load], x), expected, rtol=1e-12,
                               atol=1e-15)


def test_static_two_equal_spans_load_at_middle_of_one_span():
    """Two equal spans l, P at the middle of the first: M_B = -3 P l / 32, so w = P l^3 / 48 EI - M_B l^2 / 16 EI
    = 23 P l^3 / 1536 EI under the load, zero over the supports."""
    span, load = 20.0, 2.0e5
    w = static_deflection([span, span], [(0.0, 2 * span, EI_N_M2)], [span / 2], [load], [span / 2, span, 2 * span])
    np.testing.assert_allclose(w, [23.0 * load * span**3 / (1536.0 * EI_N_M2), 0.0, 0.0], rtol=1e-12, atol=1e-15)


def test_mode_shapes_of_single_span_are_mass_normalised_sines():
    """One uniform span: w_n(x) = sqrt(2 / m L) sin(n pi x / L)."""
    span = 30.0
    x = np.linspace(0.0, span, 41)
    expected = math.sqrt(2.0 / (MASS_KG_M * span)) * np.sin(np.arange(1, 5)[:, None] * math.pi * x / span)
    np.testing.assert_allclose(mode_shapes([span], [(0.0, span, EI_N_M2)], MASS_KG_M, 4, x), expected,
                               atol=1e-10 * expected.max())


def test_mode_shapes_with_reduced_segments_are_mass_orthonormal():
    """Three spans with reduced EI: the 13 shapes vanish at the supports and integral m w_i w_j = delta_ij
    (Gauss–Legendre, 40 points per metre-long piece between breakpoints)."""
    spans = [26.4, 26.4, 26.4]
    segments = piecewise_ei(79.2, EI_N_M2, [(10.0, 14.0, 0.5), (24.0, 29.0, 0.7)])
    edges = np.unique(np.r_[np.linspace(0.0, 79.2, 80), 10.0, 14.0, 24.0, 29.0])
    points, weights = np.polynomial.legendre.leggauss(40)
    x = np.concatenate([0.5 * (a + b) + 0.5 * (b - a) * points for a, b in zip(edges[:-1], edges[1:])])
    w = np.concatenate([0.5 * (b - a) * weights for a, b in zip(edges[:-1], edges[1:])])
    shapes = mode_shapes(spans, segments, MASS_KG_M, 13, np.r_[x, 0.0, 26.4, 52.8, 79.2])
    np.testing.assert_allclose(MASS_KG_M * (shapes[:, :-4] * w) @ shapes[:, :-4].T, np.eye(13), atol=1e-10)
    np.testing.assert_allclose(shapes[:, -4:], 0.0, atol=1e-12 * np.abs(shapes).max())
