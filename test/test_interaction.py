"""The coupled solution (§2.1, §2.3, Figure 4) against closed forms and published numbers."""

import numpy as np
import pytest

from vbi.coupling import build_crossing_model, solve_crossings
from vbi.protocol import window_bounds
from vbi_common.convergence import CouplingError
from vbi_common.errors import InputError
from vbi_common.scenario import with_overrides, with_sections


def simply_supported_beam(scenario, vehicle, span_m, bending_stiffness, mass_per_length, modes, dt=1e-3, tail_s=0.0):
    """A single-span beam (b = h = 1 m, so EI = E/12 and m = mass per area), undamped."""
    scenario = with_sections(scenario, vehicle=vehicle)
    return with_overrides(
        scenario,
        bridge=dict(
            span_lengths_m=[span_m], width_m=1.0, thickness_m=1.0, youngs_modulus_pa=12.0 * bending_stiffness,
            mass_per_area_kg_m2=mass_per_length,
            modal_basis=dict(longitudinal_terms=modes, transverse_terms=1, modes=modes),
            damping=dict(kind="explicit", ratios=[0.0] * modes),
        ),
        crossing=dict(right_tyre_offset_m=0.5, free_vibration_tail_s=tail_s),
        solver=dict(time_step_s=dt),
    )


def midspan_peak_during_passage(result, model, span_m):
    displacement = result.point_response(model.point_shapes[1:2]).displacement_m[:, 0]
    passage = result.times_s <= span_m / result.plan.speed_m_s + 1e-12
    return np.max(-displacement[passage])


@pytest.mark.parametrize("alpha, expected", [(0.1, 1.0965), (0.25, 1.2576), (0.5, 1.7054), (1.0, 1.5481)])
def test_moving_force_on_simply_supported_beam_fryba(paper_scenario, alpha, expected):
    # Fryba (1972): peak mid-span deflection / (P L^3 / 48 EI) for alpha = pi V / (L omega_1), undamped.
    span, stiffness, mass, load = 20.0, 1e9, 1000.0, 1e4
    scenario = simply_supported_beam(
        paper_scenario, dict(model="constant_forces", forces=[dict(load_n=load)]), span, stiffness, mass, modes=15
    )
    model = build_crossing_model(scenario, bridge_model="beam")
    omega_1 = (np.pi / span) ** 2 * np.sqrt(stiffness / mass)
    (result,) = solve_crossings(model, [alpha * span * omega_1 / np.pi])
    ratio = midspan_peak_during_passage(result, model, span) / (load * span**3 / (48 * stiffness))
    assert ratio == pytest.approx(expected, rel=5e-3)


def test_sprung_mass_on_simply_supported_beam(paper_scenario):
    # L = 25 m, EI = 4.8654e10, m = 18358 kg/m, mv = 5750 kg, kv = 1595 kN/m, V = 25 m/s, undamped, smooth.
    scenario = simply_supported_beam(
        paper_scenario, dict(model="sprung_mass", mass_kg=5750.0, stiffness_n_m=1595e3), 25.0, 4.8654e10, 18358.0,
        modes=10,
    )
    model = build_crossing_model(scenario, bridge_model="beam")
    (result,) = solve_crossings(model, [25.0])
    assert model.static_max_deflection_m[1] == pytest.approx(0.3774e-3, rel=5e-3)
    assert midspan_peak_during_passage(result, model, 25.0) == pytest.approx(0.4186e-3, rel=5e-3)


@pytest.fixture(scope="module")
def paper_model(paper_scenario):
    return build_crossing_model(paper_scenario)


def test_slow_crossing_gives_static_response(paper_model):
    (result,) = solve_crossings(paper_model, [1.0])
    np.testing.assert_allclose(result.amplification_factors, 1.0, atol=1e-3)


def test_whole_crossing_and_step_by_step_agree(paper_scenario):
    scenario = with_overrides(paper_scenario, crossing=dict(free_vibration_tail_s=0.2), solver=dict(tolerance=1e-9))
    model = build_crossing_model(scenario)
    (whole,) = solve_crossings(model, [40.0], window_steps=0)
    (stepwise,) = solve_crossings(model, [40.0], window_steps=1)
    (middle,) = solve_crossings(model, [40.0], window_steps=250)
    assert whole.windows == 2 and stepwise.windows == whole.times_s.size - 1  # the crossing, then its tail
    reference = whole.point_response().displacement_m
    scale = np.abs(reference).max()
    for other in (stepwise, middle):
        assert np.abs(other.point_response().displacement_m - reference).max() / scale < 1e-7
        np.testing.assert_allclose(other.tyre_loads_n, whole.tyre_loads_n, rtol=1e-7)


def test_converges_as_time_step_halves(paper_scenario):
    afs = []
    for dt in (4e-3, 2e-3, 1e-3, 5e-4):
        scenario = with_overrides(paper_scenario, solver=dict(time_step_s=dt), sensors=dict(sample_rate_hz=50.0))
        model = build_crossing_model(scenario)
        afs.append(solve_crossings(model, [30.0])[0].amplification_factors)
    differences = [np.abs(afs[i + 1] - afs[i]).max() for i in range(3)]
    assert differences[2] < differences[1] < differences[0]
    assert differences[2] < 1e-3


def test_paper_smooth_road_af_range(paper_model):
    speeds = np.arange(10.0, 45.01, 1.25)
    results = solve_crossings(paper_model, speeds)
    af = np.array([result.amplification_factors for result in results])
    assert af.shape == (29, 9)
    assert np.all(af >= 0.98) and np.all(af <= 1.10)
    # The irregular speed dependence of Figures 8-10: AF is not monotone in speed.
    assert np.any(np.diff(af[:, 1]) < 0) and np.any(np.diff(af[:, 1]) > 0)
    # No torsion on the centreline: its deflection comes from the flexural modes only (Figure 12).
    contributions = results[10].mode_contributions(1)
    torsional = [index for index, kind in enumerate(paper_model.modal_model.kinds) if kind == "torsional"]
    assert np.abs(contributions[:, torsional]).max() < 1e-12


def test_damaged_road_raises_af(paper_model):
    speeds = [15.0, 25.0, 35.0]
    smooth = np.array([r.amplification_factors for r in solve_crossings(paper_model, speeds, road_surface="smooth")])
    rough = np.array(
        [r.amplification_factors for r in solve_crossings(paper_model, speeds * 3, seeds=[1] * 3 + [2] * 3 + [3] * 3,
                                                          road_surface="rough")]
    )
    assert rough.mean() > smooth.mean()


def test_tyre_loads_sum_to_weight_on_smooth_slow_crossing(paper_model):
    (result,) = solve_crossings(paper_model, [2.0])
    np.testing.assert_allclose(-result.tyre_loads_n.sum(axis=1), paper_model.vehicle.total_weight_n, rtol=2e-3)


def test_window_bounds_and_bad_input(paper_model):
    assert window_bounds(10, 0) == [(0, 10)]
    assert window_bounds(10, 0, 7) == [(0, 7), (7, 10)] and window_bounds(10, 0, 10) == [(0, 10)]
    assert window_bounds(10, 4) == [(0, 4), (4, 8), (8, 10)]
    with pytest.raises(InputError, match="speed"):
        solve_crossings(paper_model, [0.0])
    with pytest.raises(InputError, match="no speeds"):
        solve_crossings(paper_model, [])


def test_divergent_coupling_is_a_clear_error(paper_scenario):
    # Axles of 100 t on tyres of 1e10 N/m: every mode still resolved at 1 ms, but the iteration cannot converge.
    stiff = dict(paper_scenario.vehicle.model_dump(), k1_n_m=1e10, k2_n_m=1e10, m1_kg=1e5, m2_kg=1e5,
                 jx1_kg_m2=1e5, jx2_kg_m2=1e5)
    model = build_crossing_model(with_sections(paper_scenario, vehicle=stiff))
    with pytest.raises(CouplingError, match=r"window 0 at iteration \d+"):
        solve_crossings(model, [20.0])


def test_absurd_tyre_stiffness_is_refused_by_the_time_step_check(paper_scenario):
    stiff = dict(paper_scenario.vehicle.model_dump(), k1_n_m=1e15, k2_n_m=1e15)
    with pytest.raises(InputError, match="solver.time_step_s .* above the period of the vehicle mode"):
        build_crossing_model(with_sections(paper_scenario, vehicle=stiff))


def test_the_solvers_run_with_one_blas_thread_and_restore_the_callers_limit(paper_model, monkeypatch):
    """Issue 27: solve_crossings and solve_traffic limit BLAS to one thread themselves (not only the CLI), and give the
    caller's limit back; two threads are asked for first, so the limit is seen on any machine."""
    from threadpoolctl import threadpool_info, threadpool_limits

    import vbi.coupling

    inside = []
    solve_event = vbi.coupling._solve_event

    def recording(*arguments):
        inside.append({library["num_threads"] for library in threadpool_info() if library["user_api"] == "blas"})
        return solve_event(*arguments)

    monkeypatch.setattr(vbi.coupling, "_solve_event", recording)
    with threadpool_limits(limits=2, user_api="blas"):
        solve_crossings(paper_model, [40.0, 50.0])
        after = {library["num_threads"] for library in threadpool_info() if library["user_api"] == "blas"}
    assert inside == [{1}, {1}]
    assert after == {2}
