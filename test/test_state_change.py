"""A bridge state changing mid-record: the model at another modulus against the modal model solved at that
temperature, and the modal projection against the Ritz algebra (the mass matrix of eq 13 from the overlap
integrals of eq 14, not the projection's quadrature) and against the fields it carries over."""

import numpy as np
import pytest

from bridge_sim.beam_functions import overlap_integrals
from bridge_sim.modal import bridge_modal_model, rayleigh_coefficients
from bridge_sim.state_change import at_modulus_factor, modal_projection, project_state
from vbi_common.scenario import with_overrides

#: x 33-46.2 m (the middle of the second span) over the whole width of the paper's deck, at 70 % of E.
DAMAGE = [{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.7}]
COOL = {"reference_c": 20.0, "deck_c": -5.0, "modulus_coefficient_per_c": -0.004}
COOL_FACTOR = 1.0 + (-0.004) * (-5.0 - 20.0)
DAMPING = {
    "rayleigh": {"kind": "rayleigh", "mode_a": 1, "ratio_a": 0.02, "mode_b": 3, "ratio_b": 0.03},
    "explicit": {"kind": "explicit", "ratios": [0.01 + 0.001 * k for k in range(13)]},
    "modal": {"kind": "modal", "ratio": 0.015, "ratios": [0.02, 0.03]},
}
ALL_RITZ_MODES = {"modal_basis": {"longitudinal_terms": 9, "transverse_terms": 5, "modes": 45},
                  "damping": {"kind": "modal", "ratio": 0.02}}


def bridge(paper, **fields):
    return with_overrides(paper, bridge=fields).bridge


def grid(model, points_x=397, points_y=23):
    x, y = np.meshgrid(np.linspace(0.0, model.length_m, points_x), np.linspace(0.0, model.width_m, points_y))
    return x.ravel(), y.ravel()


@pytest.mark.parametrize("kind", ["plate", "beam"])
@pytest.mark.parametrize("damage", [[], DAMAGE], ids=["undamaged", "damaged"])
@pytest.mark.parametrize("damping", sorted(DAMPING))
def test_a_modulus_factor_is_the_model_solved_at_that_temperature(kind, damage, damping, paper_scenario):
    warm = bridge_modal_model(bridge(paper_scenario, damage=damage, damping=DAMPING[damping]), kind)
    cooled = bridge_modal_model(bridge(paper_scenario, damage=damage, damping=DAMPING[damping], temperature=COOL),
                                kind)
    scaled = at_modulus_factor(warm, COOL_FACTOR)
    assert type(scaled) is type(cooled) and scaled.kinds == cooled.kinds
    np.testing.assert_allclose(scaled.angular_frequencies_rad_s, cooled.angular_frequencies_rad_s, rtol=1e-12)
    np.testing.assert_allclose(scaled.angular_frequencies_rad_s / warm.angular_frequencies_rad_s,
                               np.sqrt(COOL_FACTOR), rtol=1e-12)
    np.testing.assert_allclose(scaled.damping_ratios, cooled.damping_ratios, rtol=1e-12)
    x, y = grid(warm, 61, 11)
    expected = cooled.shapes(x, y)
    np.testing.assert_allclose(scaled.shapes(x, y), expected, rtol=0, atol=1e-12 * np.abs(expected).max())


def test_the_rayleigh_fit_at_scaled_frequencies_scales_alpha_up_and_beta_down():
    omega_a, omega_b, scale = 12.0, 31.0, np.sqrt(0.83)
    alpha, beta = rayleigh_coefficients(omega_a, 0.02, omega_b, 0.035)
    scaled = rayleigh_coefficients(scale * omega_a, 0.02, scale * omega_b, 0.035)
    np.testing.assert_allclose(scaled, (scale * alpha, beta / scale), rtol=1e-12)


@pytest.mark.parametrize("factor", [0.0, -0.5, float("nan"), float("inf")])
def test_a_modulus_factor_must_be_positive(factor, paper_scenario):
    with pytest.raises(ValueError, match=r"^modulus factor E\(T\) / E must be a positive finite number, got "):
        at_modulus_factor(bridge_modal_model(paper_scenario.bridge), factor)


@pytest.mark.parametrize("kind", ["plate", "beam"])
@pytest.mark.parametrize("damage", [[], DAMAGE], ids=["undamaged", "damaged"])
def test_the_projection_of_a_model_on_itself_is_the_identity(kind, damage, paper_scenario):
    deck = bridge(paper_scenario, damage=damage)
    model = bridge_modal_model(deck, kind)
    projection = modal_projection(model, model, deck.mass_per_area_kg_m2)
    np.testing.assert_allclose(projection, np.eye(model.mode_count), rtol=0, atol=1e-10)


def test_the_projection_is_the_mass_matrix_of_the_shared_ritz_basis(paper_scenario):
    """P = rho L b A_target^T (E00 x F00) A_source: eq 13's mass matrix from the overlap integrals of eq 14."""
    healthy, damaged = bridge(paper_scenario), bridge(paper_scenario, damage=DAMAGE)
    source, target = bridge_modal_model(healthy), bridge_modal_model(damaged)
    mass = np.kron(overlap_integrals(source.x_functions)[0, 0], overlap_integrals(source.y_functions)[0, 0])
    scale = healthy.mass_per_area_kg_m2 * healthy.length_m * healthy.width_m
    expected = scale * target.coefficients.T @ mass @ source.coefficients
    np.testing.assert_allclose(modal_projection(source, target, healthy.mass_per_area_kg_m2), expected, rtol=0,
                               atol=1e-12)


def test_the_damaged_beam_projection_is_the_overlap_of_its_longer_basis(paper_scenario):
    """The beam functions are mass-orthonormal: the healthy mode k is function k of the damaged beam's basis."""
    healthy, damaged = bridge(paper_scenario), bridge(paper_scenario, damage=DAMAGE)
    source, target = bridge_modal_model(healthy, "beam"), bridge_modal_model(damaged, "beam")
    assert target.x_functions.count > source.x_functions.count
    expected = target.coefficients[: source.x_functions.count].T @ source.coefficients
    np.testing.assert_allclose(modal_projection(source, target, healthy.mass_per_area_kg_m2), expected, rtol=0,
                               atol=1e-12)


@pytest.mark.parametrize(("kind", "tolerance"), [("plate", 1e-2), ("beam", 2e-3)])
def test_damage_mid_record_keeps_the_field_of_a_smooth_state(kind, tolerance, paper_scenario):
    """The paper's 13 modes of 45 (plate), and 13 beam modes: the part of the old field in the modes left out is
    lost. Measured for T on the first three modes (1, 1/2, 1/3): 0.60 % (plate) and 0.075 % (beam) of the largest
    deflection on the grid (the first mode alone: 0.44 %, 0.12 %); each column of P at most unit norm (Bessel)."""
    healthy, damaged = bridge(paper_scenario), bridge(paper_scenario, damage=DAMAGE)
    source, target = bridge_modal_model(healthy, kind), bridge_modal_model(damaged, kind)
    projection = modal_projection(source, target, healthy.mass_per_area_kg_m2)
    assert np.all(np.linalg.norm(projection, axis=0) <= 1.0 + 1e-10)
    modes = np.zeros(source.mode_count)
    modes[:3] = 1.0 / np.arange(1, 4)
    state = np.concatenate((modes, -2.0 * modes))
    carried = project_state(projection, state)
    x, y = grid(source)
    before, after = source.shapes(x, y), target.shapes(x, y)
    count_s, count_t = source.mode_count, target.mode_count
    for old, new in ((state[:count_s], carried[:count_t]), (state[count_s:], carried[count_t:])):
        field = before @ old
        assert np.abs(after @ new - field).max() < tolerance * np.abs(field).max()


def test_with_every_ritz_mode_kept_the_projection_is_orthogonal_and_exact(paper_scenario):
    healthy, damaged = bridge(paper_scenario, **ALL_RITZ_MODES), bridge(paper_scenario, damage=DAMAGE, **ALL_RITZ_MODES)
    source, target = bridge_modal_model(healthy), bridge_modal_model(damaged)
    projection = modal_projection(source, target, healthy.mass_per_area_kg_m2)
    np.testing.assert_allclose(projection.T @ projection, np.eye(45), rtol=0, atol=1e-10)
    modes = np.zeros(45)
    modes[:3] = 1.0 / np.arange(1, 4)
    x, y = grid(source)
    field = source.shapes(x, y) @ modes
    np.testing.assert_allclose(target.shapes(x, y) @ (projection @ modes), field, rtol=0,
                               atol=1e-10 * np.abs(field).max())


def test_a_state_of_another_size_or_another_deck_is_refused(paper_scenario):
    model = bridge_modal_model(paper_scenario.bridge)
    with pytest.raises(ValueError, match=r"^project_state: a state of 13 modes has 26 entries, got 13$"):
        project_state(np.eye(13), np.zeros(13))
    longer = bridge_modal_model(bridge(paper_scenario, span_lengths_m=[26.4, 30.0, 26.4]))
    with pytest.raises(ValueError, match=r"^modal_projection: the two models must be of one deck"):
        modal_projection(model, longer, 2375.0)
