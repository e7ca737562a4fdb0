"""Time of the Rayleigh–Ritz modal analysis (eqs 12–14) at 9x5, 17x9 and 25x13 terms, healthy and with two damage
regions (one full width, one part width, overlapping a support): median of repeats; and the condition number of
the basis's mass matrix (the functions are orthonormal, so it stays near 1).

Run: .venv/bin/python bench/bench_modes.py  (reports numbers; asserts nothing)
"""

from pathlib import Path

import numpy as np

from bridge_sim.beam_functions import FreeFreeBeamFunctions, MultiSpanBeamFunctions, overlap_integrals
from bridge_sim.modal import continuous_beam_modal_model, plate_modal_model
from timing import median_seconds
from vbi_common.scenario import load_scenario, with_overrides
from vbi_common.threads import single_threaded_blas

SCENARIO = Path(__file__).resolve().parent.parent / "msg_config" / "paper_three_span.yaml"




DAMAGE = [{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.7},
          {"x_m": [50.0, 56.0], "y_m": [0.0, 4.0], "stiffness_factor": 0.5}]


def main() -> None:
    limit = single_threaded_blas()  # noqa: F841 (as the CLI and the nodes run)
    scenario = load_scenario(SCENARIO)
    print("modal analysis of the paper bridge, median wall time of 15 runs")
    for longitudinal, transverse, target in ((9, 5, 0.05), (17, 9, 0.5), (25, 13, 3.0)):
        for label, damage in (("healthy", []), ("2 damage regions", DAMAGE)):
            bridge = with_overrides(
                scenario,
                **{"bridge.modal_basis": dict(longitudinal_terms=longitudinal, transverse_terms=transverse, modes=13)},
                bridge={"damage": damage},
            ).bridge
            seconds = median_seconds(lambda: plate_modal_model(bridge), 15)
            print(f"  plate {longitudinal:>2}x{transverse:<2} {label:<16}: {seconds * 1e3:8.2f} ms   "
                  f"(target < {target * 1e3:.0f} ms)")
        x, y = overlap_integrals(MultiSpanBeamFunctions(bridge.span_lengths_m, longitudinal)), \
            overlap_integrals(FreeFreeBeamFunctions(transverse))
        print(f"  mass matrix condition number at {longitudinal}x{transverse}: "
              f"{np.linalg.cond(np.kron(x[0, 0], y[0, 0])):.6f}")
    seconds = median_seconds(lambda: continuous_beam_modal_model(scenario.bridge), 15)
    print(f"  beam, 13 modes: {seconds * 1e3:6.2f} ms")
    damaged = with_overrides(scenario, bridge={"damage": DAMAGE}).bridge
    seconds = median_seconds(lambda: continuous_beam_modal_model(damaged), 15)
    print(f"  beam, 13 modes, 2 damage regions: {seconds * 1e3:6.2f} ms")


if __name__ == "__main__":
    main()
