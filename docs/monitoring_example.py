#!/usr/bin/env python3
"""Worked example (docs/monitoring.md): the first natural frequency identified hour by hour from a monitoring store
(operational modal analysis with pyOMA2), against the store's ground truth.

1. Writes a scenario copy of the paper's bridge (msg_config/paper_three_span.yaml; a coarser solver step and sensor
   rate, so that a day is cheap) and a timeline of ``--hours`` hours on it: an ambient load that makes the modes
   ring, the daily deck-temperature cycle (E(T) = E (1 + alpha (T - T_ref)), alpha = -0.003 /degC, 4-20 degC), light
   traffic and a damage event (span 2's middle third at 70 % stiffness) at hour ``--damage-hour``.
2. Runs ``vbi monitor TIMELINE.yaml --out DIR.zarr``.
3. Opens the store with ``xarray.open_zarr`` and, per hour, hands the accelerations at the 9 sensor points
   (decimated before SSI) to pyOMA2's covariance-driven SSI (``pyoma2.algorithms.SSI``, method ``cov_R``); the stable
   poles grouped into modes, the one nearest the hour's true f1 is its identified f1.
4. The truth of an hour: the mean of ``state_frequencies_hz[:, 0]`` over the state intervals, weighted by their
   time in the hour. Prints identified against true f1 per hour, and the damage's f1 shift (temperature compensated:
   f1 / sqrt(E(T) / E), the modulus factor of the hour) identified against true; plots f1 per hour against the truth,
   the deck temperature on a second axis.

Run from the checkout: ``.venv/bin/python docs/monitoring_example.py --out out/monitoring_example``.
"""

from __future__ import annotations

import argparse
import importlib.util
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
#: docs/oma_example.py, whose helpers this example shares: pyOMA2's stable poles, their grouping into modes, the
#: matching of modes to the truth, the CLI run
_SPEC = importlib.util.spec_from_file_location("oma_example", Path(__file__).with_name("oma_example.py"))
oma_example = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(oma_example)
match = oma_example.match
SCENARIO = ROOT / "msg_config" / "paper_three_span.yaml"
#: the event's damage: span 2's middle third at 70 % stiffness (f1 falls by ~4.8 %)
DAMAGE = [{"x_m": [33.0, 46.2], "y_m": [0.0, 10.7], "stiffness_factor": 0.7}]
#: the deck temperature: E(T) = E (1 + alpha (T - T_ref)), the daily sinusoid 12 +/- 8 degC (coldest at 05:00)
TEMPERATURE = {"reference_c": 20.0, "modulus_coefficient_per_c": -0.003, "mean_c": 12.0, "daily_amplitude_c": 8.0}
#: the ambient pressure's one-sided PSD [Pa^2/Hz]: about 0.013 m/s^2 rms at the sensors over 0.5-45 Hz, three times
#: the rms of 300 vehicles an hour on the smooth deck (0.0045 m/s^2), so the modes ring between and under vehicles
AMBIENT_PSD_PA2_PER_HZ = 100.0
#: the accuracy test/test_monitor_oma.py asks of f1 per hour (the band around the truth in the figure)
TOLERANCE = 0.005
SECONDS_PER_HOUR = 3600.0


def write_scenario(folder: Path, time_step_s: float, sample_rate_hz: float) -> Path:
    """The paper's bridge with the solver step ``time_step_s`` and the sensors at ``sample_rate_hz``, in
    ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    scenario = yaml.safe_load(SCENARIO.read_text())
    scenario["name"] = "paper_three_span_monitoring"
    scenario["solver"]["time_step_s"] = float(time_step_s)
    scenario["sensors"]["sample_rate_hz"] = float(sample_rate_hz)
    path = folder / "scenario.yaml"
    path.write_text(yaml.safe_dump(scenario, sort_keys=False))
    return path


def write_timeline(folder: Path, hours: float, time_step_s: float = 0.01, sample_rate_hz: float = 50.0,
                   band_hz: tuple[float, float] = (0.5, 10.0), vehicles_per_hour: float = 60.0,
                   damage_hour: float | None = 12.0, start_time_of_day_h: float = 0.0, temperature: bool = True,
                   record_s: float = 600.0, seed: int = 0) -> Path:
    """The scenario copy and a timeline of ``hours`` hours in ``folder``: the ambient load over ``band_hz``, the
    daily temperature cycle (or none), ``vehicles_per_hour`` cars and trucks in one lane (or none) and the damage
    event at ``damage_hour`` (or none)."""
    write_scenario(folder, time_step_s, sample_rate_hz)
    timeline = {"scenario": "scenario.yaml",
                "description": "docs/monitoring_example.py: ambient vibration, the daily temperature cycle, damage",
                "seed": seed, "duration_s": round(hours * SECONDS_PER_HOUR, 6), "record_s": float(record_s),
                "ambient": {"pressure_psd_pa2_per_hz": AMBIENT_PSD_PA2_PER_HZ, "band_hz": [float(f) for f in band_hz]}}
    if vehicles_per_hour > 0:
        timeline["vehicles"] = {"car": {"model": "seven_dof"},
                                "truck": "msg_config/vehicles/five_axle_articulated.yaml"}
        timeline["traffic_flow"] = [{
            "lane_offset_m": 1.0, "direction": "+x", "vehicles_per_hour": float(vehicles_per_hour),
            "mix": {"car": 0.8, "truck": 0.2}, "speed_m_s": {"mean": 22.0, "std": 2.0, "min": 12.0, "max": 32.0},
            "min_headway_s": 1.5}]
    if temperature:
        timeline["temperature"] = {**TEMPERATURE, "start_time_of_day_h": float(start_time_of_day_h)}
    if damage_hour is not None:
        timeline["events"] = [{"time_s": damage_hour * SECONDS_PER_HOUR, "damage": DAMAGE}]
    path = folder / "timeline.yaml"
    path.write_text(yaml.safe_dump(timeline, sort_keys=False))
    return path


def identify_frequencies(acceleration: np.ndarray, sample_rate_hz: float, decimation: int = 1, block_rows: int = 20,
                         max_order: int = 40, method: str = "cov_R", group_tolerance: float = 0.005,
                         min_poles: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """pyOMA2's covariance-driven SSI (``pyoma2.algorithms.SSI``, orders 0 to ``max_order`` in steps of 2) on
    ``acceleration`` (samples x channels at ``sample_rate_hz``), decimated first by ``decimation``
    (``scipy.signal.decimate``: an anti-alias filter, then every n-th sample). ``method`` ``cov_R`` builds the block
    Toeplitz matrix from the output correlations R_k, an hour in a few MB (``cov``, the same matrix from the stacked
    past and future outputs, holds 2 block_rows copies of the data: ~260 MB an hour at 25 Hz, and is 4x slower;
    both give f1 per hour to 1e-4 of each other here). The poles its soft criteria label stable (frequency 5 %,
    damping 10 %, MAC 0.05 between orders) sorted by frequency, split where neighbours differ by more than
    ``group_tolerance``, groups of fewer than ``min_poles`` dropped. Run on one BLAS thread (threaded BLAS rounds the
    SVD differently with the thread count, which flips poles at the criteria's edge).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        The modes' frequencies [Hz] and damping ratios (the groups' medians), ascending; nothing here knows the
        ground truth.
    """
    import scipy.signal

    data = np.asarray(acceleration, dtype=float)
    if decimation > 1:
        data = scipy.signal.decimate(data, decimation, axis=0, zero_phase=True)
    poles = oma_example.pyoma2_poles(data, sample_rate_hz / decimation, method, block_rows, max_order)
    return oma_example.group_poles(*poles, group_tolerance, min_poles)


def window_mean(dataset, start_s: float, stop_s: float, values: np.ndarray) -> np.ndarray:
    """The mean of per-state-interval ``values`` (state_interval, ...) over [start_s, stop_s), each interval weighted
    by its time in the window."""
    starts, ends = dataset["interval_start_s"].values, dataset["interval_end_s"].values
    weights = np.clip(np.minimum(ends, stop_s) - np.maximum(starts, start_s), 0.0, None)
    return np.tensordot(weights, np.asarray(values, dtype=float), axes=1) / weights.sum()


def window_truth(dataset, start_s: float, stop_s: float, modes: int = 1) -> dict:
    """The truth over [start_s, stop_s): f1..f``modes`` (the interval-weighted mean of ``state_frequencies_hz``), the
    deck temperature, sqrt(E(T) / E) (the factor temperature puts on every frequency) and the frequencies at the
    reference temperature (``state_frequencies_hz / sqrt(modulus_factor)``)."""
    frequencies = dataset["state_frequencies_hz"].values[:, :modes]
    root = np.sqrt(dataset["modulus_factor"].values)
    return {"frequencies_hz": window_mean(dataset, start_s, stop_s, frequencies),
            "deck_c": float(window_mean(dataset, start_s, stop_s, dataset["deck_c"].values)),
            "root_modulus_factor": float(window_mean(dataset, start_s, stop_s, root)),
            "reference_frequencies_hz": window_mean(dataset, start_s, stop_s, frequencies / root[:, None])}


def window_series(dataset, start_s: float, stop_s: float, variable: str = "acceleration") -> np.ndarray:
    """The samples of ``variable`` at every point over [start_s, stop_s), (samples x points) float64."""
    times = dataset["time_s"].values
    first, last = np.searchsorted(times, [start_s - 1e-9, stop_s - 1e-9])
    return dataset[variable].isel(time=slice(int(first), int(last))).values.astype(float)


def identify_windows(dataset, window_s: float = SECONDS_PER_HOUR, modes: int = 1, progress: bool = True,
                     **options) -> dict:
    """Per window of ``window_s`` (an hour) over the store: the truth (:func:`window_truth`) and f1..f``modes``
    identified (:func:`identify_frequencies` with ``options``, matched to the window's truth; NaN if none)."""
    fs = float(dataset.attrs["sample_rate_hz"])
    count = int(round(float(dataset.attrs["duration_s"]) / window_s))
    rows = {"start_s": np.arange(count) * window_s, "identified_hz": np.full((count, modes), np.nan)}
    truths = []
    for index, start in enumerate(rows["start_s"]):
        truth = window_truth(dataset, start, start + window_s, modes)
        found, _ = identify_frequencies(window_series(dataset, start, start + window_s), fs, **options)
        rows["identified_hz"][index] = match(found, truth["frequencies_hz"])
        truths.append(truth)
        if progress:
            print(f"  {start / SECONDS_PER_HOUR:5.1f} h  {truth['deck_c']:5.1f} degC  f1 identified "
                  f"{rows['identified_hz'][index, 0]:.4f} Hz, true {truth['frequencies_hz'][0]:.4f} Hz", flush=True)
    for key in truths[0]:
        rows[key] = np.array([truth[key] for truth in truths])
    return rows


def damage_shift(dataset, rows: dict, mode: int = 0) -> dict:
    """The first event's f``mode + 1`` shift, temperature compensated: the mean over the windows after it minus the
    mean over those before (windows that hold it left out) of f / sqrt(E(T) / E), identified and true."""
    event_s = float(dataset["event_time_s"].values[0])
    ends = rows["start_s"] + np.diff(rows["start_s"][:2])[0]
    before, after = ends <= event_s + 1e-9, rows["start_s"] >= event_s - 1e-9
    compensated = rows["identified_hz"][:, mode] / rows["root_modulus_factor"]
    reference = rows["reference_frequencies_hz"][:, mode]
    return {"identified_hz": compensated[after].mean() - compensated[before].mean(),
            "true_hz": reference[after].mean() - reference[before].mean(),
            "windows": (int(before.sum()), int(after.sum())), "f1_hz": float(reference[before].mean())}


def print_table(rows: dict) -> None:
    print("\nhour   deck (degC)   true f1 (Hz)   identified f1 (Hz)   error")
    for start, deck, truth, found in zip(rows["start_s"], rows["deck_c"], rows["frequencies_hz"][:, 0],
                                         rows["identified_hz"][:, 0]):
        print(f"{start / SECONDS_PER_HOUR:4.0f}   {deck:11.2f}   {truth:12.4f}   {found:18.4f}   "
              f"{100 * (found / truth - 1):+.3f} %")
    errors = np.abs(rows["identified_hz"][:, 0] / rows["frequencies_hz"][:, 0] - 1)
    print(f"largest error {100 * np.nanmax(errors):.3f} % (rms {100 * np.sqrt(np.nanmean(errors ** 2)):.3f} %), "
          f"{int(np.isfinite(errors).sum())} of {len(errors)} hours identified")


def plot(dataset, rows: dict, path: Path) -> None:
    """f1 per hour, identified (markers) and true (steps, the band +/- TOLERANCE), the deck temperature of the
    state intervals on the right axis, the damage event dotted; below, the identification error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    window_h = np.diff(rows["start_s"][:2])[0] / SECONDS_PER_HOUR if len(rows["start_s"]) > 1 else 1.0
    starts_h = rows["start_s"] / SECONDS_PER_HOUR
    truth, found = rows["frequencies_hz"][:, 0], rows["identified_hz"][:, 0]
    steps_h, steps_hz = np.repeat(np.append(starts_h, starts_h[-1] + window_h), 2)[1:-1], np.repeat(truth, 2)
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True, height_ratios=[3, 1],
                                         constrained_layout=True)
    top.plot(steps_h, steps_hz, "-", color="C0", lw=1.2, label="true f1 (the hour's mean over its state intervals)")
    top.fill_between(steps_h, steps_hz * (1 - TOLERANCE), steps_hz * (1 + TOLERANCE), color="C0", alpha=0.15, lw=0,
                     label=f"true f1 +/- {100 * TOLERANCE:g} %")
    top.plot(starts_h + 0.5 * window_h, found, "o", color="C1", ms=4,
             label="identified f1 (pyOMA2 SSI-cov, an hour each)")
    for event_s in dataset["event_time_s"].values:
        for axes in (top, bottom):
            axes.axvline(event_s / SECONDS_PER_HOUR, color="k", ls=":", lw=1.0)
        top.annotate("damage: span 2 at 70 %", (event_s / SECONDS_PER_HOUR, steps_hz.max()), fontsize=7,
                     textcoords="offset points", xytext=(4, 0), va="top")
    top.set_ylabel("f1 (Hz)")
    right = top.twinx()
    middles_h = 0.5 * (dataset["interval_start_s"].values + dataset["interval_end_s"].values) / SECONDS_PER_HOUR
    right.plot(middles_h, dataset["deck_c"].values, "--", color="C3", lw=1.0, label="deck temperature")
    right.set_ylabel("deck temperature (degC)", color="C3")
    lines = top.get_legend_handles_labels()[0] + right.get_legend_handles_labels()[0]
    top.legend(lines, [line.get_label() for line in lines], fontsize=7, loc="center left")
    top.set_title("f1 identified hour by hour from the monitoring store against its ground truth")
    bottom.plot(starts_h + 0.5 * window_h, 100 * (found / truth - 1), "o-", color="C1", ms=3, lw=0.8)
    bottom.axhspan(-100 * TOLERANCE, 100 * TOLERANCE, color="C0", alpha=0.15, lw=0)
    bottom.axhline(0.0, color="k", lw=0.5)
    bottom.set_ylabel("error (%)")
    bottom.set_xlabel("time (h)")
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Writes OUT/timeline.yaml, OUT/scenario.yaml, OUT/monitor.zarr and "
                                            "OUT/f1_per_hour.png; prints the table of docs/monitoring.md.")
    parser.add_argument("--hours", type=float, default=24.0, help="the timeline's length in hours (default 24)")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "monitoring_example", help="working folder "
                        "(default out/monitoring_example); its monitor.zarr is replaced")
    parser.add_argument("--damage-hour", type=float, default=12.0, help="when the damage event comes, in hours "
                        "(default 12; a negative value: none)")
    parser.add_argument("--vehicles-per-hour", type=float, default=60.0, help="traffic in one lane (default 60)")
    parser.add_argument("--time-step", type=float, default=0.01, help="solver.time_step_s (default 0.01)")
    parser.add_argument("--sample-rate", type=float, default=50.0, help="sensors.sample_rate_hz (default 50)")
    parser.add_argument("--decimation", type=int, default=2, help="decimation before SSI (default 2: 25 Hz)")
    parser.add_argument("--band", type=float, nargs=2, default=[0.5, 10.0], help="ambient band in Hz "
                        "(default 0.5 10: f1-f3)")
    parser.add_argument("--workers", type=int, default=2, help="vbi monitor --workers (default 2)")
    parser.add_argument("--reuse", action="store_true", help="use OUT/monitor.zarr if it exists")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    import xarray as xr

    start = time.perf_counter()
    store = args.out / "monitor.zarr"
    damage_hour = args.damage_hour if args.damage_hour >= 0 else None
    if not (args.reuse and store.exists()):
        timeline = write_timeline(args.out, args.hours, args.time_step, args.sample_rate, tuple(args.band),
                                  args.vehicles_per_hour, damage_hour)
        shutil.rmtree(store, ignore_errors=True)
        oma_example.run_vbi("monitor", timeline, store, args.workers)
    dataset = xr.open_zarr(store)
    print(f"store: {store}: {dataset.sizes['time']} samples x {dataset.sizes['point']} points at "
          f"{dataset.attrs['sample_rate_hz']:g} Hz, {dataset.sizes['state_interval']} state intervals, "
          f"{dataset.sizes['vehicle_event']} vehicles", flush=True)
    print(f"SSI (pyoma2, cov_R) per hour on the accelerations, decimated by {args.decimation}:", flush=True)
    rows = identify_windows(dataset, decimation=args.decimation)
    print_table(rows)
    if dataset.sizes.get("event", 0):
        shift = damage_shift(dataset, rows)
        error = shift["identified_hz"] - shift["true_hz"]
        print(f"damage f1 shift (temperature compensated, {shift['windows'][0]} h before, {shift['windows'][1]} h "
              f"after): identified {shift['identified_hz']:+.4f} Hz, true {shift['true_hz']:+.4f} Hz, difference "
              f"{error:+.5f} Hz ({100 * error / shift['f1_hz']:+.3f} % of f1)")
    figure = args.out / "f1_per_hour.png"
    plot(dataset, rows, figure)
    print(f"\nfigure: {figure}; {time.perf_counter() - start:.1f} s in all")
    return 0


if __name__ == "__main__":
    from vbi_common.threads import one_blas_thread

    with one_blas_thread():
        sys.exit(main())
