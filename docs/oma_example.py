#!/usr/bin/env python3
"""Worked example (docs/datasets.md): modes identified from a dataset's crossings against its ground truth.

1. Writes a study of the paper's bridge (msg_config/paper_three_span.yaml) in two states, ``healthy`` and
   ``span2_loss`` (span 2's middle third at 70 % stiffness), each crossed at several speeds on several rough road
   profiles; the scenario copy has a longer free-vibration tail and no sensor noise (a noise-free store).
2. Runs ``vbi dataset STUDY.yaml --out DIR.zarr``.
3. Opens the store with ``xarray.open_zarr`` and, per crossing, takes the free vibration after the vehicle has
   left the deck (from the exit time (L + wheelbase) / V to ``valid_samples``): an (n_samples x n_channels) array
   of the accelerations at the 9 sensor points, sampled at the store's ``sample_rate_hz``.
4. Runs covariance-driven SSI (koma-python, ``koma.oma.covssi``) on it, keeps the stable poles
   (``koma.oma.find_stable_poles``), groups them into modes, and matches the mode nearest each true f1-f3.
5. Prints identified against true f1-f3 per state (mean over crossings) and the damaged state's f1 change against
   the true change, and plots identified f1 per crossing against the true f1 of each state.

Run from the checkout: ``.venv/bin/python docs/oma_example.py --out out/oma_example``.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import yaml

from vbi_common.choices import SENSOR_QUANTITY

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "msg_config" / "paper_three_span.yaml"
STATES = {
    "healthy": {},
    "span2_loss": {"damage": [{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.7}]},
}
#: modes compared (f1-f3: the first three flexural modes of the paper's deck)
MODES = 3
#: the accuracy test/test_dataset_oma.py asks for (0.2 %; the band around each true f1 in the figure)
TOLERANCE = 0.002


def write_study(folder: Path, speeds_m_s: list[float], road_profiles: int, tail_s: float, seed: int = 0,
                chunk_crossings: int = 4) -> Path:
    """The scenario copy (free-vibration tail ``tail_s``, no sensor noise) and the study file in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    scenario = yaml.safe_load(SCENARIO.read_text())
    scenario["name"] = "paper_three_span_oma"
    scenario["crossing"]["free_vibration_tail_s"] = float(tail_s)
    scenario.setdefault("sensors", {}).pop("noise", None)
    (folder / "scenario.yaml").write_text(yaml.safe_dump(scenario, sort_keys=False))
    study = {
        "scenario": "scenario.yaml",
        "description": "docs/oma_example.py: healthy and span 2 at 70 % stiffness, free vibration identified",
        "seed": seed,
        "crossings": "full_factorial",
        "factors": {"state": STATES, "speed_m_s": [float(v) for v in speeds_m_s], "road_profiles": road_profiles},
        "chunk_crossings": chunk_crossings,
    }
    path = folder / "study.yaml"
    path.write_text(yaml.safe_dump(study, sort_keys=False))
    return path


def run_vbi(command_name: str, path: Path, store: Path, workers: int, quiet: bool = False) -> None:
    """``vbi COMMAND FILE --out DIR.zarr --workers N`` (``dataset STUDY.yaml``, ``monitor TIMELINE.yaml``; the CLI
    beside this interpreter)."""
    vbi = Path(sys.executable).with_name("vbi")
    command = [str(vbi) if vbi.exists() else "vbi", command_name, str(path), "--out", str(store),
               "--workers", str(workers)] + (["--quiet"] if quiet else [])
    print("$", " ".join(command), flush=True)
    subprocess.run(command, check=True)


def exit_time_s(dataset) -> float:
    """When the rear axle leaves the deck, per crossing: (L + wheelbase) / V, from the store's scenario."""
    scenario = yaml.safe_load(dataset.attrs["scenario"])
    length = float(sum(scenario["bridge"]["span_lengths_m"]))
    wheelbase = float(scenario["vehicle"]["a1_m"] + scenario["vehicle"]["a2_m"])
    return (length + wheelbase) / dataset["speed_m_s"].values


def free_vibration(dataset, crossing: int, variable: str = "acceleration") -> np.ndarray:
    """Crossing ``crossing``'s free vibration: samples from the vehicle's exit to ``valid_samples``, all points;
    (n_samples x n_channels) float64."""
    times = dataset["time_s"].values
    first = int(np.searchsorted(times, exit_time_s(dataset)[crossing] - 1e-9))
    last = int(dataset["valid_samples"].values[crossing])
    return dataset[variable].isel(crossing=crossing, sample=slice(first, last)).values.astype(float)


def identify(data: np.ndarray, fs: float, block_rows: int = 20, max_order: int = 60, stability_level: int = 3,
             group_tolerance: float = 0.005, min_poles: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Covariance-driven SSI (koma) on ``data`` (n_samples x n_channels at ``fs``): the stable poles (orders 2 to
    ``max_order``, stable over ``stability_level`` orders in frequency 1 %, damping 10 %, MAC 0.98) grouped into
    modes (sorted poles split where neighbours differ by more than ``group_tolerance``; groups of fewer than
    ``min_poles`` poles dropped). Returns the modes' frequencies (Hz, the group medians) and damping ratios."""
    import koma.oma

    orders = np.arange(2, max_order + 1, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # koma compares strings with `is`
        lambd, phi, pole_orders = koma.oma.covssi(data, fs, block_rows, orders, showinfo=False)
        stable, _, _, _ = koma.oma.find_stable_poles(
            lambd, phi, pole_orders, s=stability_level, stabcrit={"freq": 0.01, "damping": 0.1, "mac": 0.02},
            valid_range={"freq": [0.0, np.inf], "damping": [0.0, 0.2], "mpc": [0.0, 1.0]}, indicator="freq")
    return group_poles(np.abs(stable) / (2.0 * np.pi), -np.real(stable) / np.abs(stable), group_tolerance, min_poles)


def group_poles(frequencies_hz: np.ndarray, damping_ratios: np.ndarray, group_tolerance: float = 0.005,
                min_poles: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Stable poles grouped into modes: sorted by frequency, split where neighbours differ by more than
    ``group_tolerance``, groups of fewer than ``min_poles`` poles dropped. Returns the modes' frequencies (Hz, the
    group medians) and damping ratios, ascending (empty if none)."""
    order = np.argsort(frequencies_hz)
    frequencies, damping = np.asarray(frequencies_hz)[order], np.asarray(damping_ratios)[order]
    splits = np.flatnonzero(np.diff(frequencies) / frequencies[:-1] > group_tolerance) + 1
    modes = [(np.median(f), np.median(z)) for f, z in zip(np.split(frequencies, splits), np.split(damping, splits))
             if f.size >= min_poles]
    return np.array([m[0] for m in modes]), np.array([m[1] for m in modes])


def pyoma2_poles(data: np.ndarray, fs: float, method: str = "cov", block_rows: int = 20,
                 max_order: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """pyOMA2's SSI (``pyoma2.algorithms.SSI``, ``method`` 'cov', 'cov_R' or 'dat') on ``data`` (samples x channels
    at ``fs``) in a ``SingleSetup``, orders 0 to ``max_order`` in steps of 2: the poles its soft criteria label
    stable (``result.Lab == 1``: frequency 5 %, damping 10 %, MAC 0.05 between orders), their frequencies (Hz) and
    damping ratios. Run on one BLAS thread: threaded BLAS rounds the SVD differently with the thread count and the
    machine, and at the stability criteria's edge that flips poles between stable and not."""
    import logging

    from pyoma2.algorithms import SSI
    from pyoma2.setup import SingleSetup

    from vbi_common.threads import one_blas_thread

    logging.getLogger("pyoma2").setLevel(logging.WARNING)
    setup = SingleSetup(data, fs)
    setup.add_algorithms(SSI(name="ssi", method=method, br=block_rows, ordmax=max_order, step=2))
    with one_blas_thread():
        setup.run_by_name("ssi")
    result = setup["ssi"].result
    stable = (result.Lab == 1) & np.isfinite(result.Fn_poles)
    return result.Fn_poles[stable], result.Xi_poles[stable]


def match(identified_hz: np.ndarray, true_hz: np.ndarray, window: float = 0.02) -> np.ndarray:
    """For each true frequency, the identified mode nearest it (NaN if none is within ``window`` of it)."""
    out = np.full(len(true_hz), np.nan)
    for index, truth in enumerate(true_hz):
        if identified_hz.size:
            nearest = identified_hz[np.argmin(np.abs(identified_hz - truth))]
            if abs(nearest - truth) <= window * truth:
                out[index] = nearest
    return out


def identify_store(dataset, variable: str = "acceleration", progress: bool = True, **options) -> np.ndarray:
    """Identified f1..f``MODES`` of every completed crossing (crossing x mode, NaN where not identified),
    matched against its own state's ground truth."""
    fs = float(dataset.attrs["sample_rate_hz"])
    truth = dataset["state_frequencies_hz"]
    states = dataset["state_name"].values
    completed = dataset["completed"].values
    result = np.full((dataset.sizes["crossing"], MODES), np.nan)
    for crossing in range(dataset.sizes["crossing"]):
        if not completed[crossing]:
            continue
        data = free_vibration(dataset, crossing, variable)
        frequencies, _ = identify(data, fs, **options)
        result[crossing] = match(frequencies, truth.sel(state=str(states[crossing])).values[:MODES])
        if progress:
            print(f"  crossing {crossing:3d} {states[crossing]:<11s} V {float(dataset['speed_m_s'][crossing]):4.1f} "
                  f"m/s seed {int(dataset['seed'][crossing])}: {data.shape[0]} x {data.shape[1]} samples, "
                  f"f1-f{MODES} = " + ", ".join(f"{f:.4f}" for f in result[crossing]) + " Hz", flush=True)
    return result


def summary(dataset, identified: np.ndarray) -> dict:
    """Per state: the true and mean identified f1-f3 (and the spread over crossings); the f1 change of every
    other state against the first (the reference)."""
    states = [str(s) for s in dataset["state"].values]
    names = dataset["state_name"].values
    rows = {}
    for state in states:
        mine = identified[names == state]
        rows[state] = {"true": dataset["state_frequencies_hz"].sel(state=state).values[:MODES],
                       "mean": np.nanmean(mine, axis=0), "std": np.nanstd(mine, axis=0),
                       "identified": int(np.all(np.isfinite(mine), axis=1).sum()), "crossings": len(mine)}
    reference = rows[states[0]]
    for state in states[1:]:
        rows[state]["df1_true"] = rows[state]["true"][0] - reference["true"][0]
        rows[state]["df1_identified"] = rows[state]["mean"][0] - reference["mean"][0]
    return rows


def print_summary(rows: dict) -> None:
    print("\nstate        mode   true (Hz)   identified (Hz)   error     spread over crossings")
    for state, row in rows.items():
        for mode in range(MODES):
            true, mean, std = row["true"][mode], row["mean"][mode], row["std"][mode]
            print(f"{state:<12s} f{mode + 1}    {true:9.4f}   {mean:15.4f}   {100 * (mean / true - 1):+.3f} %  "
                  f"{std:.1e} Hz  ({row['identified']} of {row['crossings']} crossings)")
    reference = next(iter(rows))
    for state, row in rows.items():
        if "df1_true" in row:
            error = row["df1_identified"] - row["df1_true"]
            print(f"f1 change {state} - {reference}: identified {row['df1_identified']:+.4f} Hz, true "
                  f"{row['df1_true']:+.4f} Hz, difference {error:+.5f} Hz "
                  f"({100 * error / rows[reference]['true'][0]:+.3f} % of f1)")


def plot(dataset, identified: np.ndarray, path: Path) -> None:
    """Identified f1 per crossing (markers) against each state's true f1 (lines)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = dataset["state_name"].values
    speeds = dataset["speed_m_s"].values
    figure, axes = plt.subplots(figsize=(7.5, 4.0), constrained_layout=True)
    for index, state in enumerate(str(s) for s in dataset["state"].values):
        colour = f"C{index}"
        crossings = np.flatnonzero(names == state)
        true = float(dataset["state_frequencies_hz"].sel(state=state, mode=1))
        axes.axhline(true, color=colour, lw=1.0, ls="--", label=f"{state}: true f1 = {true:.4f} Hz")
        axes.axhspan(true * (1 - TOLERANCE), true * (1 + TOLERANCE), color=colour, alpha=0.12, lw=0)
        axes.scatter(crossings, identified[crossings, 0], color=colour, s=18,
                     label=f"{state}: identified (SSI, free vibration)")
        for crossing in crossings[:: max(1, len(crossings) // 4)]:
            axes.annotate(f"{speeds[crossing]:g}", (crossing, identified[crossing, 0]), fontsize=6,
                          textcoords="offset points", xytext=(0, 4), ha="center")
    axes.set_xlabel(f"crossing (numbers: speed in m/s; bands: true f1 +/- {100 * TOLERANCE:g} %)")
    axes.set_ylabel("f1 (Hz)")
    axes.set_title("Identified f1 per crossing against the ground truth of its state")
    axes.legend(fontsize=7, loc="center right")
    figure.savefig(path, dpi=120)
    plt.close(figure)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Writes OUT/study.yaml, OUT/scenario.yaml and OUT/dataset.zarr; prints "
                                            "the table of docs/datasets.md and writes the figure.")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "oma_example", help="working folder "
                        "(default out/oma_example); its dataset.zarr is replaced")
    parser.add_argument("--speeds", type=float, nargs="+", default=[12.0, 16.0, 20.0, 24.0],
                        help="speeds in m/s (default 12 16 20 24)")
    parser.add_argument("--road-profiles", type=int, default=5, help="rough road profiles per speed (default 5: "
                        "4 speeds x 5 profiles = 20 crossings per state)")
    parser.add_argument("--tail", type=float, default=6.0, help="free-vibration tail in s (default 6)")
    parser.add_argument("--workers", type=int, default=2, help="vbi dataset --workers (default 2)")
    parser.add_argument("--variable", choices=SENSOR_QUANTITY.choices, default=SENSOR_QUANTITY.default,
                        help="channels handed to SSI (default acceleration)")
    parser.add_argument("--block-rows", type=int, default=20, help="SSI block rows i (default 20)")
    parser.add_argument("--max-order", type=int, default=60, help="highest SSI model order (default 60)")
    parser.add_argument("--figure", type=Path, default=ROOT / "docs" / "oma_f1_per_state.png",
                        help="the figure (default docs/oma_f1_per_state.png)")
    parser.add_argument("--reuse", action="store_true", help="use OUT/dataset.zarr if it exists")
    args = parser.parse_args(argv)

    import xarray as xr

    start = time.perf_counter()
    store = args.out / "dataset.zarr"
    if not (args.reuse and store.exists()):
        study = write_study(args.out, args.speeds, args.road_profiles, args.tail)
        print(f"study: {study} ({len(STATES)} states x {len(args.speeds)} speeds x {args.road_profiles} road "
              f"profiles, tail {args.tail:g} s)", flush=True)
        shutil.rmtree(store, ignore_errors=True)
        run_vbi("dataset", study, store, args.workers)
    dataset = xr.open_zarr(store)
    print(f"store: {store}: {dataset.sizes['crossing']} crossings x {dataset.sizes['sample']} samples x "
          f"{dataset.sizes['point']} points at {dataset.attrs['sample_rate_hz']:g} Hz", flush=True)
    print(f"SSI (koma.oma.covssi) on each crossing's free vibration ({args.variable}, block rows "
          f"{args.block_rows}, orders 2-{args.max_order}):", flush=True)
    identified = identify_store(dataset, args.variable, block_rows=args.block_rows, max_order=args.max_order)
    rows = summary(dataset, identified)
    print_summary(rows)
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    plot(dataset, identified, args.figure)
    print(f"\nfigure: {args.figure}; {time.perf_counter() - start:.1f} s in all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
