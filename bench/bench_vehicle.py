"""Cost of integrating the 7-DOF vehicle (14 state equations): 5,000 steps for one vehicle and for a batch of
580 (20 profiles x 29 speeds, the Figure 16 campaign), exact and RK4. Median of repeats; asserts nothing.

Run: .venv/bin/python bench/bench_vehicle.py
"""

from pathlib import Path

import numpy as np

from timing import median_seconds
from vbi_common.scenario import load_scenario
from vbi_common.threads import single_threaded_blas
from vehicle_sim.integrators import VehicleIntegrator
from vehicle_sim.models import vehicle_from_config

SCENARIO = Path(__file__).resolve().parent.parent / "msg_config" / "paper_three_span.yaml"
STEPS = 5000




def main() -> None:
    limit = single_threaded_blas()  # noqa: F841 (as the CLI and the nodes run)
    vehicle = vehicle_from_config(load_scenario(SCENARIO).vehicle)
    generator = np.random.default_rng(0)
    print(f"7-DOF vehicle, {STEPS} steps of 1 ms, median wall time")
    for batch in (1, 580):
        displacement = 0.005 * generator.standard_normal((batch, STEPS, 4))
        velocity = 0.05 * generator.standard_normal((batch, STEPS, 4))
        for method in ("exact", "rk4"):
            integrator = VehicleIntegrator(vehicle, 1e-3, method)
            seconds = median_seconds(lambda: integrator.simulate(displacement, velocity), 5 if batch == 1 else 3)
            rate = batch * STEPS / seconds
            print(f"  batch {batch:>3}, {method:>5}: {seconds * 1e3:9.1f} ms  ({rate:,.0f} vehicle-steps/s)")


if __name__ == "__main__":
    main()
