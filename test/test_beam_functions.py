"""Beam eigenfunctions of eq 12 against closed values and their defining properties."""

import numpy as np
import pytest

from bridge_sim.beam_functions import FreeFreeBeamFunctions, MultiSpanBeamFunctions, overlap_integrals


def test_two_equal_spans_roots():
    # Symmetric modes are the simply supported span (beta l = pi, 2 pi); antisymmetric ones the clamped-pinned
    # span, roots of tan(beta l) = tanh(beta l): 3.9266, 7.0686.
    beam = MultiSpanBeamFunctions([1.0, 1.0], 4)
    np.testing.assert_allclose(beam.span_wavenumbers(), [np.pi, 3.92660, 2 * np.pi, 7.06858], atol=5e-5)


def test_three_equal_spans_roots():
    beam = MultiSpanBeamFunctions([26.4, 26.4, 26.4], 3)
    np.testing.assert_allclose(beam.span_wavenumbers(), [np.pi, 3.5564, 4.2975], atol=5e-4)


def test_clamped_pinned_closed_form_for_two_spans():
    beam = MultiSpanBeamFunctions([1.0, 1.0], 10)
    antisymmetric = beam.span_wavenumbers()[1::2]
    np.testing.assert_allclose(np.tan(antisymmetric) - np.tanh(antisymmetric), 0.0, atol=1e-9)


def test_single_span_is_sine_series():
    beam = MultiSpanBeamFunctions([1.0], 17)
    np.testing.assert_allclose(beam.wavenumbers, np.pi * np.arange(1, 18), rtol=1e-12)
    xi = np.linspace(0.0, 1.0, 11)
    shapes = beam.evaluate(xi)
    np.testing.assert_allclose(shapes[:, 4], np.sqrt(2.0) * np.sin(5 * np.pi * xi), atol=1e-10)


@pytest.mark.parametrize("spans", [[1.0, 1.0, 1.0], [20.0, 30.0, 25.0, 10.0]])
def test_multispan_functions_orthonormal_and_supported(spans):
    beam = MultiSpanBeamFunctions(spans, 17)
    integrals = overlap_integrals(beam)
    np.testing.assert_allclose(integrals[0, 0], np.eye(17), atol=1e-10)
    np.testing.assert_allclose(integrals[2, 2] / beam.wavenumbers**4, np.eye(17), atol=1e-10)
    supports = beam.support_positions
    np.testing.assert_allclose(beam.evaluate(supports), 0.0, atol=1e-9)
    np.testing.assert_allclose(beam.evaluate([0.0, 1.0], order=2) / beam.wavenumbers**2, 0.0, atol=1e-9)
    # Slope and moment continuous across each interior support.
    for x in supports[1:-1]:
        for order in (1, 2):
            left = beam.evaluate([x - 1e-9], order)[0]
            right = beam.evaluate([x + 1e-9], order)[0]
            np.testing.assert_allclose(left / beam.wavenumbers**order, right / beam.wavenumbers**order, atol=1e-6)


def test_free_free_roots_and_free_edges():
    functions = FreeFreeBeamFunctions(12)
    # cos k cosh k = 1: 4.7300, 7.8532, 10.9956, then (n + 1/2) pi.
    np.testing.assert_allclose(functions.wavenumbers[2:5], [4.73004, 7.85320, 10.99561], atol=1e-5)
    np.testing.assert_allclose(functions.wavenumbers[-1], 10.5 * np.pi, rtol=1e-10)
    k = np.maximum(functions.wavenumbers, 1.0)
    for order in (2, 3):
        np.testing.assert_allclose(functions.evaluate([0.0, 1.0], order) / k**order, 0.0, atol=1e-10)
    integrals = overlap_integrals(functions)
    np.testing.assert_allclose(integrals[0, 0], np.eye(12), atol=1e-10)
    np.testing.assert_allclose(integrals[2, 2], np.diag(functions.wavenumbers**4), atol=1e-8 * k.max() ** 4)


def test_free_free_symmetry_labels():
    functions = FreeFreeBeamFunctions(7)
    eta = np.linspace(0.0, 1.0, 9)
    direct, mirrored = functions.evaluate(eta), functions.evaluate(1.0 - eta)
    symmetric = functions.is_symmetric()
    np.testing.assert_allclose(direct[:, symmetric], mirrored[:, symmetric], atol=1e-12)
    np.testing.assert_allclose(direct[:, ~symmetric], -mirrored[:, ~symmetric], atol=1e-12)


def test_high_order_functions_stay_bounded():
    # 17 multi-span functions and 30 free-free ones: no cosh - cos cancellation blow-up.
    assert np.abs(MultiSpanBeamFunctions([1.0, 1.0, 1.0], 17).evaluate(np.linspace(0, 1, 2001))).max() < 3.0
    assert np.abs(FreeFreeBeamFunctions(30).evaluate(np.linspace(0, 1, 2001))).max() < 3.0
