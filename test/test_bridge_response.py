"""The bridge half against independent references: the closed-form modal oscillators against the matrix
exponential of eq 6's state space, the tabulated path shapes against direct evaluation, and a static check."""

import numpy as np

from bridge_sim.modal import plate_modal_model
from bridge_sim.response import BridgeHalf, BridgeSystem, ModalOscillators, TyrePathShapes, modal_state_matrices
from vbi_common.lti import DiscreteLTI


def test_modal_oscillators_equal_the_matrix_exponential(paper_scenario):
    model = plate_modal_model(paper_scenario.bridge)
    oscillators = ModalOscillators(model, 1e-3)
    reference = DiscreteLTI(*modal_state_matrices(model), 1e-3)
    generator = np.random.default_rng(3)
    forces = generator.standard_normal((2, 400, model.mode_count))
    initial = 1e-3 * generator.standard_normal((2, 2 * model.mode_count))
    # The long path's real all-pole filter carries the pole pair in 2 Re(a) and |a|^2, which rounding perturbs
    # by ~eps / (omega_1 h)^2 ~ 4e-13 relative at h = 1e-3; the direct recurrence is exact to ~1e-15.
    for samples, tolerance in ((30, 1e-13), (400, 2e-12)):  # the direct recurrence and the lfilter path
        displacement, velocity = oscillators.propagate(initial, forces[:, :samples].transpose(0, 2, 1))
        states = np.concatenate([displacement, velocity], axis=1).transpose(0, 2, 1)
        expected = reference.propagate(initial, forces[:, :samples])
        assert np.abs(states - expected).max() <= tolerance * np.abs(expected).max()


def test_path_shapes_match_direct_evaluation(paper_scenario):
    model = plate_modal_model(paper_scenario.bridge)
    tyre_y = np.array([3.05, 1.0, 3.05, 1.0])
    paths = TyrePathShapes(model, tyre_y)
    x = np.random.default_rng(4).uniform(-3.0, 82.0, (2, 500, 4))
    x[:, :20] = -1.0  # every tyre off the deck at first: the tabulated range starts later
    shapes = paths.along_tyres(x)
    for tyre, ((first, stop), values, slopes) in enumerate(zip(shapes.ranges, shapes.values, shapes.slopes)):
        assert first == 20 and stop == 500
        position = x[:, first:stop, tyre].ravel()
        y = np.full_like(position, tyre_y[tyre])
        on_deck = ((position >= 0.0) & (position <= model.length_m))[:, None]
        direct = np.where(on_deck, model.shapes(position, y), 0.0)
        direct_slopes = np.where(on_deck, model.shapes(position, y, x_order=1), 0.0)
        values = values.transpose(0, 2, 1).reshape(direct.shape)
        slopes = slopes.transpose(0, 2, 1).reshape(direct.shape)
        assert np.abs(values - direct).max() < 1e-10 * np.abs(direct).max()
        assert np.abs(slopes - direct_slopes).max() < 1e-9 * np.abs(direct_slopes).max()
    window = shapes.window(10, 30)
    assert window.ranges[0] == (10, 20)
    assert np.array_equal(window.values[0], shapes.values[0][:, :, :10])


def test_a_standing_load_settles_to_the_static_deflection(paper_scenario):
    # A constant load held long on a damped deck: w -> sum_k Phi_k(x)^2 P / omega_k^2 (flexibility by modes).
    model = plate_modal_model(paper_scenario.bridge)
    half = BridgeHalf(BridgeSystem(model, 1e-2, np.array([5.35])))
    samples = 3000
    tyre_x = np.full((1, samples, 1), 39.6)
    loads = np.full((1, samples, 1), -1e5)
    window = half.solve(tyre_x, np.zeros(1), loads)
    shape = model.shapes([39.6], [5.35])[0]
    static = np.sum(shape**2 / model.angular_frequencies_rad_s**2) * -1e5
    assert abs(window.deflection_m[0, -1, 0] - static) < 1e-6 * abs(static)


def test_short_windows_sum_like_long_ones(paper_scenario):
    # A step-by-step window is solved over dense shapes; the sums and their order are those of the per-tyre path.
    model = plate_modal_model(paper_scenario.bridge)
    tyre_y = np.array([3.05, 1.0, 3.05, 1.0])
    system = BridgeSystem(model, 1e-3, tyre_y)
    crossing = (np.arange(4000) * 0.02 - 4.7)[None, :, None] + np.array([4.73, 4.73, 0.0, 0.0])
    half = BridgeHalf(system, 1, crossing)
    generator = np.random.default_rng(5)
    state = 1e-4 * generator.standard_normal((1, 2 * model.mode_count))
    for start in (0, 230, 1500, 3960, 3990):  # entering, one axle on, both, leaving, gone
        x = crossing[:, start : start + 3]
        loads = -4e4 * (1.0 + 0.1 * generator.standard_normal((1, 3, 4)))
        speed = np.full((1, 3, 4), 20.0)
        short = half.solve(x, speed, loads, start, initial_state=state)
        long = half.solve(x, speed, loads, None, initial_state=state)  # evaluated along the tyres, per tyre
        # The same sums in the same order; numpy's vector loops may still round one product's last bit
        # differently on some CPUs (seen: 4e-22 on a rate of 1e-6 on an AMD EPYC), so equal to 1e-14 of the scale.
        for mine, theirs in ((short.deflection_m, long.deflection_m), (short.deflection_rate_m_s,
                             long.deflection_rate_m_s), (short.final_state, long.final_state)):
            assert np.abs(mine - theirs).max() <= 1e-14 * np.abs(theirs).max()
