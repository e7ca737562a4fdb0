"""Convergence of the Rayleigh–Ritz plate (eqs 12–14) in basis size and modes kept, healthy and damaged.

1. Healthy deck: the maximum deflection at points 1–9 under the paper vehicle's static tyre loads moving at 20 m/s
   (constant forces, W = whole, dt = 0.25 ms, 2 % damping on every mode so that only the truncation differs),
   against the largest basis (33 x 29 terms, 300 modes) and, if scikit-fem is installed, the thin-plate FE
   reference's static deflection (test/reference_plate_fe.py).
2. Damage: the ratios damaged/healthy of modes 1–5 (paired by MAC) for three regions, by basis, and the FE's.

Run: .venv/bin/python bench/convergence_study.py  (reports numbers; asserts nothing)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bridge_sim.modal import bridge_modal_model  # noqa: E402
from bridge_sim.mode_pairing import pair_modes  # noqa: E402
from vbi.coupling import build_crossing_model, solve_crossings  # noqa: E402
from vbi_common.scenario import load_scenario, with_overrides, with_sections  # noqa: E402
from vbi_common.threads import single_threaded_blas  # noqa: E402
from vehicle_sim.models import vehicle_from_config  # noqa: E402

SCENARIO = ROOT / "msg_config" / "paper_three_span.yaml"
BASES = [(9, 5, 13), (9, 5, 45), (17, 9, 13), (17, 9, 60), (25, 13, 13), (25, 13, 100), (25, 17, 100),
         (25, 25, 200)]
REFERENCE = (33, 29, 300)
REGIONS = {
    "span 2 middle, full width, x0.7": [{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.7}],
    "span 2 middle, 4 m of width, x0.5": [{"x_m": [33.0, 46.2], "y_m": [0.0, 4.0], "stiffness_factor": 0.5}],
    "over support 1, full width, x0.6": [{"x_m": [22.0, 31.0], "y_m": [0.0, 10.7], "stiffness_factor": 0.6}],
}
DAMAGE_BASES = [(9, 5), (17, 9), (25, 13), (25, 17), (33, 29)]


def with_basis(scenario, longitudinal: int, transverse: int, modes: int, explicit_damping: bool = False):
    basis = {"bridge.modal_basis": dict(longitudinal_terms=longitudinal, transverse_terms=transverse, modes=modes)}
    scenario = with_overrides(scenario, **basis)
    if explicit_damping:
        scenario = with_overrides(scenario, bridge={"damping": {"kind": "explicit", "ratios": [0.02] * modes}})
    return scenario


def moving_static_loads(paper):
    vehicle = vehicle_from_config(paper.vehicle)
    forces = [dict(x_offset_m=float(tyre.x_offset_m), y_offset_m=float(tyre.y_offset_m), load_n=abs(float(load)))
              for tyre, load in zip(vehicle.tyres, vehicle.static_tyre_loads_n)]
    scenario = with_sections(paper, vehicle=dict(model="constant_forces", forces=forces))
    return with_overrides(scenario, solver={"time_step_s": 0.00025})


def max_deflections_mm(scenario) -> np.ndarray:
    (result,) = solve_crossings(build_crossing_model(scenario), [20.0])
    return 1e3 * np.max(-result.point_response().displacement_m, axis=0)


def healthy_study(paper) -> None:
    loads = moving_static_loads(paper)
    reference = max_deflections_mm(with_basis(loads, *REFERENCE, explicit_damping=True))
    print("1. max deflection [mm] under the static tyre loads moving at 20 m/s; deviation from "
          f"{REFERENCE[0]}x{REFERENCE[1]} terms, {REFERENCE[2]} modes")
    print(f"{'basis':>12}  {'modes':>5}  {'p1':>7}  " + "  ".join(f"{'p' + str(k):>7}" for k in range(2, 10))
          + f"  {'worst %':>7}")
    for longitudinal, transverse, modes in BASES + [REFERENCE]:
        values = max_deflections_mm(with_basis(loads, longitudinal, transverse, modes, explicit_damping=True))
        worst = 100 * np.max(np.abs(values / reference - 1))
        print(f"{f'{longitudinal}x{transverse}':>12}  {modes:>5}  " + "  ".join(f"{v:7.4f}" for v in values)
              + f"  {worst:7.2f}")


def damage_study(paper) -> None:
    points = paper.sensor_points
    print("2. frequency ratios damaged / healthy of modes 1-5 (paired by MAC), 13 modes kept")
    for name, damage in REGIONS.items():
        print(f"  {name}")
        for longitudinal, transverse in DAMAGE_BASES:
            healthy = with_basis(paper, longitudinal, transverse, 13)
            damaged = with_overrides(healthy, bridge={"damage": damage})
            models = [bridge_modal_model(s.bridge) for s in (damaged, healthy)]
            pairing = pair_modes(*models, [p.x_m for p in points], [p.y_m for p in points])
            ratios = 1.0 + pairing.frequency_change[:5]
            print(f"    {longitudinal:>2}x{transverse:<2}  " + "  ".join(f"{r:.5f}" for r in ratios))
        fe = fe_ratios(paper, damage)
        if fe is not None:
            print("    FE      " + "  ".join(f"{r:.5f}" for r in fe))


def fe_ratios(paper, damage):
    try:
        from test.reference_plate_fe import plate_frequencies_hz
    except ImportError:
        return None
    bridge = paper.bridge
    arguments = (bridge.span_lengths_m, bridge.width_m, bridge.thickness_m, bridge.youngs_modulus_pa,
                 bridge.poisson_ratio, bridge.mass_per_area_kg_m2)
    healthy = np.asarray(plate_frequencies_hz(*arguments, [], 5))
    damaged = np.asarray(plate_frequencies_hz(*arguments, damage, 5))
    return damaged / healthy


def main() -> None:
    limit = single_threaded_blas()  # noqa: F841 (as the CLI and the nodes run)
    paper = load_scenario(SCENARIO)
    healthy_study(paper)
    damage_study(paper)


if __name__ == "__main__":
    main()
