"""vbi simulate: one crossing by the iterative procedure of Figure 4, in process."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vbi.commands import crossing
from vbi.commands.outputs import output_path
from vbi_common.errors import InputError
from vbi_common.scenario import Scenario


def _plot_point(args: argparse.Namespace, scenario: Scenario, speeds: list[float], model, result,
                plot_path: Path) -> None:
    """Figure 11 at --point: the dynamic and static deflection and the mode contributions."""
    import numpy as np

    from bridge_sim.response import static_deflection_history
    from vbi.plots import plot_time_history

    index = [point.id for point in model.points].index(args.point)
    static = static_deflection_history(
        model.modal_model, model.point_shapes[index : index + 1], result.tyre_x_m, model.tyre_y_m,
        np.concatenate([vehicle.static_tyre_loads_n for vehicle in model.vehicles]),
    )[:, 0]
    plot_time_history(
        result.times_s, result.point_response().displacement_m[:, index], static,
        result.mode_contributions(index), args.point, crossing.traffic_label(scenario, speeds), plot_path,
        title=scenario.name,
    )


def command_simulate(args: argparse.Namespace) -> int:
    """vbi simulate: one crossing by the iterative procedure of Figure 4; AF per point."""
    from vbi.coupling import solve_crossings, solve_traffic
    from vbi.measurement import simulate_summary
    from vbi.preflight import checked_crossing_model

    plot_path = output_path(args.plot, ".png") if args.plot else None
    scenario = crossing.scenario_for_run(args)
    speeds = crossing.run_speeds(scenario, args)
    model = checked_crossing_model(scenario, args.scenario, speeds, args.model)
    crossing.warn_lane_conflicts(model, args.scenario)
    ids = [point.id for point in model.points]
    if args.point not in ids:
        raise InputError(f"--point: must be one of the sensor points {ids}, got {args.point}")
    if scenario.traffic is None:
        (result,) = solve_crossings(model, speeds, window_steps=args.window_steps)
    else:
        (result,) = solve_traffic(model, window_steps=args.window_steps)
    summary = simulate_summary(result)
    if result.contact_loss is not None:
        crossing.warn_contact_loss(*result.contact_loss)
    if args.json:
        print(json.dumps(summary))
    else:
        road = scenario.road.surface + (f" (seed {scenario.road.seed})" if scenario.road.surface == "rough" else "")
        print(
            f"{scenario.name}: {crossing.traffic_label(scenario, speeds)}, {road} road, {result.windows} window(s), "
            f"{result.iterations} iterations, residual {result.residual:.2e}"
        )
        crossing.print_points(summary["points"])
    if plot_path:
        _plot_point(args, scenario, speeds, model, result, plot_path)
        if not args.json:
            print(f"time histories plotted to {plot_path}")
    return 0
