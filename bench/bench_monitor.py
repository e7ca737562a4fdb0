"""The speed of ``vbi monitor`` (issue 24): the hour of ``msg_config/monitoring_hour.yaml`` (300 vehicles/h on one
lane, 80 % cars and 20 % five-axle trucks, ambient load, daily temperature, a damage event at 1800 s) solved in
this process on one core (its records one after another, :func:`vbi.monitor.record.solve_record`) against the same
vehicles' crossings one by one (:func:`vbi.coupling.solve_events`, each vehicle alone on a deck at rest, its own
crossing model per variant and lane), alternating record by record, several repeats: the median of the paired
ratios timeline / crossings in CPU and wall time (target <= 1.5) and the timeline's multiple of real time; where a
timeline run's time goes (cProfile); then the whole command ``vbi monitor --workers 2`` (a local cluster's start
included). Asserts nothing.

Run: .venv/bin/python bench/bench_monitor.py [REPEATS] [DURATION_S]   (default 3 repeats of the whole hour; a shorter
DURATION_S keeps its first seconds)
"""

import cProfile
import dataclasses
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from vbi.coupling import build_crossing_model, solve_events
from vbi.monitor.model import TimelineModel
from vbi.monitor.record import solve_record
from vbi.monitor.timeline import load_timeline
from vbi_common.scenario import parse_scenario
from vbi_common.threads import one_blas_thread

ROOT = Path(__file__).resolve().parent.parent
TIMELINE = ROOT / "msg_config" / "monitoring_hour.yaml"
#: Where a timeline's time goes: (file, function, calling function or None) of a profile, cumulative times.
PARTS = {
    "groups (the tyres' iteration)": ("vbi/monitor/group.py", "solve_group", None),
    "ambient forces": ("bridge_sim/ambient.py", "modal_forces", None),
    "free stretches (propagation)": ("bridge_sim/response.py", "propagate", "free_run"),
    "sensor samples": ("vbi/monitor/record.py", "put", None),
}


def crossing_models(model: TimelineModel) -> dict:
    """A crossing model per (variant, lane) of the timeline's vehicles, from the timeline's scenario."""
    base, models = model.timeline.scenario.model_dump(), {}
    for row in range(len(model.motions)):
        key = (model.variant(row), float(model.events.lane_offset_m[row]))
        if key not in models:
            data = {**base, "vehicle": model.timeline.variants[key[0]].model_dump(),
                    "crossing": {**base["crossing"], "right_tyre_offset_m": key[1]}}
            models[key] = build_crossing_model(parse_scenario(data))
    return models


def record_vehicles(model: TimelineModel) -> list[list[int]]:
    """Per record, the vehicles of the groups that start inside it (each vehicle in one record)."""
    timeline, rows = model.timeline, []
    for record in range(timeline.record_count):
        samples = timeline.record_samples(record)
        first, stop = samples.start * timeline.decimation, samples.stop * timeline.decimation
        rows.append([row for group in model.groups if first <= group.first_step < stop for row in group.vehicles])
    return rows


def crossings(model: TimelineModel, models: dict, rows: list[int]) -> None:
    for row in rows:
        key = (model.variant(row), float(model.events.lane_offset_m[row]))
        solve_events(models[key], [[dataclasses.replace(model.motions[row], entry_time_s=0.0)]])


def timeline_seconds(model: TimelineModel) -> float:
    start = time.perf_counter()
    for record in range(model.timeline.record_count):
        solve_record(model, record)
    return time.perf_counter() - start


def clocks(function, *args) -> tuple[float, float]:
    """The wall time and this process's CPU time of a call [s]."""
    wall, cpu = time.perf_counter(), time.process_time()
    function(*args)
    return time.perf_counter() - wall, time.process_time() - cpu


def paired_run(model: TimelineModel, models: dict, vehicles: list[list[int]], timeline_first: bool) -> np.ndarray:
    """The whole timeline and its vehicles' crossings, alternating record by record (the machine's load changes
    within seconds): (wall, CPU) seconds of the crossings, then of the timeline."""
    totals = np.zeros((2, 2))
    for record, rows in enumerate(vehicles):
        calls = [(1, solve_record, model, record), (0, crossings, model, models, rows)]
        for index, function, *args in calls if timeline_first else calls[::-1]:
            totals[index] += clocks(function, *args)
    return totals


def breakdown(model: TimelineModel) -> None:
    """One timeline run under cProfile: the cumulative time of each part (profiling slows the many small calls)."""
    profile = cProfile.Profile()
    profile.runcall(timeline_seconds, model)
    stats = pstats.Stats(profile).stats
    total = max(entry[3] for entry in stats.values())
    print(f"where the time goes (cProfile, {total:.1f} s in all):")
    rest = total
    for part, (path, name, caller) in PARTS.items():
        seconds = 0.0
        for (file, _, function), entry in stats.items():
            if file.endswith(path) and function == name:
                seconds += entry[3] if caller is None else sum(
                    times[3] for (_, _, calling), times in entry[4].items() if calling == caller)
        rest -= seconds
        print(f"  {part:32s} {seconds:6.1f} s  {100 * seconds / total:3.0f} %")
    print(f"  {'the rest':32s} {rest:6.1f} s  {100 * rest / total:3.0f} %")


def command_seconds(timeline: Path, out: Path) -> float:
    command = [sys.executable, "-m", "vbi.cli", "monitor", str(timeline), "--out", str(out), "--workers", "2",
               "--quiet"]
    start = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True, cwd=ROOT, timeout=3600)
    return time.perf_counter() - start


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    spec = yaml.safe_load(TIMELINE.read_text())
    duration_s = float(sys.argv[2]) if len(sys.argv) > 2 else spec["duration_s"]
    load = os.getloadavg()
    print(f"load average at start {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "timeline.yaml"
        events = [event for event in spec["events"] if event["time_s"] < duration_s]
        path.write_text(yaml.safe_dump({**spec, "duration_s": duration_s, "events": events}))
        model = TimelineModel(load_timeline(path))
        groups = [len(group.vehicles) for group in model.groups]
        print(f"{duration_s:g} s: {len(model.motions)} vehicles in {len(groups)} groups "
              f"({sum(size > 1 for size in groups)} of several vehicles, the largest {max(groups)}), "
              f"{model.timeline.record_count} records")
        with one_blas_thread():
            models = crossing_models(model)
            vehicles = record_vehicles(model)
            paired_run(model, models, vehicles, True)  # warm-up: the states' modes, shapes and oscillators built
            runs = []
            for repeat in range(repeats):
                runs.append(paired_run(model, models, vehicles, repeat % 2 == 0))
                (alone, alone_cpu), (timeline, timeline_cpu) = runs[-1]
                cpu = timeline_cpu / alone_cpu
                print(f"  repeat {repeat + 1}: crossings one by one {alone:.1f} s, timeline {timeline:.1f} s, "
                      f"ratio {timeline / alone:.2f} wall, {cpu:.2f} CPU; real time x{duration_s / timeline:.0f}")
            for clock, name in ((1, "CPU"), (0, "wall")):
                ratio = statistics.median(run[1, clock] / run[0, clock] for run in runs)
                timeline = statistics.median(run[1, clock] for run in runs)
                print(f"median of {repeats} paired ratios timeline / crossings ({name} time): {ratio:.2f} "
                      f"(target <= 1.5); timeline median {timeline:.1f} s, x{duration_s / timeline:.0f} real time")
            breakdown(model)
        seconds = command_seconds(path, Path(folder) / "monitor.zarr")
        print(f"vbi monitor --workers 2 (whole command): {seconds:.1f} s, x{duration_s / seconds:.0f} real time")


if __name__ == "__main__":
    main()
