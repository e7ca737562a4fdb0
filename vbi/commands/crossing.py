"""What vbi simulate and vbi run share: the scenario with the command's road, the speeds, and the report."""

from __future__ import annotations

import argparse
import sys

from vbi_common.errors import InputError
from vbi_common.scenario import Scenario, load_scenario, with_overrides


def scenario_for_run(args: argparse.Namespace) -> Scenario:
    """The scenario with --road and --seed, where given, in place of its road's."""
    scenario = load_scenario(args.scenario)
    road = {}
    if args.road:
        road["surface"] = args.road
    if args.seed is not None:
        road["seed"] = args.seed
    return with_overrides(scenario, road=road) if road else scenario


def run_speeds(scenario: Scenario, args: argparse.Namespace) -> list[float]:
    """The speed of a single vehicle (``--speed-m-s``, required); none with traffic, whose file gives them."""
    if scenario.traffic is not None:
        if args.speed_m_s is not None:
            raise InputError(f"--speed-m-s: the scenario's traffic gives every vehicle's speed "
                             f"({len(scenario.traffic)} vehicles); leave it out")
        return [entry.speed_m_s for entry in scenario.traffic]
    if args.speed_m_s is None:
        raise InputError("--speed-m-s: required for a scenario with one vehicle")
    return [args.speed_m_s]


def traffic_label(scenario: Scenario, speeds: list[float]) -> str:
    """``V = 20 m/s`` for one vehicle, or each traffic vehicle's name, speed and direction."""
    if scenario.traffic is None:
        return f"V = {speeds[0]:g} m/s"
    return f"traffic of {len(scenario.traffic)} vehicles (" + ", ".join(
        f"{entry.name} {entry.speed_m_s:g} m/s {entry.direction}" for entry in scenario.traffic) + ")"


def print_points(points: list[dict]) -> None:
    """The per-point table of vbi simulate and vbi run (:func:`vbi.measurement.points_table`)."""
    from vbi.measurement import points_table

    for line in points_table(points):
        print(line)


def warn_contact_loss(tyre: str, time_s: float) -> None:
    """The warning that a tyre's load turns upward, where the linear model stops being physical."""
    print(f"vbi: warning: tyre {tyre} leaves the road at t = {time_s:.3f} s (its load turns upward); the linear "
          "model cannot represent contact loss, so the results after that are not physical", file=sys.stderr)


def warn_lane_conflicts(model, source: str) -> None:
    """One warning line per pair of traffic vehicles in one lane at once (:func:`vbi.coupling.lane_conflicts`)."""
    from vbi.coupling import lane_conflicts

    for conflict in lane_conflicts(model):
        print(f"vbi: warning: {source}: {conflict}", file=sys.stderr)
