"""Self-tests of the finite-element reference plate (test/reference_plate_fe.py) against exact solutions.

Exact references written here: the Levy solution of a plate simply supported on x = 0, a and free on
y = 0, b (sin(m pi x / a) Y(y), the 2x2 free-edge determinant solved per m; it reproduces Leissa's table to
all printed digits), Navier's double series for the all-round simply supported plate (point load and
frequencies pi^2 (m^2 + n^2)). Measured accuracies (Argyris element), which set the tolerances below:

* square SS-F-SS-F plate, nu = 0.3, first six lambda against Levy: uniform 4x4 1.4e-4, 8x8 7e-7; cosine
  grading 8x8 5.4e-6, 16x16 1.9e-8;
* paper deck, 24x4 grid (cosine grading, the default): the three Levy-type modes (1, 4, 6: a span's
  sin(pi x / l) pattern) within 2e-7 of Levy; the others within 8e-5 of 192x32 (6.9e-5 from 48x8); the
  converged values are 0.10-0.57 % below Table 1's 17x9 Ritz values (upper bounds);
* SSSS square plate, central point load: at the load point 7.5e-4 (8x8 uniform), 1.7e-3 (8x8 cosine),
  4.6e-4 (16x16 cosine), the error there being O(h^2); away from the load 1.5e-4 (8x8 cosine) and below 1e-6
  (16x16).
The whole file runs in ~5 s.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import brentq

from test.reference_plate_fe import (
    ReferencePlate,
    plate_frequencies_hz,
    plate_modes,
    plate_static_deflection,
)

# The paper's deck (§3.1, msg_config/paper_three_span.yaml)
SPANS = [26.4, 26.4, 26.4]
WIDTH, THICKNESS, YOUNG, NU, MASS = 10.7, 0.95, 14.54e10, 0.3, 2375.0
DECK = (SPANS, WIDTH, THICKNESS, YOUNG, NU, MASS)
D_DECK = YOUNG * THICKNESS**3 / (12.0 * (1.0 - NU**2))

# Table 1, plate model, 9x5 and 17x9 terms of eq 12 (Rayleigh–Ritz: upper bounds)
TABLE_1_9X5 = np.array([4.79, 6.19, 9.11, 16.65, 17.55, 19.37, 19.57, 22.16])
TABLE_1_17X9 = np.array([4.77, 6.17, 9.09, 16.65, 17.53, 19.31, 19.51, 22.10])

# Leissa, Vibration of Plates (NASA SP-160, 1969), SS-F-SS-F square plate, nu = 0.3:
# lambda = omega a^2 sqrt(rho h / D)
LEISSA_SSFSSF_SQUARE = np.array([9.631, 16.135, 36.726, 38.945, 46.738, 70.740])

# a steel-like square test plate (1 m, 10 mm)
E_SQ, NU_SQ, H_SQ, RHO_SQ = 2.0e11, 0.3, 0.01, 78.5
D_SQ = E_SQ * H_SQ**3 / (12.0 * (1.0 - NU_SQ**2))


# --- exact Levy solution, SS on x = 0, a; free on y = 0, b -----------------------------------------------

def _levy_terms(lam, m, a, b, nu, symmetric):
    """Entries of the free-edge conditions (M_y = 0, V_y = 0 at y - b/2 = c) for
    Y(eta) = cosh(s1 eta) / cosh(s1 c) + B cq(eta) (symmetric) or sinh(s1 eta) / cosh(s1 c) + B sq(eta)
    (antisymmetric), eta = y - b/2, with q = k^2 - alpha^2, cq = cos(sqrt(q) eta), sq = sin(sqrt(q) eta) /
    sqrt(q) (entire in q, so no spurious root at k = alpha), k^2 = omega sqrt(rho / D) = lambda / a^2."""
    lam = np.asarray(lam, dtype=float)
    alpha = m * np.pi / a
    k2 = lam / a**2
    q = k2 - alpha**2
    s1 = np.sqrt(alpha**2 + k2)
    c = 0.5 * b
    r = np.sqrt(q + 0j)
    cq = np.cos(r * c).real
    sq = np.where(np.abs(q) > 1e-300, (np.sin(r * c) / np.where(r == 0, 1, r)).real, c)
    t = np.tanh(s1 * c)
    if symmetric:
        return ((s1**2 - nu * alpha**2), (-q - nu * alpha**2) * cq,
                s1 * (s1**2 - (2 - nu) * alpha**2) * t, q * (q + (2 - nu) * alpha**2) * sq)
    return ((s1**2 - nu * alpha**2) * t, (-q - nu * alpha**2) * sq,
            s1 * (s1**2 - (2 - nu) * alpha**2), -(q + (2 - nu) * alpha**2) * cq)


def _levy_det(lam, m, a, b, nu, symmetric):
    a11, a12, a21, a22 = _levy_terms(lam, m, a, b, nu, symmetric)
    return a11 * a22 - a12 * a21


def levy_roots(a, b, nu, lam_max, m_max=6, points=20001):
    """Every lambda = omega a^2 sqrt(rho / D) below lam_max, ascending, as (lambda, m, symmetric)."""
    grid = np.linspace(1e-6 * lam_max, lam_max, points)
    roots = []
    for m in range(1, m_max + 1):
        for symmetric in (True, False):
            values = _levy_det(grid, m, a, b, nu, symmetric)
            for i in np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)[0]:
                root = brentq(_levy_det, grid[i], grid[i + 1], args=(m, a, b, nu, symmetric), xtol=1e-14,
                              rtol=1e-14)
                roots.append((root, m, symmetric))
    return sorted(roots)


def levy_shape(lam, m, symmetric, a, b, nu, length, mass_per_area):
    """Mass-normalised w(x, y) = sin(m pi x / a) Y(y) on a deck of total length ``length`` (a multiple of a)."""
    a11, a12, _, _ = _levy_terms(lam, m, a, b, nu, symmetric)
    coefficient = -float(a11) / float(a12)
    alpha, k2, c = m * np.pi / a, lam / a**2, 0.5 * b
    s1, r = np.sqrt(alpha**2 + k2), np.sqrt(k2 - alpha**2 + 0j)

    def transverse(y):
        eta = np.asarray(y, dtype=float) - c
        if symmetric:
            return np.cosh(s1 * eta) / np.cosh(s1 * c) + coefficient * np.cos(r * eta).real
        return np.sinh(s1 * eta) / np.cosh(s1 * c) + coefficient * (np.sin(r * eta) / r).real

    y = np.linspace(0.0, b, 4001)
    norm = mass_per_area * 0.5 * length * np.trapezoid(transverse(y) ** 2, y)
    return lambda x, yy: np.sin(alpha * np.asarray(x)) * transverse(yy) / np.sqrt(norm)


def navier_point_load(x, y, x0, y0, a, b, force, rigidity, terms=1500):
    """Navier's series for an all-round simply supported plate, point load ``force`` (down) at (x0, y0):
    the downward deflection at (x, y)."""
    m = np.arange(1, terms + 1)[:, None]
    n = np.arange(1, terms + 1)[None, :]
    series = (np.sin(m * np.pi * x0 / a) * np.sin(n * np.pi * y0 / b) * np.sin(m * np.pi * x / a)
              * np.sin(n * np.pi * y / b) / ((m / a) ** 2 + (n / b) ** 2) ** 2)
    return 4.0 * force / (a * b * rigidity * np.pi**4) * series.sum()


# --- the exact references themselves -------------------------------------------------------------------

def test_levy_solution_reproduces_leissa_table():
    roots = levy_roots(1.0, 1.0, 0.3, 75.0)
    lambdas = np.array([r[0] for r in roots[:6]])
    np.testing.assert_allclose(lambdas, LEISSA_SSFSSF_SQUARE, atol=6e-4)


def test_navier_series_gives_the_classic_central_coefficient():
    # Timoshenko & Woinowsky-Krieger: w_max = 0.01160 P a^2 / D for a central load on a square plate
    w = navier_point_load(0.5, 0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0)
    assert w == pytest.approx(0.011601, abs=2e-6)


# --- the FE model ---------------------------------------------------------------------------------------

def test_simply_supported_free_square_plate_against_levy():
    """Uniform 8x8 grid (128 triangles): the first six frequencies within 1e-6 (measured 7e-7); 4x4 within
    2e-4; cosine grading (the default) 8x8 within 1e-5, 16x16 within 1e-7."""
    exact = np.array([r[0] for r in levy_roots(1.0, 1.0, NU_SQ, 75.0)[:6]])
    for grid, grading, tolerance in ((4, "uniform", 2e-4), (8, "uniform", 1e-6), (8, "cosine", 1e-5),
                                     (16, "cosine", 1e-7)):
        f = plate_frequencies_hz([1.0], 1.0, H_SQ, E_SQ, NU_SQ, RHO_SQ, count=6, elements_x=grid, elements_y=grid,
                                 grading=grading)
        lam = 2.0 * np.pi * f * np.sqrt(RHO_SQ / D_SQ)
        np.testing.assert_allclose(lam, exact, rtol=tolerance)
        assert np.all(lam >= exact * (1 - 1e-9)), "a conforming element converges from above"


def test_morley_element_converges_to_the_same_plate():
    """The non-conforming Morley element (O(h^2), from below here): 32x32 within 1.5 % of Levy."""
    exact = np.array([r[0] for r in levy_roots(1.0, 1.0, NU_SQ, 75.0)[:6]])
    f = plate_frequencies_hz([1.0], 1.0, H_SQ, E_SQ, NU_SQ, RHO_SQ, count=6, elements_x=32, elements_y=32,
                             element="morley")
    lam = 2.0 * np.pi * f * np.sqrt(RHO_SQ / D_SQ)
    np.testing.assert_allclose(lam, exact, rtol=1.5e-2)


def test_all_round_simply_supported_square_plate_frequencies():
    """lambda = pi^2 (m^2 + n^2): 2, 5, 5, 8, 10, 10 times pi^2; 8x8 cosine grid within 3e-5 (measured 1.1e-5)."""
    f = plate_frequencies_hz([1.0], 1.0, H_SQ, E_SQ, NU_SQ, RHO_SQ, count=6, elements_x=8, elements_y=8,
                             simply_supported_y_edges=True)
    lam = 2.0 * np.pi * f * np.sqrt(RHO_SQ / D_SQ)
    np.testing.assert_allclose(lam, np.pi**2 * np.array([2, 5, 5, 8, 10, 10]), rtol=3e-5)


def test_frequencies_scale_with_the_square_root_of_youngs_modulus():
    base = plate_frequencies_hz(*DECK, count=8, elements_x=24, elements_y=4)
    for c in (0.25, 2.5):
        scaled = plate_frequencies_hz(SPANS, WIDTH, THICKNESS, c * YOUNG, NU, MASS, count=8,
                                      elements_x=24, elements_y=4)
        np.testing.assert_allclose(scaled, np.sqrt(c) * base, rtol=1e-9)
    # the same through regions: two rectangles covering the deck, each with factor c (one grid line added)
    c = 0.5
    regions = [{"x_m": [0.0, 30.0], "y_m": [0.0, WIDTH], "stiffness_factor": c},
               ((30.0, 79.2), (0.0, WIDTH), c)]
    through_regions = plate_frequencies_hz(*DECK, regions=regions, count=8, elements_x=24, elements_y=4)
    reference = plate_frequencies_hz(SPANS, WIDTH, THICKNESS, c * YOUNG, NU, MASS,
                                     regions=[((30.0, 79.2), (0.0, WIDTH), 1.0)], count=8,
                                     elements_x=24, elements_y=4)
    np.testing.assert_allclose(through_regions, reference, rtol=1e-9)


def test_paper_deck_against_levy_and_table_1():
    """24x4 grid (192 triangles, ~0.15 s). Converged (192x32 = 96x16 to 1e-6): 4.74901, 6.13698, 9.03892,
    16.63159, 17.50403, 19.21132, 19.46233, 21.98365 Hz. Table 1's Ritz values are upper bounds, 0.11–0.57 %
    above at 17x9 and 0.11–0.86 % above at 9x5 (the Morley element, Richardson-extrapolated from uniform
    96x16 and 192x32, agrees: 4.7490, 6.1366, 9.0378 Hz for the first three)."""
    started = time.perf_counter()
    coarse = plate_frequencies_hz(*DECK, count=8, elements_x=24, elements_y=4)
    elapsed = time.perf_counter() - started
    # modes 1, 4, 6 are exact Levy modes of one span (sin(m pi x / l) vanishes on every support line)
    levy = levy_roots(SPANS[0], WIDTH, NU, 1000.0, m_max=3)
    levy_hz = np.array([r[0] for r in levy[:3]]) / (2 * np.pi * SPANS[0] ** 2) * np.sqrt(D_DECK / MASS)
    np.testing.assert_allclose(levy_hz, [4.749005, 16.631587, 19.211324], rtol=1e-6)
    np.testing.assert_allclose(coarse[[0, 3, 5]], levy_hz, rtol=1e-6)
    # Table 1 (Rayleigh–Ritz, upper bounds): the FE is below both columns and within 0.6 % / 0.9 % of them
    assert np.all(coarse < TABLE_1_17X9 + 0.005)
    assert np.all(TABLE_1_17X9 <= TABLE_1_9X5)
    np.testing.assert_allclose(coarse, TABLE_1_17X9, rtol=6e-3)
    np.testing.assert_allclose(coarse, TABLE_1_9X5, rtol=9e-3)
    # mesh convergence: 48x8 moves no frequency by more than 1.5e-4 (relative; measured 6.9e-5), and lands
    # within 2e-5 of the converged values
    fine = plate_frequencies_hz(*DECK, count=8, elements_x=48, elements_y=8)
    np.testing.assert_allclose(coarse, fine, rtol=1.5e-4)
    converged = [4.74901, 6.13698, 9.03892, 16.63159, 17.50403, 19.21132, 19.46233, 21.98365]
    np.testing.assert_allclose(fine, converged, rtol=2e-5)
    assert np.all(fine <= coarse * (1 + 1e-9)), "refinement lowers the frequencies of a conforming model"
    assert elapsed < 5.0


def test_paper_deck_mode_shapes_mass_normalised_and_levy_mode_1():
    points = np.array([[x, y] for x in (13.2, 39.6, 66.0) for y in (0.0, WIDTH / 2, WIDTH)]
                      + [[5.0, 2.0], [50.0, 8.0]])
    modes = plate_modes(*DECK, count=6, elements_x=24, elements_y=4, points=points)
    plate = modes.plate
    gram = modes.vectors.T @ (plate.M @ modes.vectors)
    np.testing.assert_allclose(gram, np.eye(6), atol=1e-9)
    levy = levy_roots(SPANS[0], WIDTH, NU, 1000.0, m_max=3)
    for mode, (lam, m, symmetric) in ((0, levy[0]), (3, levy[1])):
        exact = levy_shape(lam, m, symmetric, SPANS[0], WIDTH, NU, sum(SPANS), MASS)(points[:, 0], points[:, 1])
        computed = modes.values[:, mode]
        computed = computed * np.sign(computed @ exact)
        scale = np.max(np.abs(exact))
        np.testing.assert_allclose(computed, exact, atol=2e-4 * scale)
    np.testing.assert_allclose(modes(points[:, 0], points[:, 1]), modes.values, rtol=0, atol=1e-15)
    # w = 0 on the support lines, for every y
    on_supports = np.array([[x, y] for x in (0.0, 26.4, 52.8, 79.2) for y in np.linspace(0, WIDTH, 7)])
    # (points on the deck's outline are nudged 1e-9 L inside, hence ~1e-8 there; exactly 0 on interior lines)
    assert np.max(np.abs(modes.at(on_supports))) < 1e-7 * np.max(np.abs(modes.values))


def test_static_central_point_load_against_navier():
    """All-round simply supported square plate, central point load, against Navier's series: at the load
    within 1e-3 (uniform 8x8, measured 7.5e-4), 3e-3 (cosine 8x8, 1.7e-3), 1e-3 (cosine 16x16, 4.6e-4);
    elsewhere within 3e-5 / 3e-4 / 1e-5 (measured 1.4e-5, 1.5e-4, 9e-7)."""
    force = 1000.0
    points = np.array([[0.5, 0.5], [0.25, 0.5], [0.3, 0.7], [0.9, 0.1]])
    exact = np.array([navier_point_load(x, y, 0.5, 0.5, 1.0, 1.0, force, D_SQ) for x, y in points])
    for grid, grading, at_load, elsewhere in ((8, "uniform", 1e-3, 3e-5), (8, "cosine", 3e-3, 3e-4),
                                              (16, "cosine", 1e-3, 1e-5)):
        w = plate_static_deflection([1.0], 1.0, H_SQ, E_SQ, NU_SQ, RHO_SQ, loads=[(0.5, 0.5, force)],
                                    points=points, elements_x=grid, elements_y=grid, simply_supported_y_edges=True,
                                    grading=grading)
        assert np.all(w < 0), "a downward load deflects the plate downward (z up)"
        np.testing.assert_allclose(-w[0], exact[0], rtol=at_load)
        np.testing.assert_allclose(-w[1:], exact[1:], rtol=elsewhere)
    # an off-centre load, evaluated at the load point (the default points), and two loads superpose
    load, other = (0.3, 0.7, force), (0.8, 0.4, 2.0 * force)
    plate = ReferencePlate([1.0], 1.0, H_SQ, E_SQ, NU_SQ, RHO_SQ, elements_x=16, elements_y=16,
                           simply_supported_y_edges=True)
    w_off = plate_static_deflection([1.0], 1.0, H_SQ, E_SQ, NU_SQ, RHO_SQ, loads=[load], elements_x=16,
                                    elements_y=16, simply_supported_y_edges=True)
    np.testing.assert_allclose(-w_off, navier_point_load(0.3, 0.7, 0.3, 0.7, 1.0, 1.0, force, D_SQ), rtol=2e-3)
    at = [(0.3, 0.7), (0.6, 0.6)]
    np.testing.assert_allclose(plate.static_deflection([load, other], at),
                               plate.static_deflection([load], at) + plate.static_deflection([other], at),
                               rtol=1e-10)


def test_paper_deck_static_deflection_reciprocity_symmetry_and_convergence():
    """Betti–Maxwell reciprocity and the deck's symmetry under a half turn about its centre (which maps the
    mesh onto itself); 24x4 vs 48x8 within 0.1 % at mid-span points under mid-span loads (measured: 1.5e-4
    at a load point, 1e-4 elsewhere)."""
    plate = ReferencePlate(*DECK, elements_x=24, elements_y=4)
    p1, p2 = (39.6, 1.0), (13.2, 8.0)
    w_at_2_from_1 = plate.static_deflection([(*p1, 1.0e5)], [p2])[0]
    w_at_1_from_2 = plate.static_deflection([(*p2, 1.0e5)], [p1])[0]
    assert w_at_2_from_1 == pytest.approx(w_at_1_from_2, rel=1e-9)
    left = plate.static_deflection([(13.2, 3.0, 1.0e5)], [(20.0, 1.0)])[0]
    right = plate.static_deflection([(79.2 - 13.2, WIDTH - 3.0, 1.0e5)], [(79.2 - 20.0, WIDTH - 1.0)])[0]
    assert left == pytest.approx(right, rel=1e-9)
    loads = [(39.6, 1.0, 1.0e5), (39.6, 3.05, 1.0e5)]
    points = [(39.6, 0.0), (39.6, WIDTH / 2), (39.6, WIDTH), (13.2, WIDTH / 2)]
    coarse = plate.static_deflection(loads, points)
    fine = plate_static_deflection(*DECK, loads=loads, points=points, elements_x=48, elements_y=8)
    np.testing.assert_allclose(coarse[:3], fine[:3], rtol=1e-3)
    np.testing.assert_allclose(coarse[3], fine[3], rtol=1e-2)  # uplift in the side span, small
    assert np.all(coarse[:3] < 0) and coarse[3] > 0


def test_regions_are_meshed_along_their_edges_and_multiply():
    regions = [((30.0, 34.0), (2.0, 5.5), 0.5), ((32.0, 40.0), (0.0, 4.0), 0.8)]
    plate = ReferencePlate(*DECK, regions=regions, elements_x=24, elements_y=4)
    for value in (30.0, 32.0, 34.0, 40.0, 26.4, 52.8):
        assert np.min(np.abs(plate.grid_x - value)) < 1e-9
    for value in (2.0, 4.0, 5.5):
        assert np.min(np.abs(plate.grid_y - value)) < 1e-9
    centroid = plate.mesh.p[:, plate.mesh.t].mean(axis=1)
    overlap = (centroid[0] > 32) & (centroid[0] < 34) & (centroid[1] > 2) & (centroid[1] < 4)
    assert overlap.any()
    np.testing.assert_allclose(plate.rigidity[overlap], D_DECK * 0.5 * 0.8)
    # damaged area = sum of element areas with reduced rigidity (no element straddles an edge)
    x, y = plate.mesh.p[:, plate.mesh.t]
    area = 0.5 * np.abs((x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0]))
    damaged_area = area[plate.rigidity < D_DECK * (1 - 1e-12)].sum()
    assert damaged_area == pytest.approx(4.0 * 3.5 + 8.0 * 4.0 - 2.0 * 2.0, rel=1e-12)
    # the scenario's damage regions (objects with x_m, y_m, stiffness_factor) are taken as they are
    as_objects = [SimpleNamespace(x_m=list(x), y_m=list(y), stiffness_factor=f) for x, y, f in regions]
    np.testing.assert_array_equal(ReferencePlate(*DECK, regions=as_objects, elements_x=24, elements_y=4).rigidity,
                                  plate.rigidity)
    healthy = plate_frequencies_hz(*DECK, count=8, elements_x=24, elements_y=4)
    damaged = plate.modes(8).frequencies_hz
    assert np.all(damaged <= healthy * (1 + 1e-12)) and np.any(damaged < healthy * (1 - 1e-4))
