"""vbi road: a seeded rough-road profile pair (eqs 16, 18-19), or a traffic's surface, to CSV."""

from __future__ import annotations

import argparse
from pathlib import Path

from vbi.commands.outputs import output_path
from vbi_common.errors import InputError
from vbi_common.scenario import Scenario, load_scenario, with_overrides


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


def _rough_scenario(args: argparse.Namespace) -> Scenario:
    """The scenario with a rough road of its class and seed, or of --class and --seed."""
    changes = {"surface": "rough"}
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.road_class:
        changes["roughness_class"] = args.road_class
        changes["roughness_coefficient_m_cycle"] = None
    return with_overrides(load_scenario(args.scenario), road=changes)


def _write_traffic_surface(args: argparse.Namespace, scenario: Scenario, out_path: Path, plot: bool) -> None:
    """The surface under every wheel line of a traffic scenario's vehicles, to CSV (no check plot)."""
    from vehicle_sim.road import generate_surface
    from vehicle_sim.road_spectrum import roughness_coefficient

    road = scenario.road
    if plot:
        raise InputError(f"--plot: shows one vehicle's two tracks; {args.scenario} has a traffic of "
                         f"{len(scenario.traffic)} vehicles (write its wheel lines with --out only)")
    surface = generate_surface(road, args.length_m, _traffic_wheel_lines_m(scenario), seed=road.seed)
    _write_surface_csv(surface, out_path)
    rms = ", ".join(f"{1e3 * line.std():.2f}" for line in surface.elevation_m)
    print(f"{out_path}: {surface.x_m.size} stations every {road.sample_spacing_m:g} m, class "
          f"{road.roughness_class} (a = {roughness_coefficient(road):.3g}), the traffic's {surface.line_count} "
          f"wheel lines at y = {', '.join(f'{y:g}' for y in surface.lines_y_m)} m, rms {rms} mm")


def _plot_profile(args: argparse.Namespace, scenario: Scenario, profile, segment_m: float, plot_path: Path) -> None:
    """The check plot: the profiles, their PSD against eq 16 and their coherence against eq 19."""
    from vbi.plots import plot_road
    from vehicle_sim.road_spectrum import estimate_spectra, isotropic_coherence, roughness_coefficient, roughness_psd

    road = scenario.road
    track_width = scenario.vehicle.track_width_m
    coefficient = roughness_coefficient(road)
    spectra = estimate_spectra([profile], segment_m=segment_m)
    plot_road(
        profile,
        spectra,
        lambda gamma: roughness_psd(gamma, coefficient, road.cutoff_low_cycles_m, road.cutoff_high_cycles_m),
        lambda gamma: isotropic_coherence(gamma, track_width),
        track_width,
        (road.cutoff_low_cycles_m, road.cutoff_high_cycles_m),
        plot_path,
        title=f"{scenario.name}: road class {road.roughness_class}, a = {coefficient:.3g}, seed {road.seed}",
    )


def command_road(args: argparse.Namespace) -> int:
    """vbi road: a seeded rough-road profile pair (eqs 16, 18-19) to CSV, with an optional check plot."""
    from vehicle_sim.road import generate_profile
    from vehicle_sim.road_profile import profile_csv_station_count
    from vehicle_sim.road_spectrum import MIN_WELCH_SEGMENT_SAMPLES, roughness_coefficient

    out_path = output_path(args.out, ".csv", "--out")
    plot_path = output_path(args.plot, ".png") if args.plot else None
    scenario = _rough_scenario(args)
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
        _write_traffic_surface(args, scenario, out_path, plot_path is not None)
        return 0
    track_width = scenario.vehicle.track_width_m
    profile = generate_profile(road, args.length_m, track_width, seed=road.seed)
    if plot_path:
        _plot_profile(args, scenario, profile, segment_m, plot_path)
    profile.write_csv(out_path)
    print(
        f"{out_path}: {profile.x_m.size} stations every {road.sample_spacing_m:g} m, class {road.roughness_class} "
        f"(a = {roughness_coefficient(road):.3g}), trackwidth {track_width:g} m, rms left "
        f"{1e3 * profile.left_m.std():.2f} mm, right {1e3 * profile.right_m.std():.2f} mm"
    )
    if plot_path:
        print(f"check plot: {plot_path}")
    return 0
