"""Cost of the coupled solution (Figure 4) on the paper scenario. Medians of repeats; asserts nothing.

* the 29-speed smooth-road AF table (10..45 m/s, 9 points), in-process, one core — target < 0.6 s;
* one crossing at 20 m/s with W = whole crossing and W = 1 (step-by-step), in steps/s;
* the Figure 16 campaign, 20 profiles x 29 speeds on a damaged road, on all cores — target < 10 s.

Run: .venv/bin/python bench/bench_interaction.py [--skip-campaign]
"""

import sys
import time
from pathlib import Path

import numpy as np

from timing import median_seconds
from vbi.coupling import build_crossing_model, solve_crossings
from vbi.studies import run_campaign
from vbi_common.scenario import load_scenario
from vbi_common.threads import single_threaded_blas

SCENARIO = Path(__file__).resolve().parent.parent / "msg_config" / "paper_three_span.yaml"
SPEEDS = np.arange(10.0, 45.01, 1.25)




def main() -> None:
    limit = single_threaded_blas()  # noqa: F841 (as the CLI and the nodes run)
    scenario = load_scenario(SCENARIO)
    model = build_crossing_model(scenario)
    solve_crossings(model, [30.0])
    seconds = median_seconds(lambda: [solve_crossings(model, [speed]) for speed in SPEEDS], 3, warm_up=False)
    print(f"smooth AF table, 29 speeds x 9 points, one core: {seconds:.2f} s (target < 0.6 s)")
    (result,) = solve_crossings(model, [20.0])
    steps = result.times_s.size - 1
    whole = median_seconds(lambda: solve_crossings(model, [20.0], window_steps=0), 3)
    stepwise = median_seconds(lambda: solve_crossings(model, [20.0], window_steps=1), 1)
    (stepwise_result,) = solve_crossings(model, [20.0], window_steps=1)
    print(f"one crossing at 20 m/s ({steps} steps): W = whole {whole:.3f} s ({steps / whole:,.0f} steps/s, "
          f"{result.iterations} iterations); W = 1 {stepwise:.2f} s ({steps / stepwise:,.0f} steps/s, "
          f"{stepwise_result.iterations / steps:.2f} iterations per step)")
    if "--skip-campaign" in sys.argv:
        return
    start = time.perf_counter()
    campaign = run_campaign(scenario, SPEEDS, 20, 1, "rough", progress=False)
    seconds = time.perf_counter() - start
    print(f"Figure 16 campaign, 20 profiles x 29 speeds, damaged road, all cores: {seconds:.1f} s (target < 10 s); "
          f"AF at point 5 mean {campaign.statistics()['mean'][:, 4].mean():.4f}")


if __name__ == "__main__":
    main()
