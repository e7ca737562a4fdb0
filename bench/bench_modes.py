"""Time of the Rayleigh–Ritz modal analysis (eqs 12–14) at 9x5 and 17x9 terms: median of repeats.

Run: .venv/bin/python bench/bench_modes.py  (reports numbers; asserts nothing)
"""

from pathlib import Path

from bridge_sim.modal import continuous_beam_modal_model, plate_modal_model
from timing import median_seconds
from vbi_common.scenario import load_scenario, with_overrides
from vbi_common.threads import single_threaded_blas

SCENARIO = Path(__file__).resolve().parent.parent / "msg_config" / "paper_three_span.yaml"




def main() -> None:
    limit = single_threaded_blas()  # noqa: F841 (as the CLI and the nodes run)
    scenario = load_scenario(SCENARIO)
    print("modal analysis of the paper bridge, median wall time of 15 runs")
    for longitudinal, transverse, target in ((9, 5, 0.05), (17, 9, 0.5)):
        bridge = with_overrides(
            scenario,
            **{"bridge.modal_basis": dict(longitudinal_terms=longitudinal, transverse_terms=transverse, modes=13)},
        ).bridge
        seconds = median_seconds(lambda: plate_modal_model(bridge), 15)
        print(f"  plate {longitudinal:>2}x{transverse}: {seconds * 1e3:8.2f} ms   (target < {target * 1e3:.0f} ms)")
    seconds = median_seconds(lambda: continuous_beam_modal_model(scenario.bridge), 15)
    print(f"  beam, 13 modes: {seconds * 1e3:6.2f} ms")


if __name__ == "__main__":
    main()
