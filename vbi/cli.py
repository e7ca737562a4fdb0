"""The ``vbi`` command: the paper's analyses from a scenario file.

Every subcommand takes a scenario YAML (see ``msg_config/paper_three_span.yaml``). Invalid input ends with
one line ``vbi: error: ...`` on stderr and exit status 2; nothing is written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vbi_common.errors import InputError, VbiError
from vbi_common.scenario import Scenario, load_scenario, with_overrides


def _terms(text: str) -> tuple[int, int]:
    try:
        longitudinal, transverse = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must look like 9x5 (longitudinal x transverse terms), got {text!r}")
    return longitudinal, transverse


def _output_path(text: str, suffix: str) -> Path:
    path = Path(text)
    if path.suffix.lower() != suffix:
        raise InputError(f"--plot: file name must end in {suffix}, got {text!r}")
    if not path.parent.exists():
        raise InputError(f"--plot: folder {str(path.parent)!r} does not exist")
    return path


def _scenario_with_terms(args: argparse.Namespace) -> Scenario:
    scenario = load_scenario(args.scenario)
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
    from bridge_sim.modal import bridge_modal_model

    plot_path = _output_path(args.plot, ".png") if args.plot else None
    scenario = _scenario_with_terms(args)
    try:
        model = bridge_modal_model(scenario.bridge, args.model)
    except ValueError as error:
        raise InputError(str(error)) from None
    frequencies = model.modal_frequencies_hz.tolist()
    ratios = model.damping_ratios.tolist()
    if args.json:
        print(json.dumps({"frequencies_hz": frequencies, "damping_ratios": ratios, "kinds": list(model.kinds)}))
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

        plot_mode_shapes(model, plot_path, title=scenario.name)
        if not args.json:
            print(f"mode shapes plotted to {plot_path}")
    return 0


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
    modes.add_argument("--model", choices=("plate", "beam"), default="plate", help="bridge model (default plate)")
    modes.add_argument("--json", action="store_true", help="print JSON instead of a table")
    modes.add_argument("--plot", metavar="FILE.png", help="draw the first eight mode shapes (Figure 7)")
    modes.set_defaults(handler=command_modes)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except VbiError as error:
        print(f"vbi: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vbi: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
