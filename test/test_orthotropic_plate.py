"""Issue 26, the orthotropic plate: eq 13 with D_x, D_y, D_1, D_xy (bridge.orthotropy) against the isotropic model,
a Levy solution derived here from the governing equation, and the sensitivity of a torsional mode to D_xy."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
import yaml

from bridge_sim.modal import continuous_beam_modal_model, plate_modal_model
from test.cli_support import run_cli
from test.conftest import PAPER_SCENARIO
from vbi_common.bridge_schema import Bridge
from vbi_common.errors import ScenarioError
from vbi_common.input_files import read_yaml
from vbi_common.scenario import parse_scenario


def orthotropic(bridge: Bridge, **orthotropy) -> Bridge:
    """The bridge with the material ``orthotropy`` in place of its isotropic one."""
    data = bridge.model_dump(exclude={"youngs_modulus_pa", "poisson_ratio"})
    return Bridge.model_validate({**data, "orthotropy": orthotropy})


def isotropic_equivalent(bridge: Bridge, **changes) -> dict:
    """E_x = E_y = E, G = E / 2 (1 + nu), nu_xy = nu: the isotropic material as an orthotropy, then ``changes``."""
    e, nu = bridge.youngs_modulus_pa, bridge.poisson_ratio
    return {"youngs_modulus_x_pa": e, "youngs_modulus_y_pa": e, "shear_modulus_pa": e / (2.0 * (1.0 + nu)),
            "poisson_ratio_xy": nu, **changes}


def test_the_isotropic_material_as_an_orthotropy_gives_todays_modes(paper_scenario):
    bridge = paper_scenario.bridge
    equivalent = orthotropic(bridge, **isotropic_equivalent(bridge))
    today, again = plate_modal_model(bridge), plate_modal_model(equivalent)
    assert today.mode_count == again.mode_count == 13
    np.testing.assert_allclose(again.angular_frequencies_rad_s, today.angular_frequencies_rad_s, rtol=1e-9, atol=0)
    assert again.kinds == today.kinds
    np.testing.assert_allclose(continuous_beam_modal_model(equivalent).angular_frequencies_rad_s,
                               continuous_beam_modal_model(bridge).angular_frequencies_rad_s, rtol=1e-12, atol=0)


# --- Levy: w = Y(y) sin(alpha x), alpha = m pi / L, in D_x w_xxxx + 2 H w_xxyy + D_y w_yyyy = rho h omega^2 w,
# --- H = D_1 + 2 D_xy: D_y Y'''' - 2 H alpha^2 Y'' + (D_x alpha^4 - lambda) Y = 0 with lambda = rho h omega^2;
# --- free edges y = 0, b: M_y = 0 -> D_y Y'' - D_1 alpha^2 Y = 0 and V_y = 0 ->
# --- D_y Y''' - (D_1 + 4 D_xy) alpha^2 Y' = 0.

def levy_determinant(lam: float, alpha: float, width: float, rigidities) -> float:
    """det of the free-edge conditions at y = b on the two solutions that satisfy them at y = 0, with
    z = (Y, Y', Y'', Y''') carried across the width by the ODE's first-order system (z(b) = expm(A b) z(0))."""
    d_x, d_y, d_1, d_xy = rigidities
    system = np.diag(np.ones(3), 1)
    system[3, 0] = (lam - d_x * alpha**4) / d_y
    system[3, 2] = 2.0 * (d_1 + 2.0 * d_xy) * alpha**2 / d_y
    edge = np.array([[-d_1 * alpha**2, 0.0, d_y, 0.0], [0.0, -(d_1 + 4.0 * d_xy) * alpha**2, 0.0, d_y]])
    at_start = np.array([[1.0, 0.0], [0.0, 1.0], [d_1 * alpha**2 / d_y, 0.0],
                         [0.0, (d_1 + 4.0 * d_xy) * alpha**2 / d_y]])
    return float(np.linalg.det(edge @ scipy.linalg.expm(system * width) @ at_start))


def levy_angular_frequencies(length: float, width: float, rigidities, mass_per_area: float, highest: float):
    """Every omega below ``highest`` [rad/s] of the plate simply supported at x = 0, L and free at y = 0, b: the
    roots lambda of the determinant (brentq between the sign changes on a fine grid), m = 1, 2, ... until an m
    has none."""
    top = mass_per_area * highest**2
    grid = np.linspace(1e-9 * top, top, 2001)
    roots = []
    for m in range(1, 100):
        alpha = m * np.pi / length
        values = np.array([levy_determinant(lam, alpha, width, rigidities) for lam in grid])
        changes = np.flatnonzero(np.sign(values[:-1]) != np.sign(values[1:]))
        if changes.size == 0:
            break
        roots += [scipy.optimize.brentq(levy_determinant, grid[i], grid[i + 1], args=(alpha, width, rigidities),
                                        xtol=1e-13 * top, rtol=1e-14) for i in changes]
    return np.sqrt(np.sort(roots) / mass_per_area)


#: The issue's deck material (E_x = 3 E_y) with nu_xy = 0.1: the free edges' anticlastic curvature (D_1 w_xx
#: at M_y = 0), which the free-free beam functions (w_yy = 0 at the edges) converge to slowly, keeps 30 transverse
#: terms within 5e-5 of the Levy frequencies (2.3e-4 at the issue's nu_xy = 0.2; docs/validation.md).
SINGLE_SPAN = {"span_lengths_m": [20.0], "width_m": 10.0, "thickness_m": 0.5, "mass_per_area_kg_m2": 1200.0,
               "modal_basis": {"longitudinal_terms": 8, "transverse_terms": 30, "modes": 10},
               "orthotropy": {"youngs_modulus_x_pa": 3.0e10, "youngs_modulus_y_pa": 1.0e10,
                              "shear_modulus_pa": 0.8e10, "poisson_ratio_xy": 0.1}}


@pytest.fixture(scope="module")
def single_span():
    bridge = Bridge.model_validate(SINGLE_SPAN)
    return bridge, plate_modal_model(bridge).angular_frequencies_rad_s


def levy_lowest(bridge: Bridge, rigidities, count: int) -> np.ndarray:
    highest = 1.5 * plate_modal_model(bridge).angular_frequencies_rad_s[-1]
    found = levy_angular_frequencies(bridge.length_m, bridge.width_m, rigidities, bridge.mass_per_area_kg_m2, highest)
    return found[:count]


def test_a_single_span_plate_matches_the_levy_solution(single_span):
    bridge, omegas = single_span
    levy = levy_lowest(bridge, bridge.orthotropy.rigidities_n_m(bridge.thickness_m), omegas.size)
    assert levy.size == omegas.size == 10
    np.testing.assert_allclose(omegas, levy, rtol=1e-4, atol=0)


def test_the_levy_comparison_fails_for_swapped_rigidities(single_span):
    bridge, omegas = single_span
    d_x, d_y, d_1, d_xy = bridge.orthotropy.rigidities_n_m(bridge.thickness_m)
    swapped = levy_lowest(bridge, (d_y, d_x, d_1, d_xy), omegas.size)
    assert np.max(np.abs(omegas / swapped - 1.0)) > 100 * 1e-4
    torsion_off = levy_lowest(bridge, (d_x, d_y, d_1, 1.01 * d_xy), omegas.size)
    assert np.max(np.abs(omegas / torsion_off - 1.0)) > 1e-4


def test_a_deck_four_times_stiffer_along_the_span(paper_scenario):
    """E_x = 4 E_y (D_x = 4 D_y): the flexural modes rise with D_x; the first, a bending along the span, by a
    ratio between that of a strip held flat across (cylindrical bending, omega ~ sqrt(D_x): sqrt(D_x / D)) and
    that of a beam free to curve across (anticlastic, omega ~ sqrt(D_x - D_1^2 / D_y) = sqrt(E_x h^3 / 12): 2)."""
    bridge = paper_scenario.bridge
    stiffer = orthotropic(bridge, **isotropic_equivalent(bridge, youngs_modulus_x_pa=4.0 * bridge.youngs_modulus_pa))
    d_x, d_y, _, _ = stiffer.orthotropy.rigidities_n_m(bridge.thickness_m)
    assert d_x == pytest.approx(4.0 * d_y, rel=1e-12)
    today, ortho = plate_modal_model(bridge), plate_modal_model(stiffer)
    flexural = [k for k, kind in enumerate(ortho.kinds[:5]) if kind == "flexural"]
    assert len(flexural) >= 3
    first = ortho.angular_frequencies_rad_s[0] / today.angular_frequencies_rad_s[0]
    assert np.sqrt(d_x / bridge.flexural_rigidity_n_m) < first < 2.0
    today_flexural = today.angular_frequencies_rad_s[[k for k, kind in enumerate(today.kinds) if kind == "flexural"]]
    assert np.all(ortho.angular_frequencies_rad_s[flexural] > 1.5 * today_flexural[:len(flexural)])


def twist_energy(model, mode: int) -> float:
    """4 times the integral of (d^2 Phi / dx dy)^2 over the deck (Gauss–Legendre per span and across)."""
    support = np.concatenate(([0.0], np.cumsum(model.x_functions.span_fractions))) * model.length_m
    nodes_x, weights_x = np.polynomial.legendre.leggauss(model.x_functions.count + 16)
    nodes_y, weights_y = np.polynomial.legendre.leggauss(model.y_functions.count + 16)
    y, w_y = 0.5 * model.width_m * (nodes_y + 1.0), 0.5 * model.width_m * weights_y
    total = 0.0
    for start, stop in zip(support[:-1], support[1:]):
        x, w_x = start + 0.5 * (stop - start) * (nodes_x + 1.0), 0.5 * (stop - start) * weights_x
        grid_x, grid_y = np.meshgrid(x, y, indexing="ij")
        twist = model.shapes(grid_x.ravel(), grid_y.ravel(), x_order=1, y_order=1)[:, mode]
        total += np.outer(w_x, w_y).ravel() @ twist**2
    return 4.0 * total


def test_a_torsional_mode_rises_with_the_twisting_rigidity_as_predicted(paper_scenario):
    """d omega_k^2 / d D_xy = 4 int (Phi_k,xy)^2 dA for mass-normalised shapes (the derivative of the Rayleigh
    quotient, U's term 4 D_xy w_xy^2 / 2 against T's), by central differences in G_xy."""
    bridge = paper_scenario.bridge
    material = isotropic_equivalent(bridge, youngs_modulus_x_pa=4.0 * bridge.youngs_modulus_pa)
    shear, step = material["shear_modulus_pa"], 1e-4
    models = [plate_modal_model(orthotropic(bridge, **{**material, "shear_modulus_pa": shear * (1.0 + s)}))
              for s in (-step, 0.0, step)]
    torsional = models[1].kinds.index("torsional")
    squares = [model.angular_frequencies_rad_s[torsional] ** 2 for model in models]
    d_xy_step = 2.0 * step * shear * bridge.thickness_m**3 / 12.0
    derivative = (squares[2] - squares[0]) / d_xy_step
    assert derivative > 0
    assert derivative == pytest.approx(twist_energy(models[1], torsional), rel=1e-4)


PAPER = read_yaml(PAPER_SCENARIO.read_text())
MATERIAL = {"youngs_modulus_x_pa": 3.0e10, "youngs_modulus_y_pa": 1.0e10, "shear_modulus_pa": 0.8e10,
            "poisson_ratio_xy": 0.2}


def scenario_with(orthotropy: dict, keep_isotropic: bool = False) -> dict:
    bridge = {key: value for key, value in PAPER["bridge"].items()
              if keep_isotropic or key not in ("youngs_modulus_pa", "poisson_ratio")}
    return {**PAPER, "bridge": {**bridge, "orthotropy": orthotropy}}


@pytest.mark.parametrize("change, needle", [
    ({"poisson_ratio_xy": 1.8}, "bridge.orthotropy: poisson_ratio_xy^2 must be less than youngs_modulus_x_pa / "
                                "youngs_modulus_y_pa = 3"),
    ({"youngs_modulus_y_pa": 0.0}, "bridge.orthotropy.youngs_modulus_y_pa: Input should be greater than 0"),
    ({"shear_modulus_pa": -1.0}, "bridge.orthotropy.shear_modulus_pa: Input should be greater than 0"),
    ({"youngs_modulus_x_pa": float("inf")}, "bridge.orthotropy.youngs_modulus_x_pa"),
])
def test_a_rigidity_set_that_is_not_positive_definite_is_refused(change, needle):
    with pytest.raises(ScenarioError, match="^<scenario>: ") as raised:
        parse_scenario(scenario_with({**MATERIAL, **change}))
    assert needle in str(raised.value) and "\n" not in str(raised.value)


def test_one_material_only():
    with pytest.raises(ScenarioError, match="give either youngs_modulus_pa and poisson_ratio .isotropic. or "
                                            "orthotropy, not both"):
        parse_scenario(scenario_with(MATERIAL, keep_isotropic=True))
    without = {key: value for key, value in PAPER["bridge"].items() if key != "poisson_ratio"}
    with pytest.raises(ScenarioError, match="bridge: poisson_ratio: required field is missing"):
        parse_scenario({**PAPER, "bridge": without})


def test_vbi_modes_on_an_orthotropic_deck(tmp_path, capsys):
    path = tmp_path / "orthotropic.yaml"
    path.write_text(yaml.safe_dump(scenario_with(MATERIAL)))
    code, stdout, stderr = run_cli(["modes", path, "--json"], capsys)
    assert code == 0, stderr
    bridge = parse_scenario(scenario_with(MATERIAL)).bridge
    assert json.loads(stdout)["frequencies_hz"] == pytest.approx(list(plate_modal_model(bridge).modal_frequencies_hz))
    code, _, stderr = run_cli(["modes", path, "--model", "beam", "--json"], capsys)
    assert code == 0, stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(scenario_with({**MATERIAL, "poisson_ratio_xy": 2.0})))
    code, _, stderr = run_cli(["modes", bad], capsys)
    assert code == 2 and len(stderr.strip().splitlines()) == 1 and "bridge.orthotropy" in stderr
