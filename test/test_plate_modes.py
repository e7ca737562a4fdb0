"""The bridge's modal model against Table 1, Leissa's plate and the Rayleigh–Ritz properties."""

import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss

from bridge_sim.modal import continuous_beam_modal_model, plate_modal_model, rayleigh_coefficients
from vbi_common.scenario import with_overrides

TABLE_1_PLATE_9X5 = [4.79, 6.19, 9.11, 16.65, 17.55, 19.37, 19.57, 22.16]
TABLE_1_PLATE_17X9 = [4.77, 6.17, 9.09, 16.65, 17.53, 19.31, 19.51, 22.10]
TABLE_1_DAMPING = [0.0200, 0.0200, 0.0225, 0.0337, 0.0351, 0.0381, 0.0384, 0.0428]
TABLE_1_BEAM = [4.71, 6.04, 8.82, 18.86, 21.49]
LEISSA_SS_F_SS_F_SQUARE = [9.631, 16.135, 36.726, 38.945, 46.738, 70.740]


def with_basis(scenario, longitudinal, transverse, modes=13, **bridge):
    changes = {"bridge.modal_basis": dict(longitudinal_terms=longitudinal, transverse_terms=transverse, modes=modes)}
    if bridge:
        changes = {"bridge": bridge, **changes}
    return with_overrides(scenario, **changes)


def test_table_1_plate_9x5(paper_scenario):
    model = plate_modal_model(paper_scenario.bridge)
    assert model.mode_count == 13
    np.testing.assert_array_equal(np.round(model.modal_frequencies_hz[:8], 2), TABLE_1_PLATE_9X5)
    assert round(model.modal_frequencies_hz[12], 2) == 43.89


def test_table_1_plate_17x9(paper_scenario):
    model = plate_modal_model(with_basis(paper_scenario, 17, 9).bridge)
    np.testing.assert_allclose(model.modal_frequencies_hz[:8], TABLE_1_PLATE_17X9, rtol=1e-3)


def test_table_1_damping_ratios(paper_scenario):
    model = plate_modal_model(paper_scenario.bridge)
    np.testing.assert_allclose(model.damping_ratios[:8], TABLE_1_DAMPING, atol=2e-4)
    omegas = model.angular_frequencies_rad_s
    alpha, beta = rayleigh_coefficients(omegas[0], 0.02, omegas[1], 0.02)
    np.testing.assert_allclose(2 * model.damping_ratios * omegas, alpha + beta * omegas**2, rtol=1e-12)


def test_table_1_torsional_modes_are_those_the_beam_lacks(paper_scenario):
    kinds = plate_modal_model(paper_scenario.bridge).kinds[:8]
    assert [index + 1 for index, kind in enumerate(kinds) if kind == "torsional"] == [4, 5, 7]


def test_table_1_beam_model(paper_scenario):
    # Within the printed rounding (+-0.005 Hz) plus 0.001 Hz: mode 4 of three equal spans is exactly 4 f1
    # (beta l = 2 pi), so the printed 4.71 and 18.86 cannot both be rounded from one f1; ours is 4.7136.
    model = continuous_beam_modal_model(paper_scenario.bridge, modes=5)
    np.testing.assert_allclose(model.modal_frequencies_hz, TABLE_1_BEAM, atol=0.006)
    np.testing.assert_allclose(model.modal_frequencies_hz[3] / model.modal_frequencies_hz[0], 4.0, rtol=1e-12)


def test_beam_first_frequency_is_the_simply_supported_span(paper_scenario):
    bridge = paper_scenario.bridge
    bending = bridge.youngs_modulus_pa * bridge.width_m * bridge.thickness_m**3 / 12
    span = bridge.span_lengths_m[0]
    closed = np.pi / (2 * span**2) * np.sqrt(bending / (bridge.mass_per_area_kg_m2 * bridge.width_m))
    model = continuous_beam_modal_model(bridge, modes=1)
    np.testing.assert_allclose(model.modal_frequencies_hz[0], closed, rtol=1e-12)


def test_leissa_square_plate_ss_free_ss_free(paper_scenario):
    # Leissa (1973), Table for SS-F-SS-F, a/b = 1, nu = 0.3: omega a^2 sqrt(rho h / D).
    scenario = with_basis(paper_scenario, 7, 15, 6, span_lengths_m=[10.0], width_m=10.0, thickness_m=0.1)
    model = plate_modal_model(scenario.bridge)
    bridge = scenario.bridge
    parameter = (model.angular_frequencies_rad_s * 10.0**2
                 * np.sqrt(bridge.mass_per_area_kg_m2 / bridge.flexural_rigidity_n_m))
    np.testing.assert_allclose(parameter, LEISSA_SS_F_SS_F_SQUARE, rtol=5e-3)
    assert np.all(parameter >= np.array(LEISSA_SS_F_SS_F_SQUARE) * (1 - 1e-4))


def test_frequencies_converge_from_above(paper_scenario):
    bases = [(3, 3), (5, 3), (9, 5), (13, 7), (17, 9)]
    frequencies = np.array([plate_modal_model(with_basis(paper_scenario, i, j, 8).bridge).modal_frequencies_hz
                            for i, j in bases])
    assert np.all(np.diff(frequencies, axis=0) <= 1e-9)
    steps = np.abs(np.diff(frequencies[:, 0]))
    assert steps[-1] < steps[1]


def _surface_quadrature(model, points_x=240, points_y=40):
    nodes_x, weights_x = leggauss(points_x // 3)
    xs, wx = [], []
    supports = np.array(model.x_functions.support_positions) * model.length_m
    for a, b in zip(supports[:-1], supports[1:]):
        xs.append(a + (b - a) * (nodes_x + 1) / 2)
        wx.append(weights_x * (b - a) / 2)
    nodes_y, weights_y = leggauss(points_y)
    ys, wy = model.width_m * (nodes_y + 1) / 2, weights_y * model.width_m / 2
    grid_x, grid_y = np.meshgrid(np.concatenate(xs), ys, indexing="ij")
    weights = np.outer(np.concatenate(wx), wy).ravel()
    return grid_x.ravel(), grid_y.ravel(), weights


@pytest.mark.parametrize("model_kind", ["plate", "beam"])
def test_mass_orthonormality(paper_scenario, model_kind):
    bridge = paper_scenario.bridge
    model = plate_modal_model(bridge) if model_kind == "plate" else continuous_beam_modal_model(bridge)
    x, y, weights = _surface_quadrature(model)
    shapes = model.shapes(x, y)
    gram = bridge.mass_per_area_kg_m2 * (shapes * weights[:, None]).T @ shapes
    np.testing.assert_allclose(gram, np.eye(model.mode_count), atol=1e-10)


def test_stiffness_orthogonality_gives_omega_squared(paper_scenario):
    # Strain energy of eq 10 in Phi_h, Phi_k: 2 V = omega_k^2 delta_hk for mass-normalised modes (eq 3).
    bridge = paper_scenario.bridge
    model = plate_modal_model(bridge)
    x, y, weights = _surface_quadrature(model)
    wxx, wyy, wxy = model.shapes(x, y, 2, 0), model.shapes(x, y, 0, 2), model.shapes(x, y, 1, 1)
    nu = bridge.poisson_ratio

    def inner(a, b):
        return (a * weights[:, None]).T @ b

    energy = bridge.flexural_rigidity_n_m * (
        inner(wxx, wxx) + inner(wyy, wyy) + nu * (inner(wxx, wyy) + inner(wyy, wxx)) + 2 * (1 - nu) * inner(wxy, wxy)
    )
    omega2 = model.angular_frequencies_rad_s**2
    np.testing.assert_allclose(energy / omega2.max(), np.diag(omega2) / omega2.max(), atol=1e-9)


def test_shapes_vanish_on_supports_and_off_deck(paper_scenario):
    model = plate_modal_model(paper_scenario.bridge)
    y = np.linspace(0, model.width_m, 7)
    for x in paper_scenario.bridge.support_positions_m:
        np.testing.assert_allclose(model.shapes(np.full_like(y, x), y), 0.0, atol=1e-12)
    np.testing.assert_array_equal(model.shapes([-1.0, 80.0], [2.0, 2.0]), 0.0)
