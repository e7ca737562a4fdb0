"""vbi run, vbi export and vbi bag repair: the ROS 2 node suite for one crossing and its MCAP logs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vbi.commands import crossing
from vbi.commands.outputs import output_folder
from vbi_common.errors import InputError
from vbi_common.scenario import with_overrides


def run_request(args: argparse.Namespace, vehicles: tuple[str, ...]):
    """The :class:`vbi.ros.run.RunRequest` of the command's options (an option left out: the node's default, the
    scenario's)."""
    from vbi.ros.run import RunRequest
    from vbi.ros.run_nodes import default

    return RunRequest(
        scenario=Path(args.scenario).resolve(), speed_m_s=args.speed_m_s, bag=Path(args.bag).resolve(),
        vehicles=vehicles, road=args.road or default("vehicle_node", "road"),
        seed=default("vehicle_node", "seed") if args.seed is None else args.seed,
        window_steps=default("bridge_node", "window_steps") if args.window_steps is None else args.window_steps,
        real_time_factor=args.real_time_factor, step_timeout_s=args.step_timeout_s,
        extra_parameters={
            "bridge_node": {"wait_for_subscribers": args.wait_for_subscribers, "low_latency": args.low_latency},
            "vehicle_node": {"low_latency": args.low_latency},
        },
    )


def _print_run_summary(scenario, speeds: list[float], vehicles, summaries: dict, wall_s: float, bag: Path) -> None:
    """The bridge node's statistics and points, each vehicle's contact loss, the recorder's count and drops."""
    bridge, recorder = summaries.get("bridge_node", {}), summaries.get("recorder_node", {})
    statistics = bridge.get("statistics", {})
    print(
        f"{scenario.name}: {crossing.traffic_label(scenario, speeds)}, run {bridge.get('run_id')}, "
        f"{statistics.get('windows')} window(s), {statistics.get('iterations')} iterations, residual "
        f"{statistics.get('residual', 0):.2e}, wall time {wall_s:.1f} s"
    )
    crossing.print_points(bridge.get("points", []))
    dropped = dict(bridge.get("dropped", {}))
    for name in vehicles:
        vehicle = summaries.get(f"vehicle_node/{name}", {})
        if vehicle.get("contact_loss"):
            tyre = vehicle["contact_loss"]["tyre"]
            crossing.warn_contact_loss(tyre if scenario.traffic is None else f"{name}/{tyre}",
                              vehicle["contact_loss"]["time_s"])
        dropped.update({f"vehicle {name} {k}": v for k, v in vehicle.get("dropped", {}).items()})
    print(f"recorded {recorder.get('messages', 0)} messages on {len(recorder.get('per_topic', {}))} topics "
          f"to {bag}"
          + (f"; dropped lockstep messages: {dropped}" if dropped else ""))


def command_run(args: argparse.Namespace) -> int:
    """vbi run: bridge, vehicle and recorder nodes as separate processes for one crossing."""
    from vbi.preflight import checked_crossing_model
    from vbi.ros.run import RunFailure, run_suite, validate
    from vbi_common.node_parameters import check_suite_points

    scenario = crossing.scenario_for_run(args)
    speeds = crossing.run_speeds(scenario, args)
    if args.window_steps is not None:
        scenario = with_overrides(scenario, solver={"window_steps": args.window_steps})
    vehicles = tuple(entry.name for entry in scenario.vehicles(speeds[0]))
    request = run_request(args, vehicles)
    validate(request)
    check_suite_points(len(scenario.sensor_points), args.scenario)
    crossing.warn_lane_conflicts(checked_crossing_model(scenario, args.scenario, speeds), args.scenario)
    try:
        summaries, wall_s = run_suite(request)
    except RunFailure as failure:
        print(f"vbi: error: {failure}", file=sys.stderr)
        print(f"vbi: {failure.log_note}", file=sys.stderr)
        return failure.exit_code
    _print_run_summary(scenario, speeds, vehicles, summaries, wall_s, request.bag)
    return 0


def command_export(args: argparse.Namespace) -> int:
    """vbi export: every stream of an MCAP log as CSV and one NPZ; channels it cannot decode are named."""
    from vbi.ros.export import export_log

    out_dir = output_folder(args.out)
    result = export_log(args.bag, out_dir)
    for topic, reason in sorted(result.skipped.items()):
        print(f"vbi: skipped {topic} ({reason})", file=sys.stderr)
    print(f"exported {len(result.counts)} streams ({sum(result.counts.values())} samples) to {out_dir}/ "
          "(CSV per stream, streams.npz, metadata.json: scenario, run, software, modal ground truth)")
    return 0


def command_bag_repair(args: argparse.Namespace) -> int:
    """vbi bag repair: a valid MCAP from a truncated one (a killed recorder)."""
    from vbi.ros.mcap_log import repair
    from vbi_common.files import atomic_output, check_output_folder

    source, target = Path(args.input), Path(args.output)
    if not source.is_file():
        raise InputError(f"{source}: no such file")
    if target.suffix != ".mcap":
        raise InputError(f"OUT: must be a .mcap path, got {str(target)!r}")
    if target.is_dir():
        raise InputError(f"OUT: {str(target)!r} is a directory")
    if target.resolve() == source.resolve():
        raise InputError("OUT must differ from IN")
    check_output_folder(target.parent, "OUT")
    with atomic_output(target) as temporary:
        counts = repair(source, temporary)
    print(f"{target}: {sum(counts.values())} messages on {len(counts)} channels recovered from {source}")
    return 0
