"""vbi modes and vbi vehicle-modes: the bridge's and the vehicle's modes (Tables 1 and 2, Figure 7)."""

from __future__ import annotations

import argparse
import json
import sys

from vbi.commands.outputs import output_path
from vbi_common.scenario import SINGLE_VEHICLE_NAME, Scenario, load_scenario, with_overrides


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


def _baseline_pairing(args: argparse.Namespace, scenario: Scenario, model):
    """The baseline scenario, its modal model and the MAC pairing of ``model``'s modes with its modes."""
    from bridge_sim.mode_pairing import pair_modes
    from vbi.ground_truth import baseline_differences
    from vbi.preflight import checked_modal_model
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
    return baseline_scenario, baseline, pairing


def _print_modes_json(model, baseline, pairing) -> None:
    import numpy as np

    result = {"frequencies_hz": model.modal_frequencies_hz.tolist(), "damping_ratios": model.damping_ratios.tolist(),
              "kinds": list(model.kinds)}
    if pairing is not None:
        def listed(values):
            return [None if np.isnan(value) else float(value) for value in values]

        paired = pairing.baseline_index >= 0
        result["baseline"] = {
            "mode": [int(i) + 1 if i >= 0 else None for i in pairing.baseline_index],
            "frequencies_hz": listed(np.where(paired, baseline.modal_frequencies_hz[pairing.baseline_index],
                                              np.nan)),
            "frequency_change_percent": listed(100.0 * pairing.frequency_change),
            "mac_grid": listed(pairing.mac_grid), "mac_points": listed(pairing.mac_points),
        }
    print(json.dumps(result))


def _print_paired_table(args: argparse.Namespace, scenario: Scenario, model, baseline_scenario, baseline,
                        pairing) -> None:
    """One row a mode: its frequency, damping ratio and kind beside its baseline mode's and their MAC."""
    import numpy as np

    from bridge_sim.mode_pairing import POINT_VISIBILITY

    print(f"{scenario.name} against {baseline_scenario.name} ({args.baseline}), modes paired one-to-one by MAC on "
          "a dense grid")
    print(f"{'mode':>4}  {'frequency_hz':>12}  {'damping_ratio':>13}  {'kind':<9}  {'baseline':>8}  "
          f"{'baseline_hz':>11}  {'change_%':>8}  {'MAC_grid':>8}  {'MAC_points':>10}")

    def cell(value, width: int, digits: int) -> str:
        return f"{'-':>{width}}" if np.isnan(value) else f"{value:>{width}.{digits}f}"

    rows = zip(model.modal_frequencies_hz.tolist(), model.damping_ratios.tolist(), model.kinds)
    for index, (frequency, ratio, kind) in enumerate(rows):
        other = pairing.baseline_index[index]
        print(f"{index + 1:>4}  {frequency:>12.3f}  {ratio:>13.4f}  {kind:<9}  "
              f"{other + 1 if other >= 0 else '-':>8}  "
              f"{cell(baseline.modal_frequencies_hz[other] if other >= 0 else np.nan, 11, 3)}  "
              f"{cell(100 * pairing.frequency_change[index], 8, 3)}  {cell(pairing.mac_grid[index], 8, 4)}  "
              f"{cell(pairing.mac_points[index], 10, 4)}")
    if np.isnan(pairing.mac_points[pairing.baseline_index >= 0]).any():
        print(f"MAC_points -: the sensor points lie on the mode's nodal lines (its RMS there below "
              f"{POINT_VISIBILITY:g} of its RMS on the grid), where a MAC is a ratio of round-off")


def _print_modes_table(args: argparse.Namespace, scenario: Scenario, model) -> None:
    basis = scenario.bridge.modal_basis
    label = (
        f"plate, {basis.longitudinal_terms} x {basis.transverse_terms} terms (eq 12)"
        if args.model == "plate"
        else "continuous beam on rigid supports"
    )
    print(f"{scenario.name}: {label}")
    print(f"{'mode':>4}  {'frequency_hz':>12}  {'damping_ratio':>13}  kind")
    rows = zip(model.modal_frequencies_hz.tolist(), model.damping_ratios.tolist(), model.kinds)
    for index, (frequency, ratio, kind) in enumerate(rows, start=1):
        print(f"{index:>4}  {frequency:>12.3f}  {ratio:>13.4f}  {kind}")


def command_modes(args: argparse.Namespace) -> int:
    """vbi modes: natural frequencies, damping ratios and kinds of the deck (Table 1, Figure 7)."""
    from vbi.preflight import checked_modal_model

    plot_path = output_path(args.plot, ".png") if args.plot else None
    scenario = _scenario_with_terms(args)
    model = checked_modal_model(scenario, args.scenario, args.model)
    baseline_scenario = baseline = pairing = None
    if args.baseline:
        baseline_scenario, baseline, pairing = _baseline_pairing(args, scenario, model)
    if args.json:
        _print_modes_json(model, baseline, pairing)
    elif pairing is not None:
        _print_paired_table(args, scenario, model, baseline_scenario, baseline, pairing)
    else:
        _print_modes_table(args, scenario, model)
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
