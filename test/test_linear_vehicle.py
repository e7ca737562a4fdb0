"""The `linear` vehicle model (§2.3, §4: any linear vehicle): the paper's 7-DOF vehicle and a sprung mass written
as matrices, the five-axle articulated truck of msg_config/vehicles, and bad configurations."""

from pathlib import Path

import numpy as np
import pytest

from test.test_vehicle import TABLE_2
from vbi.coupling import build_crossing_model, solve_crossings
from vbi_common.constants import GRAVITY_M_S2
from vbi_common.errors import ScenarioError
from vbi_common.input_files import read_yaml
from vbi_common.scenario import parse_scenario, with_sections
from vehicle_sim.models import vehicle_from_config

EPS = np.finfo(float).eps

FIVE_AXLE = Path(__file__).resolve().parents[1] / "msg_config" / "vehicles" / "five_axle_articulated.yaml"


def paper_seven_dof_as_linear(v) -> dict:
    """Appendix A by hand: q = [z, theta, phi, z1, phi1, z2, phi2]; body point (x, y) moves z - x theta + y phi.

    Per side one suspension (ks, cs) at y = +-s/2 and one tyre (k, c) at y = +-d/2; front axle a1 ahead of the
    body's CG, rear axle a2 behind."""
    a1, a2, s, d = v.a1_m, v.a2_m, v.s_m, v.d_m

    def suspension(front, rear):
        matrix = np.zeros((7, 7))
        matrix[0, 0] = 2 * (front + rear)
        matrix[0, 1] = matrix[1, 0] = -2 * front * a1 + 2 * rear * a2
        matrix[1, 1] = 2 * (front * a1**2 + rear * a2**2)
        matrix[2, 2] = (front + rear) * s**2 / 2
        matrix[0, 3] = matrix[3, 0] = -2 * front
        matrix[0, 5] = matrix[5, 0] = -2 * rear
        matrix[1, 3] = matrix[3, 1] = 2 * front * a1
        matrix[1, 5] = matrix[5, 1] = -2 * rear * a2
        matrix[2, 4] = matrix[4, 2] = -front * s**2 / 2
        matrix[2, 6] = matrix[6, 2] = -rear * s**2 / 2
        matrix[3, 3], matrix[4, 4] = 2 * front, front * s**2 / 2
        matrix[5, 5], matrix[6, 6] = 2 * rear, rear * s**2 / 2
        return matrix.tolist()

    tyres = []
    for axle, x, bounce, k, c in (("front", a1, 3, v.k1_n_m, v.c1_n_s_m), ("rear", -a2, 5, v.k2_n_m, v.c2_n_s_m)):
        for side, y in (("left", d / 2), ("right", -d / 2)):
            coupling = [0.0] * 7
            coupling[bounce], coupling[bounce + 1] = 1.0, y
            tyres.append(dict(name=f"{axle}_{side}", x_m=x, y_m=y, stiffness_n_m=k, damping_n_s_m=c, coupling=coupling))
    return dict(
        model="linear",
        name="paper_truck",
        dof_names=[name.replace(" ", "_") for name in
                   ("body heave", "body pitch", "body roll", "front axle bounce", "front axle roll",
                    "rear axle bounce", "rear axle roll")],
        mass_matrix=np.diag([v.ms_kg, v.jy_kg_m2, v.jx_kg_m2, v.m1_kg, v.jx1_kg_m2, v.m2_kg, v.jx2_kg_m2]).tolist(),
        damping_matrix=suspension(v.cs1_n_s_m, v.cs2_n_s_m),
        stiffness_matrix=suspension(v.ks1_n_m, v.ks2_n_m),
        gravity_influence=[1, 0, 0, 1, 0, 1, 0],
        tyres=tyres,
    )


def test_seven_dof_as_linear_gives_table_2_and_static_loads(paper_scenario):
    v = paper_scenario.vehicle
    vehicle = vehicle_from_config(with_sections(paper_scenario, vehicle=paper_seven_dof_as_linear(v)).vehicle)
    modes = vehicle.modal_analysis()
    assert [mode.name for mode in modes] == [name.replace(" ", "_") for name, _, _ in TABLE_2]
    for mode, (_, frequency, ratio) in zip(modes, TABLE_2):
        assert mode.frequency_hz == pytest.approx(frequency, rel=5e-3)
        assert mode.damping_ratio == pytest.approx(ratio, abs=0.01)
    loads = vehicle.static_tyre_loads_n
    g = GRAVITY_M_S2
    front = v.ms_kg * g * v.a2_m / (v.a1_m + v.a2_m) + v.m1_kg * g
    rear = v.ms_kg * g * v.a1_m / (v.a1_m + v.a2_m) + v.m2_kg * g
    assert loads == pytest.approx([front / 2, front / 2, rear / 2, rear / 2], rel=1e-10)
    assert vehicle.name == "paper_truck" and vehicle.track_width_m == pytest.approx(v.d_m)


# Cantero (2024), SoftwareX 26, 101725, Figure 6 example (the YAML's source), transcribed for the check below.
SOURCE = dict(mB=[3100.0, 20000.0], IB=[5000.0, 120000.0], kS=[6e6, 6e6, 10e6, 10e6, 10e6],
              mG=[750.0, 750.0, 1100.0, 1100.0, 1100.0], kT=[1.75e6, 1.75e6, 3.5e6, 3.5e6, 3.5e6],
              a2=5.0, b1=3.0, d=[-1.0, 3.5, 2.0, 3.2, 4.4])


def source_matrices():
    """The source's 8-DOF M and K (tyres included) and static force vector, entry by entry (VBI-2D 'Vehicle_2A3')."""
    p = SOURCE
    mB1, mB2 = p["mB"]
    a2, b1, d, kS = p["a2"], p["b1"], p["d"], p["kS"]
    mass = np.diag([0.0, p["IB"][0], p["IB"][1]] + p["mG"])
    mass[0, 0] += mB1 + mB2
    mass[0, 1] = mass[1, 0] = b1 * mB2
    mass[0, 2] = mass[2, 0] = a2 * mB2
    mass[1, 1] += b1**2 * mB2
    mass[1, 2] = mass[2, 1] = a2 * b1 * mB2
    mass[2, 2] += a2**2 * mB2
    stiffness = np.zeros((8, 8))
    trailer = range(2, 5)
    stiffness[0, 0] = sum(kS)
    stiffness[0, 1] = stiffness[1, 0] = b1 * sum(kS[j] for j in trailer) + d[0] * kS[0] + d[1] * kS[1]
    stiffness[0, 2] = stiffness[2, 0] = sum((a2 + d[j]) * kS[j] for j in trailer)
    stiffness[1, 1] = b1**2 * sum(kS[j] for j in trailer) + d[0] ** 2 * kS[0] + d[1] ** 2 * kS[1]
    stiffness[1, 2] = stiffness[2, 1] = b1 * sum((a2 + d[j]) * kS[j] for j in trailer)
    stiffness[2, 2] = sum((a2 + d[j]) ** 2 * kS[j] for j in trailer)
    for j in range(5):
        stiffness[0, 3 + j] = stiffness[3 + j, 0] = -kS[j]
        stiffness[1, 3 + j] = stiffness[3 + j, 1] = -(d[j] if j < 2 else b1) * kS[j]
        stiffness[2, 3 + j] = stiffness[3 + j, 2] = -(a2 + d[j]) * kS[j] if j >= 2 else 0.0
        stiffness[3 + j, 3 + j] = kS[j] + p["kT"][j]
    force = np.array([mB1 + mB2, b1 * mB2, a2 * mB2] + p["mG"])
    return mass, stiffness, force


@pytest.fixture(scope="module")
def five_axle(paper_scenario):
    config = read_yaml(FIVE_AXLE.read_text())["vehicle"]
    return vehicle_from_config(with_sections(paper_scenario, vehicle=config).vehicle)


def test_five_axle_static_axle_loads(five_axle):
    loads = five_axle.static_tyre_loads_n
    total_kg = sum(SOURCE["mB"]) + sum(SOURCE["mG"])
    assert total_kg == 27900.0
    assert loads.sum() == pytest.approx(total_kg * GRAVITY_M_S2, rel=1e-12)
    # The source's own statics: K q = -g F, axle load = kT (-q_axle); left = right, half each.
    mass, stiffness, force = source_matrices()
    settlement = np.linalg.solve(stiffness, -GRAVITY_M_S2 * force)
    axle_loads = -np.array(SOURCE["kT"]) * settlement[3:]
    assert loads[0::2] + loads[1::2] == pytest.approx(axle_loads, rel=1e-9)
    assert loads[0::2] == pytest.approx(loads[1::2], rel=1e-12)
    assert np.all(loads > 0)


def test_five_axle_frequencies_and_definiteness(five_axle):
    mass, stiffness, _ = source_matrices()
    expected = np.sort(np.sqrt(np.linalg.eigvals(np.linalg.solve(mass, stiffness)).real)) / (2 * np.pi)
    total = five_axle.total_stiffness()
    undamped = np.sort(np.sqrt(np.linalg.eigvals(np.linalg.solve(five_axle.mass_matrix, total)).real)) / (2 * np.pi)
    assert undamped == pytest.approx(expected, rel=1e-9)
    # Three body modes (tractor/trailer bounce and pitch) and five axle-hop modes.
    assert np.all((undamped[:3] > 1.0) & (undamped[:3] < 6.0)) and np.all(undamped[3:] > 10.0)
    for matrix in (five_axle.mass_matrix, total):
        assert np.linalg.eigvalsh(matrix)[0] > 0
    for matrix in (five_axle.stiffness_matrix, five_axle.damping_matrix):
        assert np.linalg.eigvalsh(matrix)[0] > -1e-9 * np.abs(matrix).max()
    assert five_axle.tyre_count == 10 and five_axle.track_width_m == pytest.approx(2.05)
    assert five_axle.tyre_x_offsets_m[0::2] == pytest.approx([1.0, -3.5, -10.0, -11.2, -12.4])


SPRUNG = dict(mass_kg=5750.0, stiffness_n_m=1.595e6, damping_n_s_m=2.0e4)


def one_dof_linear(**changes) -> dict:
    config = dict(model="linear", dof_names=["z"], mass_matrix=[[SPRUNG["mass_kg"]]], damping_matrix=[[0.0]],
                  stiffness_matrix=[[0.0]], gravity_influence=[1.0],
                  tyres=[dict(name="contact", x_m=0.0, y_m=0.0, stiffness_n_m=SPRUNG["stiffness_n_m"],
                              damping_n_s_m=SPRUNG["damping_n_s_m"], coupling=[1.0])])
    return {**config, **changes}


def test_one_dof_linear_equals_sprung_mass(paper_scenario):
    sprung = with_sections(paper_scenario, vehicle=dict(model="sprung_mass", **SPRUNG))
    linear = with_sections(paper_scenario, vehicle=one_dof_linear())
    reference, candidate = vehicle_from_config(sprung.vehicle), vehicle_from_config(linear.vehicle)
    assert candidate.name == "linear"
    assert candidate.static_tyre_loads_n == pytest.approx([SPRUNG["mass_kg"] * GRAVITY_M_S2], rel=1e-14)
    (mode,) = candidate.modal_analysis()
    (expected,) = reference.modal_analysis()
    omega = np.sqrt(SPRUNG["stiffness_n_m"] / SPRUNG["mass_kg"])
    zeta = SPRUNG["damping_n_s_m"] / (2 * np.sqrt(SPRUNG["stiffness_n_m"] * SPRUNG["mass_kg"]))
    assert mode.frequency_hz == pytest.approx(omega / (2 * np.pi), rel=1e-12) == expected.frequency_hz
    assert mode.damping_ratio == pytest.approx(zeta, rel=1e-12)
    (a,) = solve_crossings(build_crossing_model(sprung), [20.0])
    (b,) = solve_crossings(build_crossing_model(linear), [20.0])
    for name in ("tyre_loads_n", "deflection_under_tyres_m", "vehicle_states", "modal_states"):
        first, second = getattr(a, name), getattr(b, name)
        if isinstance(first, dict):
            first, second = first["vehicle"], second["vehicle"]
        assert first.shape == second.shape
        # the two descriptions are equal but not the same arithmetic: rounding accumulates over the crossing's
        # steps (n eps = 1.1e-12 of the peak for its 4,961), so 1e-12 held on one CPU's BLAS kernels and not another's
        assert np.max(np.abs(second - first)) <= 10 * len(a.times_s) * EPS * np.max(np.abs(first)), name
    assert np.array_equal(a.times_s, b.times_s)
    assert a.amplification_factors == pytest.approx(b.amplification_factors, rel=1e-12)


TWO_DOF = dict(
    model="linear", dof_names=["body", "axle"],
    mass_matrix=[[1000.0, 0.0], [0.0, 100.0]], damping_matrix=[[1e3, -1e3], [-1e3, 1e3]],
    stiffness_matrix=[[1e5, -1e5], [-1e5, 1e5]], gravity_influence=[1.0, 1.0],
    tyres=[dict(name="left", x_m=0.0, y_m=0.5, stiffness_n_m=1e6, coupling=[0.0, 1.0]),
           dict(name="right", x_m=0.0, y_m=-0.5, stiffness_n_m=1e6, coupling=[0.0, 1.0])],
)


@pytest.mark.parametrize("changes, field, words", [
    (dict(mass_matrix=[[1000.0, 0.0]]), "mass_matrix", "must be 2 x 2"),
    (dict(stiffness_matrix=[[1e5, -1e5], [-2e5, 1e5]]), "stiffness_matrix", "symmetric"),
    (dict(mass_matrix=[[1000.0, 0.0], [0.0, -1.0]]), "mass_matrix", "positive definite"),
    (dict(damping_matrix=[[-1e3, 0.0], [0.0, 1e3]]), "damping_matrix", "positive semidefinite"),
    (dict(tyres=[{**TWO_DOF["tyres"][0], "coupling": [0.0, 1.0, 0.0]}]), "tyres", "tyres[0].coupling must have"),
    (dict(tyres=[TWO_DOF["tyres"][0], {**TWO_DOF["tyres"][1], "name": "left"}]), "tyres", "unique, repeated: left"),
    (dict(dof_names=["body", "Axle"]), "dof_names", "must match [a-z0-9_]+"),
    (dict(gravity_influence=[1.0]), "gravity_influence", "2 entries"),
    (dict(stiffness_matrix=[[0.0, 0.0], [0.0, 0.0]]), "tyres", "not statically stable on its tyres"),
    (dict(tyres=[{**TWO_DOF["tyres"][0], "stiffness_n_m": 0.0}]), "stiffness_n_m", "greater than 0"),
    (dict(tyres=[]), "tyres", "at least 1"),
])
def test_bad_linear_configs(paper_scenario, changes, field, words):
    data = paper_scenario.model_dump()
    data["vehicle"] = {**TWO_DOF, **changes}
    with pytest.raises(ScenarioError) as error:
        parse_scenario(data, "bad.yaml")
    message = str(error.value)
    assert "\n" not in message and message.startswith("bad.yaml: vehicle")
    assert field in message and words in message


def test_unstable_names_the_unheld_dof(paper_scenario):
    data = paper_scenario.model_dump()
    data["vehicle"] = {**TWO_DOF, "stiffness_matrix": [[0.0, 0.0], [0.0, 0.0]]}
    with pytest.raises(ScenarioError, match="DOF 'body' is held by no tyre or spring"):
        parse_scenario(data)
