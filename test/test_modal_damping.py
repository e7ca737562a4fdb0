"""Modal damping (`damping: {kind: modal, ...}`, issue 22 item 13): every mode gets exactly its ratio, measured
independently of the code that sets it (the eigenvalues of the modal state matrix, and the logarithmic decrement
of a mode's free decay through the solver's own oscillators); Rayleigh damping (eq 5) is what it was."""

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg

from bridge_sim.modal import bridge_modal_model
from bridge_sim.response import ModalOscillators, modal_state_matrices
from vbi.coupling import build_crossing_model, solve_crossings
from vbi.preflight import checked_crossing_model
from vbi_common.errors import ScenarioError
from vbi_common.scenario import parse_scenario

#: The converged basis with 120 modes: what Rayleigh damping fitted to modes 1-2 refuses (zeta >= 1 at mode 112).
CONVERGED_120 = {"longitudinal_terms": 25, "transverse_terms": 17, "modes": 120}


def _with_damping(scenario, damping, basis=None):
    bridge = {"damping": damping}
    if basis is not None:
        bridge["modal_basis"] = basis
    data = scenario.model_dump()
    data["bridge"].update(bridge)
    return parse_scenario(data, "test")


def _eigen_ratios(model) -> np.ndarray:
    """zeta_k = -Re(lambda) / |lambda| of the modal state matrix's eigenvalues, in the order of the modes."""
    a, _ = modal_state_matrices(model)
    eigenvalues = scipy.linalg.eigvals(a)
    upper = eigenvalues[eigenvalues.imag > 0]
    order = np.argsort(np.abs(upper))
    return (-upper.real / np.abs(upper))[order]


def _logarithmic_decrement_ratio(omega_rad_s: float, zeta: float, cycles: int = 6) -> float:
    """The damping ratio of one mode measured from its free decay, T(0) = 1, T'(0) = 0, integrated by the solver's
    exact oscillators at 400 steps per undamped period: delta = ln(peak_0 / peak_n) / n from the positive peaks
    (each refined by a parabola through its three samples), zeta = delta / sqrt(4 pi^2 + delta^2)."""
    mode = SimpleNamespace(angular_frequencies_rad_s=np.array([omega_rad_s]), damping_ratios=np.array([zeta]))
    step = 2.0 * np.pi / omega_rad_s / 400.0
    steps = 400 * (cycles + 1)
    displacement, _ = ModalOscillators(mode, step).propagate(np.array([[1.0, 0.0]]), np.zeros((1, 1, steps)))
    samples = displacement[0, 0]
    inner = np.flatnonzero((samples[1:-1] > samples[:-2]) & (samples[1:-1] >= samples[2:])) + 1
    peaks = [1.0]
    for index in inner[:cycles]:
        left, centre, right = samples[index - 1:index + 2]
        peaks.append(centre - 0.125 * (right - left) ** 2 / (left - 2.0 * centre + right))
    assert len(peaks) == cycles + 1
    delta = np.log(peaks[0] / peaks[-1]) / cycles
    return float(delta / np.sqrt(4.0 * np.pi**2 + delta**2))


def test_one_ratio_on_every_mode_of_the_converged_basis_with_120_modes(paper_scenario):
    rayleigh = _with_damping(paper_scenario, paper_scenario.bridge.damping.model_dump(), CONVERGED_120)
    with pytest.raises(ValueError, match=r"outside \[0, 1\) from mode 112 of 120 .*kind: modal, ratio: 0.02"):
        bridge_modal_model(rayleigh.bridge)
    scenario = _with_damping(paper_scenario, {"kind": "modal", "ratio": 0.02}, CONVERGED_120)
    model = bridge_modal_model(scenario.bridge)
    assert model.mode_count == 120
    np.testing.assert_allclose(_eigen_ratios(model), 0.02, rtol=1e-9)
    for mode in (0, 1, 59, 119):
        measured = _logarithmic_decrement_ratio(model.angular_frequencies_rad_s[mode], model.damping_ratios[mode])
        assert abs(measured / 0.02 - 1) < 1e-4, (mode + 1, measured)
    # and every command's preflight takes it (the time step resolves mode 120, the deck is within its bounds)
    crossing = checked_crossing_model(scenario, "converged.yaml", [20.0])
    assert crossing.modal_model.mode_count == 120


def test_per_mode_ratios_and_the_ratio_beyond_them(paper_scenario):
    given = [0.01, 0.05, 0.001]
    for model_name in ("plate", "beam"):
        scenario = _with_damping(paper_scenario, {"kind": "modal", "ratios": given, "ratio": 0.03})
        model = bridge_modal_model(scenario.bridge, model_name)
        expected = np.array(given + [0.03] * (model.mode_count - 3))
        np.testing.assert_allclose(_eigen_ratios(model), expected, rtol=1e-9)
        for mode in range(4):
            measured = _logarithmic_decrement_ratio(model.angular_frequencies_rad_s[mode], model.damping_ratios[mode])
            assert abs(measured / expected[mode] - 1) < 1e-4, (model_name, mode + 1, measured)


def test_modal_damping_is_checked_at_load(paper_scenario):
    for damping, field in (({"kind": "modal"}, "bridge.damping: give ratio"),
                           ({"kind": "modal", "ratio": 1.0}, "bridge.damping.ratio"),
                           ({"kind": "modal", "ratio": -0.01}, "bridge.damping.ratio"),
                           ({"kind": "modal", "ratios": [0.02, float("nan")], "ratio": 0.02},
                            "bridge.damping.ratios[1]"),
                           ({"kind": "modal", "ratios": [0.02] * 12}, "at least modal_basis.modes = 13"),
                           ({"kind": "modal", "ratio": 0.02, "mode_a": 1}, "bridge.damping.mode_a")):
        with pytest.raises(ScenarioError, match=field.replace("[", r"\[").replace("]", r"\]")):
            _with_damping(paper_scenario, damping)
    # exactly as many ratios as modes needs no ratio beyond them
    exact = _with_damping(paper_scenario, {"kind": "modal", "ratios": [0.02] * 13})
    assert bridge_modal_model(exact.bridge).damping_ratios.tolist() == [0.02] * 13


def test_rayleigh_is_eq_5_and_a_crossing_depends_only_on_the_ratios(paper_scenario):
    """Rayleigh ratios against eq 5 with alpha, beta by Cramer's rule (and Table 1's damping column), and a
    crossing with those ratios given as modal damping identical bit for bit to the Rayleigh one."""
    rayleigh = bridge_modal_model(paper_scenario.bridge)
    omega = rayleigh.angular_frequencies_rad_s
    w1, w2 = omega[0], omega[1]
    beta = 2.0 * 0.02 * (w2 - w1) / (w2**2 - w1**2)
    alpha = 2.0 * 0.02 * w1 * w2 * (w2 - w1) / (w2**2 - w1**2)
    np.testing.assert_allclose(rayleigh.damping_ratios, 0.5 * (alpha / omega + beta * omega), rtol=1e-12)
    table_1 = [0.0200, 0.0200, 0.0225, 0.0337, 0.0351, 0.0381, 0.0384, 0.0428]
    np.testing.assert_allclose(rayleigh.damping_ratios[:8], table_1, atol=8e-4)
    listed = _with_damping(paper_scenario, {"kind": "modal", "ratios": rayleigh.damping_ratios.tolist()})
    (first,), (second,) = (solve_crossings(build_crossing_model(s), [25.0]) for s in (paper_scenario, listed))
    assert np.array_equal(first.modal_states, second.modal_states)
    assert np.array_equal(first.tyre_loads_n, second.tyre_loads_n)
