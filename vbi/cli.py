"""The ``vbi`` command: the paper's analyses from a scenario file.

Every subcommand takes a scenario YAML (see ``msg_config/paper_three_span.yaml``). Invalid input ends with
one line ``vbi: error: ...`` on stderr and exit status 2; nothing is written. This module is the parser table
and the entry point; each command is in :mod:`vbi.commands`.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

from vbi.commands.arguments import (
    MAX_SUBSCRIBERS,
    add_execution_options,
    add_store_options,
    int_in,
    positive,
    seed,
    speed,
    terms,
    window_steps,
)
from vbi.commands.campaign import command_campaign
from vbi.commands.dataset import command_dataset
from vbi.commands.modes import command_modes, command_vehicle_modes
from vbi.commands.monitor import command_monitor
from vbi.commands.road import command_road
from vbi.commands.ros_tools import command_bag_repair, command_export, command_run
from vbi.commands.simulate import command_simulate
from vbi_common.choices import BRIDGE_MODEL, GENERATED_ROAD_SURFACES, ROAD_CLASS, VEHICLE_DAMPING_SCALE
from vbi_common.errors import VbiError


def _command(commands, name: str, handler, summary: str, description: str,
             scenario: str | None = "scenario YAML file") -> argparse.ArgumentParser:
    """One command of the table: its parser, run by ``handler``, with the scenario file it reads first (help
    ``scenario``; None: it reads none)."""
    command = commands.add_parser(name, help=summary, description=description)
    command.set_defaults(handler=handler)
    if scenario is not None:
        command.add_argument("scenario", help=scenario)
    return command


def _add_crossing_options(command: argparse.ArgumentParser, window_help: str) -> None:
    """--speed-m-s, --road, --seed and --window-steps of the commands that run one crossing (simulate, run)."""
    command.add_argument("--speed-m-s", type=speed, help="vehicle speed V [m/s] (one vehicle; a traffic scenario "
                         "gives its own)")
    command.add_argument("--road", choices=GENERATED_ROAD_SURFACES, help="road surface (default: the scenario's)")
    command.add_argument("--seed", type=seed, help="road profile seed (default: the scenario's)")
    command.add_argument("--window-steps", type=window_steps, help=window_help)


def build_parser() -> argparse.ArgumentParser:
    """The table of commands: one block a command, its options and the function that runs it."""
    parser = argparse.ArgumentParser(
        prog="vbi",
        description="Vehicle–bridge interaction after Marchesiello et al. (1999): multi-span plate bridge, "
        "seven-DOF vehicle, rough road, iterative coupling.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    modes = _command(
        commands, "modes", command_modes,
        "natural frequencies, damping ratios and mode kinds of the bridge (Table 1)",
        "Rayleigh–Ritz modes of the N-span plate (eqs 10-14) or the exact continuous-beam modes.",
        scenario="scenario YAML file, e.g. msg_config/paper_three_span.yaml",
    )
    modes.add_argument("--terms", type=terms, help="Rayleigh–Ritz terms IxJ of eq 12 (default: the scenario's)")
    modes.add_argument("--model", choices=BRIDGE_MODEL.choices, default=BRIDGE_MODEL.default,
                       help=f"bridge model (default {BRIDGE_MODEL.default})")
    modes.add_argument("--json", action="store_true", help="print JSON instead of a table")
    modes.add_argument("--baseline", metavar="HEALTHY.yaml",
                       help="pair each mode with this scenario's by MAC (dense grid and sensor points); report the "
                       "frequency change and MAC per mode")
    modes.add_argument("--plot", metavar="FILE.png", help="draw the first eight mode shapes (Figure 7) and the "
                       "damage regions")

    vehicle_modes = _command(
        commands, "vehicle-modes", command_vehicle_modes,
        "natural frequencies and damping ratios of the vehicle (Table 2)",
        "Complex modal analysis of the scenario's vehicle on a rigid road: frequency |lambda|/2pi, "
        "damping ratio -Re(lambda)/|lambda|, each mode named by its dominant DOF.",
    )
    vehicle_modes.add_argument("--json", action="store_true", help="print JSON instead of a table")

    road = _command(
        commands, "road", command_road,
        "generate a rough road (left and right tracks) to CSV",
        "Gaussian roughness with the PSD of eq 16 on two tracks a trackwidth apart with the isotropic "
        "coherence of eqs 18-19. Writes columns x_m,left_m,right_m; for a traffic scenario, x_m and one column "
        "y_<y>_m per wheel line of its vehicles (one surface, as a traffic run reads it).",
        scenario="scenario YAML file (road section, vehicle trackwidth)",
    )
    road.add_argument("--length-m", type=positive("length"), required=True, help="profile length [m]")
    road.add_argument("--seed", type=seed, help="road profile seed (default: the scenario's)")
    road.add_argument("--out", required=True, metavar="FILE.csv", help="output CSV")
    road.add_argument(
        "--class", dest="road_class", choices=ROAD_CLASS.choices,
        help="roughness class: the paper's (§2.4) or ISO 8608 A-H (default: the scenario's)",
    )
    road.add_argument("--plot", metavar="FILE.png", help="profiles, PSD vs eq 16 and coherence vs eq 19")

    simulate = _command(
        commands, "simulate", command_simulate,
        "one crossing: deflections, tyre loads and the amplification factor per point",
        "The coupled vehicle-bridge solution by the iterative procedure of Figure 4, window by window.",
    )
    _add_crossing_options(simulate, "coupling window W in steps (1 = step by step; default: the scenario's, "
                          "0 = whole crossing)")
    simulate.add_argument("--model", choices=BRIDGE_MODEL.choices, default=BRIDGE_MODEL.default,
                          help=f"bridge model (default {BRIDGE_MODEL.default})")
    simulate.add_argument("--point", type=int, default=2, help="sensor point for --plot (default %(default)s)")
    simulate.add_argument("--json", action="store_true", help="print JSON instead of a table")
    simulate.add_argument("--plot", metavar="FILE.png", help="time histories and mode contributions (Figure 11)")

    campaign = _command(
        commands, "campaign", command_campaign,
        "AF against speed over many road profiles (Figures 8-10, 15-17)",
        "Every (profile, speed) crossing, at most 1,000,000, on a local Dask cluster of --workers "
        "processes (in one process below 300 crossings, or with --workers 1) or on the Dask cluster at --scheduler; "
        "writes DIR/af.csv (as the "
        "crossings finish), DIR/summary.json (min/mean/max/std per speed and point) and plots. Ctrl-C keeps the "
        "finished crossings in af.csv and summary.json and exits 130.",
    )
    campaign.add_argument("--speeds-m-s", default="10:45:1.25",
                          help="start:stop:step (stop included) or a,b,c; at most 10,000 speeds")
    campaign.add_argument("--road", choices=GENERATED_ROAD_SURFACES, help="road surface (default: the scenario's)")
    campaign.add_argument("--profiles", type=int, default=20,
                          help="road profiles on a rough road (default %(default)s)")
    campaign.add_argument("--seed", type=seed, help="seed of the first profile (default: the scenario's)")
    campaign.add_argument("--vehicle-damping-scale", type=float, default=VEHICLE_DAMPING_SCALE.default,
                          help=f"{VEHICLE_DAMPING_SCALE.description} (Figure 15(c) uses 0.1)")
    campaign.add_argument("--out", required=True, metavar="DIR", help="output folder")
    add_execution_options(campaign, "(default: this machine's cores)", "the cores, one process below 300 crossings")
    campaign.add_argument("--quiet", action="store_true", help="no progress bar")

    dataset = _command(
        commands, "dataset", command_dataset,
        "a study's labelled crossings (states, speeds, road profiles) to one Zarr store, on Dask",
        "Every crossing of STUDY.yaml (docs/datasets.md): each sensor point's displacement, velocity "
        "and acceleration, the tyre loads, the deck under each tyre and the vehicle's accelerations at the "
        "scenario's sample rate, with labels and each state's modal ground truth, into one Zarr v3 store that "
        "xarray.open_zarr opens. Runs on a local Dask cluster of --workers processes, or on the Dask cluster at "
        "--scheduler. Ctrl-C keeps what completed and exits 130; --resume finishes it. Exit 1 if a crossing "
        "failed (the store's `error` names why).",
        scenario=None,
    )
    dataset.add_argument("study", metavar="STUDY.yaml", help="study file (scenario, seed, crossings, factors)")
    add_store_options(dataset, "study", "blocks")

    monitor = _command(
        commands, "monitor", command_monitor,
        "a timeline of traffic, ambient vibration, temperature and damage to one continuous Zarr store, on Dask",
        "TIMELINE.yaml (docs/monitoring.md): hours of a bridge under traffic flow (Poisson arrivals per lane) and "
        "scheduled vehicles, an ambient load, a daily temperature cycle and damage events, solved record by record "
        "(the records in parallel, joined without a seam) into one Zarr v3 store: every sensor point's "
        "displacement, velocity and acceleration over time, with the ground truth of every vehicle (its static "
        "axle loads), every state interval (its temperature and modes) and every event. Runs on a local Dask "
        "cluster of --workers processes, or on the Dask cluster at --scheduler. Ctrl-C keeps the records "
        "completed and exits 130; --resume finishes it. Exit 1 if a record failed (the store's record_error).",
        scenario=None,
    )
    monitor.add_argument("timeline", metavar="TIMELINE.yaml", help="timeline file (scenario, seed, duration_s, "
                         "record_s, vehicles, traffic_flow, scheduled, ambient, temperature, events)")
    add_store_options(monitor, "timeline", "records")

    from vbi.ros.run_nodes import default, run_node

    run = _command(
        commands, "run", command_run,
        "the ROS 2 node suite for one crossing, recorded to MCAP",
        "Starts recorder_node, bridge_node and vehicle_node as separate processes (own ROS domain, "
        "LOCALHOST discovery unless set), waits for the crossing, stops them and prints the summary.",
    )
    _add_crossing_options(run, "coupling window W (default: the scenario's)")
    run.add_argument("--no-low-latency", dest="low_latency", action="store_false",
                     help="do not hold the CPU wake-up latency request (/dev/cpu_dma_latency) while running")
    run.add_argument("--bag", required=True, metavar="FILE.mcap", help="MCAP log to write, e.g. bags/run.mcap")
    run.add_argument("--real-time-factor", type=float, default=default("vehicle_node", "real_time_factor"),
                     help="0: as fast as possible; 1: wall-clock pace")
    run.add_argument("--step-timeout-s", type=positive("timeout"), default=default("bridge_node", "step_timeout_s"),
                     help="lost-peer timeout (default %(default)g s)")
    run.add_argument("--wait-for-subscribers", type=int_in(1, MAX_SUBSCRIBERS),
                     default=run_node("bridge_node").fixed["wait_for_subscribers"], metavar="N",
                     help="start when every sensor topic has N subscribers (1: the recorder; more for live "
                     "subscribers of your own)")

    export = _command(
        commands, "export", command_export,
        "an MCAP log's streams as CSV (time, value) and one NPZ",
        "For SHM tools that do not read MCAP: one CSV per stream and DIR/streams.npz.",
        scenario=None,
    )
    export.add_argument("bag", help="MCAP log")
    export.add_argument("--out", required=True, metavar="DIR", help="output folder")

    bag = commands.add_parser("bag", help="MCAP log tools", description="MCAP log tools.")
    bag_commands = bag.add_subparsers(dest="bag_command", required=True, metavar="ACTION")
    repair = _command(
        bag_commands, "repair", command_bag_repair,
        "recover a truncated MCAP (killed recorder)",
        "Copies every complete chunk of a truncated MCAP into a valid one with a summary.",
        scenario=None,
    )
    repair.add_argument("input", metavar="IN", help="truncated MCAP file")
    repair.add_argument("output", metavar="OUT", help="repaired MCAP file to write")
    return parser


def main(argv: list[str] | None = None) -> int:
    from vbi_common.threads import single_threaded_blas

    parser = build_parser()
    args = parser.parse_args(argv)
    _blas_limit = single_threaded_blas()  # noqa: F841 (kept alive for the whole command)
    try:
        status = args.handler(args)
        sys.stdout.flush()
        return status
    except VbiError as error:
        print(f"vbi: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vbi: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader left (vbi ... | head): end quietly with the status of death by SIGPIPE
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE


if __name__ == "__main__":
    sys.exit(main())
