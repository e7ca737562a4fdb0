"""vbi campaign: AF against speed over many road profiles (Figures 8-10, 15-17)."""

from __future__ import annotations

import argparse
import sys

from vbi.commands.arguments import note_ignored_workers
from vbi.commands.outputs import output_folder
from vbi_common.choices import GENERATED_ROAD_SURFACES, VEHICLE_DAMPING_SCALE
from vbi_common.errors import InputError
from vbi_common.scenario import Scenario, load_scenario


def _campaign_scenario(args: argparse.Namespace) -> tuple[Scenario, str]:
    """The scenario of one vehicle and the campaign's road surface (--road or the scenario's)."""
    scenario = load_scenario(args.scenario)
    if scenario.traffic is not None:
        raise InputError(f"{args.scenario}: a campaign sweeps the speed of one vehicle (vehicle:); this scenario has a "
                         f"traffic: of {len(scenario.traffic)} vehicles at their own speeds (vbi simulate or vbi run "
                         "solves it)")
    road = args.road or scenario.road.surface
    if road not in GENERATED_ROAD_SURFACES:
        raise InputError("--road: a campaign needs smooth or rough roads (the scenario's road is a CSV profile)")
    return scenario, road


def _print_warnings(result, crossings_planned: int, written) -> None:
    if result.contact_loss_crossings:
        print(f"vbi: warning: in {result.contact_loss_crossings} of {result.crossings} crossings a tyre leaves the "
              "road (its load turns upward); the linear model cannot represent contact loss, so their results are "
              "not physical (summary.json: contact_loss_crossings per speed)", file=sys.stderr)
    if not result.complete:
        print(f"vbi: interrupted after {result.crossings} of {crossings_planned} crossings, written to "
              f"{', '.join(str(path) for path in written)}", file=sys.stderr)


def command_campaign(args: argparse.Namespace) -> int:
    """vbi campaign: AF for every (profile, speed), statistics and plots (Figures 8-10, 15-17). Ctrl-C keeps the
    finished crossings (af.csv, summary.json) and exits 130."""
    from vbi.execution import check_scheduler_address
    from vbi.preflight import checked_crossing_model
    from vbi.studies import campaign_seeds, parse_speed_range, plot_workers, run_campaign, write_campaign
    from vbi_common.scenario import with_overrides

    scheduler = check_scheduler_address(args.scheduler) if args.scheduler is not None else None
    speeds = parse_speed_range(args.speeds_m_s)
    out_dir = output_folder(args.out)
    VEHICLE_DAMPING_SCALE.check(args.vehicle_damping_scale, "--vehicle-damping-scale")
    scenario, road = _campaign_scenario(args)
    seed = scenario.road.seed if args.seed is None else args.seed
    seeds = campaign_seeds(args.profiles, seed, road, speeds.size)
    checked_crossing_model(with_overrides(scenario, road={"surface": road}), args.scenario, speeds,
                           damping_scale=args.vehicle_damping_scale, speed_option="--speeds-m-s")
    note_ignored_workers(args, scheduler)
    with plot_workers() as plotters:
        result = run_campaign(scenario, speeds, args.profiles, seed, road, args.vehicle_damping_scale,
                              workers=None if scheduler else args.workers, progress=not args.quiet,
                              af_csv=out_dir / "af.csv", scheduler=scheduler,
                              scheduler_timeout_s=args.scheduler_timeout_s)
        written = write_campaign(result, out_dir, scenario.name, plotters)
    _print_warnings(result, len(seeds) * speeds.size, written)
    if not result.complete:
        return 130
    stats = result.statistics()
    point = 5 if 5 in result.point_ids else result.point_ids[0]
    column = result.point_ids.index(point)
    print(
        f"{scenario.name}: {len(seeds)} profile(s) x {speeds.size} speeds, {road} road; "
        f"AF at point {point}: mean {stats['mean'][:, column].mean():.4f}, max {stats['max'][:, column].max():.4f}"
    )
    for path in written:
        print(f"  {path}")
    return 0
