"""The ``vbi`` command: the paper's analyses from a scenario file.

Every subcommand takes a scenario YAML (see ``msg_config/paper_three_span.yaml``). Invalid input ends with
one line ``vbi: error: ...`` on stderr and exit status 2; nothing is written.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import signal
import sys
from pathlib import Path

from vbi_common.choices import BRIDGE_MODEL, ROAD_CLASS, VEHICLE_DAMPING_SCALE
from vbi_common.errors import InputError, VbiError
from vbi_common.node_parameters import NODE_PARAMETERS
from vbi_common.scenario import SINGLE_VEHICLE_NAME, Scenario, load_scenario, with_overrides
from vbi_common.scenario_limits import MAX_SEED

if multiprocessing.current_process().name != "MainProcess":
    # a process this command spawned (a local Dask cluster's worker runs the command's main module first, named by
    # multiprocessing): a Ctrl-C at the terminal reaches the whole process group, and it is the command's to handle
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _terms(text: str) -> tuple[int, int]:
    try:
        longitudinal, transverse = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must look like 9x5 (longitudinal x transverse terms), got {text!r}") from None
    return longitudinal, transverse


def _output_path(text: str, suffix: str, option: str = "--plot") -> Path:
    from vbi_common.files import check_output_file

    return check_output_file(text, suffix, option)


def _scenario_with_terms(args: argparse.Namespace, path: str | None = None) -> Scenario:
    scenario = load_scenario(path or args.scenario)
    if args.terms is None:
        return scenario
    longitudinal, transverse = args.terms
    modes = min(scenario.bridge.modal_basis.modes, longitudinal * transverse)
    return with_overrides(
        scenario,
        **{
            "bridge.modal_basis": {
                "longitudinal_terms": longitudinal,
                "transverse_terms": transverse,
                "modes": modes,
            }
        },
    )


def command_modes(args: argparse.Namespace) -> int:
    """vbi modes: natural frequencies, damping ratios and kinds of the deck (Table 1, Figure 7)."""
    import numpy as np

    from vbi.preflight import checked_modal_model

    plot_path = _output_path(args.plot, ".png") if args.plot else None
    scenario = _scenario_with_terms(args)
    model = checked_modal_model(scenario, args.scenario, args.model)
    pairing = None
    if args.baseline:
        from bridge_sim.modal import POINT_VISIBILITY, pair_modes
        from vbi.ground_truth import baseline_differences
        from vbi_common.errors import ScenarioError

        baseline_scenario = _scenario_with_terms(args, args.baseline)
        refused, noted = baseline_differences(scenario, baseline_scenario)
        if refused:
            raise ScenarioError(f"{args.baseline}: the baseline is another deck (scenario against baseline): "
                                f"{'; '.join(refused)}; --baseline compares states (damage, temperature) of one deck")
        if noted:
            print(f"vbi: note: the baseline differs also in (scenario against baseline) {'; '.join(noted)}: part of "
                  "each frequency change is theirs", file=sys.stderr)
        baseline = checked_modal_model(baseline_scenario, args.baseline, args.model)
        points = scenario.sensor_points
        pairing = pair_modes(model, baseline, [p.x_m for p in points], [p.y_m for p in points])
        paired = pairing.baseline_index >= 0
    frequencies = model.modal_frequencies_hz.tolist()
    ratios = model.damping_ratios.tolist()
    if args.json:
        result = {"frequencies_hz": frequencies, "damping_ratios": ratios, "kinds": list(model.kinds)}
        if pairing is not None:
            def listed(values):
                return [None if np.isnan(value) else float(value) for value in values]

            result["baseline"] = {
                "mode": [int(i) + 1 if i >= 0 else None for i in pairing.baseline_index],
                "frequencies_hz": listed(np.where(paired, baseline.modal_frequencies_hz[pairing.baseline_index],
                                                  np.nan)),
                "frequency_change_percent": listed(100.0 * pairing.frequency_change),
                "mac_grid": listed(pairing.mac_grid), "mac_points": listed(pairing.mac_points),
            }
        print(json.dumps(result))
    elif pairing is not None:
        print(f"{scenario.name} against {baseline_scenario.name} ({args.baseline}), modes paired one-to-one by MAC on "
              "a dense grid")
        print(f"{'mode':>4}  {'frequency_hz':>12}  {'damping_ratio':>13}  {'kind':<9}  {'baseline':>8}  "
              f"{'baseline_hz':>11}  {'change_%':>8}  {'MAC_grid':>8}  {'MAC_points':>10}")
        def cell(value, width: int, digits: int) -> str:
            return f"{'-':>{width}}" if np.isnan(value) else f"{value:>{width}.{digits}f}"

        for index, (frequency, ratio, kind) in enumerate(zip(frequencies, ratios, model.kinds)):
            other = pairing.baseline_index[index]
            print(f"{index + 1:>4}  {frequency:>12.3f}  {ratio:>13.4f}  {kind:<9}  "
                  f"{other + 1 if other >= 0 else '-':>8}  "
                  f"{cell(baseline.modal_frequencies_hz[other] if other >= 0 else np.nan, 11, 3)}  "
                  f"{cell(100 * pairing.frequency_change[index], 8, 3)}  {cell(pairing.mac_grid[index], 8, 4)}  "
                  f"{cell(pairing.mac_points[index], 10, 4)}")
        if np.isnan(pairing.mac_points[paired]).any():
            print(f"MAC_points -: the sensor points lie on the mode's nodal lines (its RMS there below "
                  f"{POINT_VISIBILITY:g} of its RMS on the grid), where a MAC is a ratio of round-off")
    else:
        basis = scenario.bridge.modal_basis
        label = (
            f"plate, {basis.longitudinal_terms} x {basis.transverse_terms} terms (eq 12)"
            if args.model == "plate"
            else "continuous beam on rigid supports"
        )
        print(f"{scenario.name}: {label}")
        print(f"{'mode':>4}  {'frequency_hz':>12}  {'damping_ratio':>13}  kind")
        for index, (frequency, ratio, kind) in enumerate(zip(frequencies, ratios, model.kinds), start=1):
            print(f"{index:>4}  {frequency:>12.3f}  {ratio:>13.4f}  {kind}")
    if plot_path:
        from vbi.plots import plot_mode_shapes

        plot_mode_shapes(model, plot_path, title=scenario.name, regions=scenario.bridge.damage)
        if not args.json:
            print(f"mode shapes plotted to {plot_path}")
    return 0


def command_vehicle_modes(args: argparse.Namespace) -> int:
    """vbi vehicle-modes: complex modes of the vehicle on a rigid road (Table 2)."""
    from vehicle_sim.models import vehicle_from_config

    scenario = load_scenario(args.scenario)
    configs = {SINGLE_VEHICLE_NAME: scenario.vehicle} if scenario.traffic is None else \
        {entry.name: entry.vehicle for entry in scenario.traffic}
    vehicles = {name: vehicle_from_config(config) for name, config in configs.items()}
    if args.json:
        tables = {name: [{"name": m.name, "frequency_hz": float(m.frequency_hz),
                          "damping_ratio": float(m.damping_ratio)} for m in vehicle.modal_analysis()]
                  for name, vehicle in vehicles.items()}
        print(json.dumps(tables[SINGLE_VEHICLE_NAME] if scenario.traffic is None else tables))
        return 0
    for name, vehicle in vehicles.items():
        traffic = "" if scenario.traffic is None else f" {name}:"
        print(f"{scenario.name}:{traffic} {vehicle.name} vehicle, {vehicle.dof_count} DOF, {vehicle.state_size} "
              "state equations")
        print(f"{'':>2}  {'mode':<20}  {'frequency_hz':>12}  {'damping_ratio':>13}")
        for index, mode in enumerate(vehicle.modal_analysis(), start=1):
            print(f"{index:>2}  {mode.name:<20}  {mode.frequency_hz:>12.3f}  {mode.damping_ratio:>13.3f}")
        loads = ", ".join(f"{tyre.name} {load / 1e3:.2f}" for tyre, load in zip(vehicle.tyres,
                                                                              vehicle.static_tyre_loads_n))
        print(f"static tyre loads [kN]: {loads} (total {vehicle.total_weight_n / 1e3:.2f})")
    return 0


def _traffic_wheel_lines_m(scenario: Scenario):
    """The deck y of every wheel line of a traffic scenario's vehicles, from the largest down (as the surface of
    a traffic run is read, :func:`vehicle_sim.crossing.traffic_surface`)."""
    import numpy as np

    from vbi_common.crossing import vehicle_motion
    from vehicle_sim.models import vehicle_from_config

    lines = []
    for entry in scenario.traffic:
        vehicle = vehicle_from_config(entry.vehicle)
        lines.append(vehicle_motion(scenario, entry, vehicle.tyre_x_offsets_m, vehicle.tyre_y_offsets_m).tyre_y_m)
    return np.unique(np.concatenate(lines))[::-1]


def _write_surface_csv(surface, path: Path) -> None:
    """Columns x_m and one per wheel line, y_<y>_m (elevation in m, up); written atomically."""
    import csv

    from vbi_common.files import atomic_output

    with atomic_output(path) as temporary, open(temporary, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["x_m", *(f"y_{y:g}_m" for y in surface.lines_y_m)])
        writer.writerows([f"{x:.9g}", *(f"{z:.9g}" for z in column)]
                         for x, column in zip(surface.x_m, surface.elevation_m.T))


def _positive(name: str, limits: tuple[float, float] | None = None, unit: str = ""):
    """A parser of a positive finite number, or of one within ``limits`` (inclusive) if given."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
        if limits is None and not (value > 0 and value < float("inf")):
            raise argparse.ArgumentTypeError(f"must be positive and finite, got {text!r}")
        if limits is not None and not limits[0] <= value <= limits[1]:
            raise argparse.ArgumentTypeError(f"must be {limits[0]:g} to {limits[1]:g}{unit}, got {text!r}")
        return value

    parse.__name__ = name
    return parse


def _int_in(low: int, high: int):
    def parse(text: str) -> int:
        value = _non_negative_int(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be {low} to {high}, got {value}")
        return value

    parse.__name__ = f"integer {low}-{high}"
    return parse


def _positive_int(text: str) -> int:
    value = _non_negative_int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _seed(text: str) -> int:
    value = _non_negative_int(text)
    if value > MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be 0 to {MAX_SEED}, got {value}")
    return value


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def command_road(args: argparse.Namespace) -> int:
    """vbi road: a seeded rough-road profile pair (eqs 16, 18-19) to CSV, with an optional check plot."""
    from vehicle_sim.road import (
        MIN_WELCH_SEGMENT_SAMPLES,
        estimate_spectra,
        generate_profile,
        isotropic_coherence,
        profile_csv_station_count,
        roughness_coefficient,
        roughness_psd,
    )

    out_path = _output_path(args.out, ".csv", "--out")
    plot_path = _output_path(args.plot, ".png") if args.plot else None
    scenario = load_scenario(args.scenario)
    changes = {"surface": "rough"}
    if args.road_class:
        changes["roughness_class"] = args.road_class
        changes["roughness_coefficient_m_cycle"] = None
    scenario = with_overrides(scenario, road=changes)
    road = scenario.road
    profile_csv_station_count(args.length_m, road.sample_spacing_m, "--length-m")
    shortest_segment_m = MIN_WELCH_SEGMENT_SAMPLES * road.sample_spacing_m
    segment_m = min(max(80.0, shortest_segment_m), args.length_m / 4)
    if plot_path and args.length_m < 4 * shortest_segment_m:
        raise InputError(
            f"--length-m: {args.length_m:g} m is too short for --plot, whose Welch estimate takes segments of a "
            f"quarter of the length holding at least {MIN_WELCH_SEGMENT_SAMPLES} stations {road.sample_spacing_m:g} m "
            f"apart; must be at least {4 * shortest_segment_m:g} m"
        )
    if scenario.traffic is not None:
        if plot_path:
            raise InputError(f"--plot: shows one vehicle's two tracks; {args.scenario} has a traffic of "
                             f"{len(scenario.traffic)} vehicles (write its wheel lines with --out only)")
        from vehicle_sim.road import generate_surface

        surface = generate_surface(road, args.length_m, _traffic_wheel_lines_m(scenario), seed=args.seed)
        _write_surface_csv(surface, out_path)
        rms = ", ".join(f"{1e3 * line.std():.2f}" for line in surface.elevation_m)
        print(f"{out_path}: {surface.x_m.size} stations every {road.sample_spacing_m:g} m, class "
              f"{road.roughness_class} (a = {roughness_coefficient(road):.3g}), the traffic's {surface.line_count} "
              f"wheel lines at y = {', '.join(f'{y:g}' for y in surface.lines_y_m)} m, rms {rms} mm")
        return 0
    track_width = scenario.vehicle.track_width_m
    profile = generate_profile(road, args.length_m, track_width, seed=args.seed)
    coefficient = roughness_coefficient(road)
    if plot_path:
        from vbi.plots import plot_road

        spectra = estimate_spectra([profile], segment_m=segment_m)
        plot_road(
            profile,
            spectra,
            lambda gamma: roughness_psd(gamma, coefficient, road.cutoff_low_cycles_m, road.cutoff_high_cycles_m),
            lambda gamma: isotropic_coherence(gamma, track_width),
            track_width,
            (road.cutoff_low_cycles_m, road.cutoff_high_cycles_m),
            plot_path,
            title=f"{scenario.name}: road class {road.roughness_class}, a = {coefficient:.3g}, seed {args.seed}",
        )
    profile.write_csv(out_path)
    print(
        f"{out_path}: {profile.x_m.size} stations every {road.sample_spacing_m:g} m, class {road.roughness_class} "
        f"(a = {coefficient:.3g}), trackwidth {track_width:g} m, rms left {1e3 * profile.left_m.std():.2f} mm, "
        f"right {1e3 * profile.right_m.std():.2f} mm"
    )
    if plot_path:
        print(f"check plot: {plot_path}")
    return 0


#: The coupling window W in steps: 1 = step by step, 0 = the whole crossing in one window.
_window_steps = _non_negative_int
_SPEED = NODE_PARAMETERS["vehicle_node"]["speed_m_s"]
_speed = _positive("speed", (_SPEED.low, _SPEED.high), " m/s")


def _scenario_for_run(args: argparse.Namespace) -> Scenario:
    scenario = load_scenario(args.scenario)
    road = {}
    if args.road:
        road["surface"] = args.road
    if args.seed is not None:
        road["seed"] = args.seed
    return with_overrides(scenario, road=road) if road else scenario


def _print_points(points: list[dict]) -> None:
    """The per-point table of vbi simulate and vbi run: static and dynamic maxima (mm, downwards) and AF."""
    print(f"{'point':>5}  {'x_m':>7}  {'y_m':>6}  {'static_mm':>9}  {'dynamic_mm':>10}  {'AF':>7}")
    for point in points:
        print(
            f"{point['id']:>5}  {point['x_m']:>7.2f}  {point['y_m']:>6.2f}  "
            f"{1e3 * point['max_static_deflection_m']:>9.4f}  "
            f"{1e3 * point['max_dynamic_deflection_m']:>10.4f}  {point['amplification_factor']:>7.4f}"
        )


def _warn_contact_loss(tyre: str, time_s: float) -> None:
    print(f"vbi: warning: tyre {tyre} leaves the road at t = {time_s:.3f} s (its load turns upward); the linear "
          "model cannot represent contact loss, so the results after that are not physical", file=sys.stderr)


def _run_speeds(scenario: Scenario, args: argparse.Namespace) -> list[float]:
    """The speed of a single vehicle (``--speed-m-s``, required); none with traffic, whose file gives them."""
    if scenario.traffic is not None:
        if args.speed_m_s is not None:
            raise InputError(f"--speed-m-s: the scenario's traffic gives every vehicle's speed "
                             f"({len(scenario.traffic)} vehicles); leave it out")
        return [entry.speed_m_s for entry in scenario.traffic]
    if args.speed_m_s is None:
        raise InputError("--speed-m-s: required for a scenario with one vehicle")
    return [args.speed_m_s]


def _traffic_label(scenario: Scenario, speeds: list[float]) -> str:
    if scenario.traffic is None:
        return f"V = {speeds[0]:g} m/s"
    return f"traffic of {len(scenario.traffic)} vehicles (" + ", ".join(
        f"{entry.name} {entry.speed_m_s:g} m/s {entry.direction}" for entry in scenario.traffic) + ")"


def _warn_lane_conflicts(model, source: str) -> None:
    """One warning line per pair of traffic vehicles in one lane at once (:func:`vbi.coupling.lane_conflicts`)."""
    from vbi.coupling import lane_conflicts

    for conflict in lane_conflicts(model):
        print(f"vbi: warning: {source}: {conflict}", file=sys.stderr)


def command_simulate(args: argparse.Namespace) -> int:
    """vbi simulate: one crossing by the iterative procedure of Figure 4; AF per point."""
    from bridge_sim.response import static_deflection_history
    from vbi.coupling import solve_crossings, solve_traffic
    from vbi.measurement import simulate_summary
    from vbi.preflight import checked_crossing_model

    plot_path = _output_path(args.plot, ".png") if args.plot else None
    scenario = _scenario_for_run(args)
    speeds = _run_speeds(scenario, args)
    model = checked_crossing_model(scenario, args.scenario, speeds, args.model)
    _warn_lane_conflicts(model, args.scenario)
    ids = [point.id for point in model.points]
    if args.point not in ids:
        raise InputError(f"--point: must be one of the sensor points {ids}, got {args.point}")
    if scenario.traffic is None:
        (result,) = solve_crossings(model, speeds, window_steps=args.window_steps)
    else:
        (result,) = solve_traffic(model, window_steps=args.window_steps)
    summary = simulate_summary(result)
    if result.contact_loss is not None:
        _warn_contact_loss(*result.contact_loss)
    if args.json:
        print(json.dumps(summary))
    else:
        road = scenario.road.surface + (f" (seed {scenario.road.seed})" if scenario.road.surface == "rough" else "")
        print(
            f"{scenario.name}: {_traffic_label(scenario, speeds)}, {road} road, {result.windows} window(s), "
            f"{result.iterations} iterations, residual {result.residual:.2e}"
        )
        _print_points(summary["points"])
    if plot_path:
        from vbi.plots import plot_time_history

        index = ids.index(args.point)
        import numpy as np

        static = static_deflection_history(
            model.modal_model, model.point_shapes[index : index + 1], result.tyre_x_m, model.tyre_y_m,
            np.concatenate([vehicle.static_tyre_loads_n for vehicle in model.vehicles]),
        )[:, 0]
        plot_time_history(
            result.times_s, result.point_response().displacement_m[:, index], static,
            result.mode_contributions(index), args.point, _traffic_label(scenario, speeds), plot_path,
            title=scenario.name,
        )
        if not args.json:
            print(f"time histories plotted to {plot_path}")
    return 0


def command_campaign(args: argparse.Namespace) -> int:
    """vbi campaign: AF for every (profile, speed), statistics and plots (Figures 8-10, 15-17). Ctrl-C keeps the
    finished crossings (af.csv, summary.json) and exits 130."""
    from vbi.execution import check_scheduler_address
    from vbi.preflight import checked_crossing_model
    from vbi.studies import campaign_seeds, parse_speed_range, plot_workers, run_campaign, write_campaign
    from vbi_common.files import check_output_folder

    scheduler = check_scheduler_address(args.scheduler) if args.scheduler is not None else None
    speeds = parse_speed_range(args.speeds_m_s)
    if not args.out:
        raise InputError("--out: must name a folder, got ''")
    out_dir = Path(args.out)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out: {args.out!r} exists and is not a directory")
    check_output_folder(out_dir if out_dir.is_dir() else out_dir.parent, "--out")
    VEHICLE_DAMPING_SCALE.check(args.vehicle_damping_scale, "--vehicle-damping-scale")
    scenario = load_scenario(args.scenario)
    if scenario.traffic is not None:
        raise InputError(f"{args.scenario}: a campaign sweeps the speed of one vehicle (vehicle:); this scenario has a "
                         f"traffic: of {len(scenario.traffic)} vehicles at their own speeds (vbi simulate or vbi run "
                         "solves it)")
    road = args.road or scenario.road.surface
    if road == "csv":
        raise InputError("--road: a campaign needs smooth or rough roads (the scenario's road is a CSV profile)")
    seed = scenario.road.seed if args.seed is None else args.seed
    seeds = campaign_seeds(args.profiles, seed, road, speeds.size)
    checked_crossing_model(with_overrides(scenario, road={"surface": road}), args.scenario, speeds,
                           damping_scale=args.vehicle_damping_scale, speed_option="--speeds-m-s")
    if scheduler is not None and args.workers is not None:
        print(f"vbi: note: --workers {args.workers} ignored: the cluster at {scheduler} has its own workers",
              file=sys.stderr)
    with plot_workers() as plotters:
        result = run_campaign(scenario, speeds, args.profiles, seed, road, args.vehicle_damping_scale,
                              workers=None if scheduler else args.workers, progress=not args.quiet,
                              af_csv=out_dir / "af.csv", scheduler=scheduler,
                              scheduler_timeout_s=args.scheduler_timeout_s)
        written = write_campaign(result, out_dir, scenario.name, plotters)
    if result.contact_loss_crossings:
        print(f"vbi: warning: in {result.contact_loss_crossings} of {result.crossings} crossings a tyre leaves the "
              "road (its load turns upward); the linear model cannot represent contact loss, so their results are "
              "not physical (summary.json: contact_loss_crossings per speed)", file=sys.stderr)
    if not result.complete:
        print(f"vbi: interrupted after {result.crossings} of {len(seeds) * speeds.size} crossings, written to "
              f"{', '.join(str(path) for path in written)}", file=sys.stderr)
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


def command_dataset(args: argparse.Namespace) -> int:
    """vbi dataset: a study's labelled crossings to one Zarr store, on this machine's cores or a Dask cluster.
    Ctrl-C keeps what completed (resume with --resume) and exits 130."""
    from vbi.datasets import check_out, load_study, run_study
    from vbi.execution import check_scheduler_address

    check_out(args.out, args.resume)
    scheduler = check_scheduler_address(args.scheduler) if args.scheduler is not None else None
    study = load_study(args.study)
    if scheduler is not None and args.workers is not None:
        print(f"vbi: note: --workers {args.workers} ignored: the cluster at {scheduler} has its own workers",
              file=sys.stderr)
    result = run_study(study, args.out, scheduler=scheduler, workers=None if scheduler else args.workers,
                       resume=args.resume, progress=not args.quiet, scheduler_timeout_s=args.scheduler_timeout_s)
    for index, message in list(result.errors.items())[:5]:
        print(f"vbi: warning: crossing {index} failed: {message}", file=sys.stderr)
    if result.failed > 5:
        print(f"vbi: warning: {result.failed - 5} more crossings failed (the store's `error` names why)",
              file=sys.stderr)
    if result.interrupted:
        if not (result.path / "zarr.json").exists():
            print(f"vbi: interrupted before {result.path} was created; nothing written", file=sys.stderr)
        else:
            print(f"vbi: interrupted: {result.completed} of {result.crossings} crossings are in {result.path}; run "
                  "again with --resume to finish it", file=sys.stderr)
        return 130
    print(f"{result.path}: {result.completed} of {result.crossings} crossings done, {result.failed} failed"
          f"{f', {result.skipped_blocks} block(s) already complete' if result.skipped_blocks else ''}; "
          f"{result.solved} solved in {result.wall_s:.1f} s wall time ({result.crossings_per_s:.1f} crossings/s)")
    if result.missing:
        print(f"vbi: error: {result.missing} crossings of the blocks run were not written to {result.path} (neither "
              "completed nor failed); run again with --resume", file=sys.stderr)
        return 1
    return 0 if result.failed == 0 else 1


def command_run(args: argparse.Namespace) -> int:
    """vbi run: bridge, vehicle and recorder nodes as separate processes for one crossing."""
    from vbi.preflight import checked_crossing_model
    from vbi.ros.run import RunFailure, RunRequest, run_suite, validate
    from vbi_common.node_parameters import check_suite_points

    scenario = _scenario_for_run(args)
    speeds = _run_speeds(scenario, args)
    if args.window_steps is not None:
        scenario = with_overrides(scenario, solver={"window_steps": args.window_steps})
    vehicles = tuple(entry.name for entry in scenario.vehicles(speeds[0]))
    request = RunRequest(
        scenario=Path(args.scenario).resolve(), speed_m_s=args.speed_m_s, bag=Path(args.bag).resolve(),
        vehicles=vehicles, road=args.road or "scenario", seed=-1 if args.seed is None else args.seed,
        window_steps=-1 if args.window_steps is None else args.window_steps,
        real_time_factor=args.real_time_factor, step_timeout_s=args.step_timeout_s,
        extra_parameters={
            "bridge_node": {"wait_for_subscribers": args.wait_for_subscribers, "low_latency": args.low_latency},
            "vehicle_node": {"low_latency": args.low_latency},
        },
    )
    validate(request)
    check_suite_points(len(scenario.sensor_points), args.scenario)
    _warn_lane_conflicts(checked_crossing_model(scenario, args.scenario, speeds), args.scenario)
    try:
        summaries, wall_s = run_suite(request)
    except RunFailure as failure:
        print(f"vbi: error: {failure}", file=sys.stderr)
        print(f"vbi: {failure.log_note}", file=sys.stderr)
        return failure.exit_code
    bridge, recorder = summaries.get("bridge_node", {}), summaries.get("recorder_node", {})
    statistics = bridge.get("statistics", {})
    print(
        f"{scenario.name}: {_traffic_label(scenario, speeds)}, run {bridge.get('run_id')}, "
        f"{statistics.get('windows')} window(s), {statistics.get('iterations')} iterations, residual "
        f"{statistics.get('residual', 0):.2e}, wall time {wall_s:.1f} s"
    )
    _print_points(bridge.get("points", []))
    dropped = dict(bridge.get("dropped", {}))
    for name in vehicles:
        vehicle = summaries.get(f"vehicle_node/{name}", {})
        if vehicle.get("contact_loss"):
            tyre = vehicle["contact_loss"]["tyre"]
            _warn_contact_loss(tyre if scenario.traffic is None else f"{name}/{tyre}",
                               vehicle["contact_loss"]["time_s"])
        dropped.update({f"vehicle {name} {k}": v for k, v in vehicle.get("dropped", {}).items()})
    print(f"recorded {recorder.get('messages', 0)} messages on {len(recorder.get('per_topic', {}))} topics "
          f"to {request.bag}"
          + (f"; dropped lockstep messages: {dropped}" if dropped else ""))
    return 0


def command_export(args: argparse.Namespace) -> int:
    """vbi export: every stream of an MCAP log as CSV and one NPZ; channels it cannot decode are named."""
    from vbi.ros.export import export_log
    from vbi_common.files import check_output_folder

    if not args.out:
        raise InputError("--out: must name a folder, got ''")
    out_dir = Path(args.out)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out: {args.out!r} exists and is not a directory")
    check_output_folder(out_dir if out_dir.is_dir() else out_dir.parent, "--out")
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


def _add_execution_options(parser: argparse.ArgumentParser, scheduler_help: str, workers_default: str) -> None:
    """--scheduler, --scheduler-timeout-s and --workers of the commands on the execution layer (vbi.execution)."""
    from vbi.execution import MAX_WORKERS_PER_CPU

    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help=f"run on this Dask scheduler's workers {scheduler_help}")
    parser.add_argument("--scheduler-timeout-s", type=_positive("timeout", (0.1, 600.0), " s"), default=10.0,
                        help="how long to wait for --scheduler to answer and have a worker (default %(default)g s)")
    parser.add_argument("--workers", type=_workers, metavar="N",
                        help=f"local worker processes, at most {MAX_WORKERS_PER_CPU} per CPU (default: "
                             f"{workers_default}; ignored with --scheduler)")


def _workers(text: str) -> int:
    """--workers: 1 to vbi.execution.max_local_workers() (0, -1 and too many get the same message)."""
    from vbi.execution import check_workers

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    try:
        return check_workers(value)
    except InputError as error:
        raise argparse.ArgumentTypeError(str(error).split(": ", 1)[1]) from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vbi",
        description="Vehicle–bridge interaction after Marchesiello et al. (1999): multi-span plate bridge, "
        "seven-DOF vehicle, rough road, iterative coupling.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    modes = commands.add_parser(
        "modes",
        help="natural frequencies, damping ratios and mode kinds of the bridge (Table 1)",
        description="Rayleigh–Ritz modes of the N-span plate (eqs 10-14) or the exact continuous-beam modes.",
    )
    modes.add_argument("scenario", help="scenario YAML file, e.g. msg_config/paper_three_span.yaml")
    modes.add_argument("--terms", type=_terms, help="Rayleigh–Ritz terms IxJ of eq 12 (default: the scenario's)")
    modes.add_argument("--model", choices=BRIDGE_MODEL.choices, default=BRIDGE_MODEL.default,
                       help=f"bridge model (default {BRIDGE_MODEL.default})")
    modes.add_argument("--json", action="store_true", help="print JSON instead of a table")
    modes.add_argument("--baseline", metavar="HEALTHY.yaml",
                       help="pair each mode with this scenario's by MAC (dense grid and sensor points); report the "
                       "frequency change and MAC per mode")
    modes.add_argument("--plot", metavar="FILE.png", help="draw the first eight mode shapes (Figure 7) and the "
                       "damage regions")
    modes.set_defaults(handler=command_modes)

    vehicle_modes = commands.add_parser(
        "vehicle-modes",
        help="natural frequencies and damping ratios of the vehicle (Table 2)",
        description="Complex modal analysis of the scenario's vehicle on a rigid road: frequency |lambda|/2pi, "
        "damping ratio -Re(lambda)/|lambda|, each mode named by its dominant DOF.",
    )
    vehicle_modes.add_argument("scenario", help="scenario YAML file")
    vehicle_modes.add_argument("--json", action="store_true", help="print JSON instead of a table")
    vehicle_modes.set_defaults(handler=command_vehicle_modes)

    road = commands.add_parser(
        "road",
        help="generate a rough road (left and right tracks) to CSV",
        description="Gaussian roughness with the PSD of eq 16 on two tracks a trackwidth apart with the isotropic "
        "coherence of eqs 18-19. Writes columns x_m,left_m,right_m; for a traffic scenario, x_m and one column "
        "y_<y>_m per wheel line of its vehicles (one surface, as a traffic run reads it).",
    )
    road.add_argument("scenario", help="scenario YAML file (road section, vehicle trackwidth)")
    road.add_argument("--length-m", type=_positive("length"), required=True, help="profile length [m]")
    road.add_argument("--seed", type=_seed, default=0, help="random seed (default 0)")
    road.add_argument("--out", required=True, metavar="FILE.csv", help="output CSV")
    road.add_argument(
        "--class", dest="road_class", choices=ROAD_CLASS.choices,
        help="roughness class: the paper's (§2.4) or ISO 8608 A-H (default: the scenario's)",
    )
    road.add_argument("--plot", metavar="FILE.png", help="profiles, PSD vs eq 16 and coherence vs eq 19")
    road.set_defaults(handler=command_road)

    simulate = commands.add_parser(
        "simulate",
        help="one crossing: deflections, tyre loads and the amplification factor per point",
        description="The coupled vehicle-bridge solution by the iterative procedure of Figure 4, window by window.",
    )
    simulate.add_argument("scenario", help="scenario YAML file")
    simulate.add_argument("--speed-m-s", type=_speed, help="vehicle speed V [m/s] (one vehicle; a traffic scenario "
                          "gives its own)")
    simulate.add_argument("--road", choices=("smooth", "rough"), help="road surface (default: the scenario's)")
    simulate.add_argument("--seed", type=_seed, help="road profile seed (default: the scenario's)")
    simulate.add_argument("--window-steps", type=_window_steps,
                          help="coupling window W in steps (1 = step by step; default: the scenario's, "
                               "0 = whole crossing)")
    simulate.add_argument("--model", choices=BRIDGE_MODEL.choices, default=BRIDGE_MODEL.default,
                          help=f"bridge model (default {BRIDGE_MODEL.default})")
    simulate.add_argument("--point", type=int, default=2, help="sensor point for --plot (default 2)")
    simulate.add_argument("--json", action="store_true", help="print JSON instead of a table")
    simulate.add_argument("--plot", metavar="FILE.png", help="time histories and mode contributions (Figure 11)")
    simulate.set_defaults(handler=command_simulate)

    campaign = commands.add_parser(
        "campaign",
        help="AF against speed over many road profiles (Figures 8-10, 15-17)",
        description="Every (profile, speed) crossing, at most 1,000,000, on a local Dask cluster of --workers "
        "processes (in one process below 300 crossings, or with --workers 1) or on the Dask cluster at --scheduler; "
        "writes DIR/af.csv (as the "
        "crossings finish), DIR/summary.json (min/mean/max/std per speed and point) and plots. Ctrl-C keeps the "
        "finished crossings in af.csv and summary.json and exits 130.",
    )
    campaign.add_argument("scenario", help="scenario YAML file")
    campaign.add_argument("--speeds-m-s", default="10:45:1.25",
                          help="start:stop:step (stop included) or a,b,c; at most 10,000 speeds")
    campaign.add_argument("--road", choices=("smooth", "rough"), help="road surface (default: the scenario's)")
    campaign.add_argument("--profiles", type=int, default=20, help="road profiles on a rough road (default 20)")
    campaign.add_argument("--seed", type=_seed, help="seed of the first profile (default: the scenario's)")
    campaign.add_argument("--vehicle-damping-scale", type=float, default=VEHICLE_DAMPING_SCALE.default,
                          help="factor on every vehicle damper (Figure 15(c) uses 0.1)")
    campaign.add_argument("--out", required=True, metavar="DIR", help="output folder")
    _add_execution_options(campaign, "(default: this machine's cores)",
                           "the cores, one process below 300 crossings")
    campaign.add_argument("--quiet", action="store_true", help="no progress bar")
    campaign.set_defaults(handler=command_campaign)

    dataset = commands.add_parser(
        "dataset",
        help="a study's labelled crossings (states, speeds, road profiles) to one Zarr store, on Dask",
        description="Every crossing of STUDY.yaml (docs/datasets.md): each sensor point's displacement, velocity "
        "and acceleration, the tyre loads, the deck under each tyre and the vehicle's accelerations at the "
        "scenario's sample rate, with labels and each state's modal ground truth, into one Zarr v3 store that "
        "xarray.open_zarr opens. Runs on a local Dask cluster of --workers processes, or on the Dask cluster at "
        "--scheduler. Ctrl-C keeps what completed and exits 130; --resume finishes it. Exit 1 if a crossing "
        "failed (the store's `error` names why).",
    )
    dataset.add_argument("study", metavar="STUDY.yaml", help="study file (scenario, seed, crossings, factors)")
    dataset.add_argument("--out", required=True, metavar="DIR.zarr", help="the store to write (must not exist "
                         "unless --resume)")
    _add_execution_options(dataset, "(they must reach --out; default: a local cluster on 127.0.0.1)", "the cores")
    dataset.add_argument("--resume", action="store_true", help="continue the store the same study made: only "
                         "the blocks not completed are run")
    dataset.add_argument("--quiet", action="store_true", help="no progress bar")
    dataset.set_defaults(handler=command_dataset)

    run = commands.add_parser(
        "run",
        help="the ROS 2 node suite for one crossing, recorded to MCAP",
        description="Starts recorder_node, bridge_node and vehicle_node as separate processes (own ROS domain, "
        "LOCALHOST discovery unless set), waits for the crossing, stops them and prints the summary.",
    )
    run.add_argument("scenario", help="scenario YAML file")
    run.add_argument("--speed-m-s", type=_speed, help="vehicle speed V [m/s] (one vehicle; a traffic scenario gives "
                     "its own)")
    run.add_argument("--road", choices=("smooth", "rough"), help="road surface (default: the scenario's)")
    run.add_argument("--seed", type=_seed, help="road profile seed (default: the scenario's)")
    run.add_argument("--window-steps", type=_window_steps, help="coupling window W (default: the scenario's)")
    from vbi.ros.run_nodes import default, run_node

    run.add_argument("--no-low-latency", dest="low_latency", action="store_false",
                     help="do not hold the CPU wake-up latency request (/dev/cpu_dma_latency) while running")
    run.add_argument("--bag", required=True, metavar="FILE.mcap", help="MCAP log to write, e.g. bags/run.mcap")
    run.add_argument("--real-time-factor", type=float, default=default("vehicle_node", "real_time_factor"),
                     help="0: as fast as possible; 1: wall-clock pace")
    run.add_argument("--step-timeout-s", type=_positive("timeout"), default=default("bridge_node", "step_timeout_s"),
                     help="lost-peer timeout (default %(default)g s)")
    run.add_argument("--wait-for-subscribers", type=_int_in(1, 100),
                     default=run_node("bridge_node").fixed["wait_for_subscribers"], metavar="N",
                     help="start when every sensor topic has N subscribers (1: the recorder; more for live "
                     "subscribers of your own)")
    run.set_defaults(handler=command_run)

    export = commands.add_parser(
        "export", help="an MCAP log's streams as CSV (time, value) and one NPZ",
        description="For SHM tools that do not read MCAP: one CSV per stream and DIR/streams.npz.",
    )
    export.add_argument("bag", help="MCAP log")
    export.add_argument("--out", required=True, metavar="DIR", help="output folder")
    export.set_defaults(handler=command_export)

    bag = commands.add_parser("bag", help="MCAP log tools", description="MCAP log tools.")
    bag_commands = bag.add_subparsers(dest="bag_command", required=True, metavar="ACTION")
    repair = bag_commands.add_parser(
        "repair", help="recover a truncated MCAP (killed recorder)",
        description="Copies every complete chunk of a truncated MCAP into a valid one with a summary.",
    )
    repair.add_argument("input", metavar="IN", help="truncated MCAP file")
    repair.add_argument("output", metavar="OUT", help="repaired MCAP file to write")
    repair.set_defaults(handler=command_bag_repair)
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
