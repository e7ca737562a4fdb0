"""The node suite against the in-process solve (same code, different transport): the bridge node drives the
iteration (vbi/protocol.py BridgeSession) over per-vehicle deflection/loads topics, one vehicle node per vehicle.
Asserts nothing.

* W = whole crossing, one vehicle (msg_config/paper_three_span.yaml, 20 m/s), the nodes on the CPUs `vbi run`
  gives them (the ``cpu`` parameter, vbi.ros.latency.run_cpus) and the bridge's default window_parts,
  alternating with window_parts 2 and with the nodes not pinned: the bridge node's lockstep time
  (summary "statistics"/"lockstep_wall_s": from the start of the iteration to the last commit) against
  solve_crossings(model, [20.0], window_steps=0) in-process, measured just before and after each ROS run (the
  machine's speed drifts by 1.5x within minutes): the median of 7 paired ratios and their range — target <= 2x.
* W = whole, three vehicles (msg_config/three_vehicle_traffic.yaml: paper_car, truck, oncoming; three vehicle
  nodes) against solve_traffic(model, window_steps=0), paired the same way — target <= 2.5x.
* W = 1, one vehicle: steps per second on the nodes, windows / lockstep_wall_s (median of 3) — target >= 1,000 —
  with and without the nodes' CPU latency request (low_latency), alternating, and for scale the bare round trip
  of a JointState between two rclpy processes (bench/ros_round_trip.py) in the same minutes.
* The whole `vbi run --window-steps 1` (paper, 20 m/s, recorder attached) wall time, median of 3 quiet and 3 with
  one busy process (`python -c "while True: pass"`) beside it, and where the time goes: before the nodes start
  (the command's imports and preflight), the bridge's lockstep, the rest of the suite (node start-up, discovery,
  handshake, recorder closing the log), and after the suite (the command's exit).

The nodes are started directly, as
  python -m vbi.ros.bridge_node --ros-args -p scenario:=PATH -p window_steps:=W -p wait_for_subscribers:=0
      -p summary_path:=F
  python -m vbi.ros.vehicle_node --ros-args -p scenario:=PATH -p vehicle:=NAME -p speed_m_s:=20
      -p wait_for_subscribers:=0 -p summary_path:=G        (one per vehicle)
in an own ROS domain with LOCALHOST discovery.

Run: .venv/bin/python bench/bench_ros.py   (a few minutes; do not run it beside the test suite)
"""

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ros_round_trip import round_trip_us

from vbi.coupling import build_crossing_model, solve_crossings, solve_traffic
from vbi.ros.latency import run_cpus
from vbi.ros.ros_env import DomainLease, localhost_environment
from vbi_common.scenario import load_scenario
from vbi_common.threads import single_threaded_blas

CONFIG = Path(__file__).resolve().parent.parent / "msg_config"
PAPER = CONFIG / "paper_three_span.yaml"
TRAFFIC = CONFIG / "three_vehicle_traffic.yaml"
SPEED = 20.0
PAIRS = 7
REPEATS = 3
TIMEOUT_S = 180.0

#: `vbi run` with run_suite wrapped to keep what it returns (the nodes' summaries) and when it was called.
VBI_RUN = """
import json, sys, time
from pathlib import Path
import vbi.ros.run as run
original, out = run.run_suite, Path(sys.argv.pop(1))
def recorded(request):
    called = time.monotonic()
    summaries, wall_s = original(request)
    out.write_text(json.dumps({"summaries": summaries, "suite_wall_s": wall_s, "suite_called": called}))
    return summaries, wall_s
run.run_suite = recorded
from vbi.cli import main
sys.exit(main(sys.argv[1:]))
"""


def node_run(environment, scenario: Path, vehicles: list[str], window_steps: int, work: Path,
             low_latency: bool = True, window_parts: int | None = None, pinned: bool = True) -> dict:
    """Bridge and vehicle nodes run directly (``pinned``: on the CPUs `vbi run` gives them); the bridge's summary
    statistics plus the vehicles' stream_publish_s."""
    bridge_summary = work / "bridge.json"
    common = ["-p", f"scenario:={scenario}", "-p", "wait_for_subscribers:=0",
              "-p", f"low_latency:={str(low_latency).lower()}"]
    cpus = run_cpus(len(vehicles), sorted(os.sched_getaffinity(0))) if pinned else [-1] * (len(vehicles) + 1)
    for stale in work.glob("*.json"):
        stale.unlink()
    children = [subprocess.Popen(
        [sys.executable, "-m", "vbi.ros.bridge_node", "--ros-args", *common, "-p", f"window_steps:={window_steps}",
         "-p", f"summary_path:={bridge_summary}", "-p", f"cpu:={cpus[0]}",
         *(["-p", f"window_parts:={window_parts}"] if window_parts else [])], env=environment,
         stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)]
    for name, cpu in zip(vehicles, cpus[1:]):
        children.append(subprocess.Popen(
            [sys.executable, "-m", "vbi.ros.vehicle_node", "--ros-args", *common, "-p", f"vehicle:={name}",
             "-p", f"speed_m_s:={SPEED}", "-p", f"summary_path:={work / f'vehicle_{name}.json'}", "-p", f"cpu:={cpu}"],
            env=environment, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    try:
        codes = [child.wait(timeout=TIMEOUT_S) for child in children]
    finally:
        for child in children:
            if child.poll() is None:
                child.kill()
                child.wait()
    if any(codes):
        raise SystemExit(f"node exit codes {codes} (scenario {scenario.name}, W = {window_steps})")
    result = dict(json.loads(bridge_summary.read_text())["statistics"])
    result["stream_publish_s"] = max(json.loads((work / f"vehicle_{name}.json").read_text())["stream_publish_s"]
                                     for name in vehicles)
    return result


def in_process_seconds(solve) -> float:
    samples = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        solve()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def paired(environment, scenario: Path, vehicles: list[str], solve, work: Path,
           variants: tuple[dict, ...] = ({},)) -> list[list[tuple[dict, float]]]:
    """PAIRS rounds of ROS runs at W = whole, one per variant (keyword arguments of :func:`node_run`), each with
    the in-process solve just before and after (their mean); per variant its pairs."""
    pairs: list[list[tuple[dict, float]]] = [[] for _ in variants]
    for _ in range(PAIRS):
        for runs, variant in zip(pairs, variants):
            before = in_process_seconds(solve)
            run = node_run(environment, scenario, vehicles, 0, work, **variant)
            runs.append((run, (before + in_process_seconds(solve)) / 2))
    return pairs


def vbi_run(environment, work: Path) -> dict:
    """One whole `vbi run --window-steps 1` (paper, 20 m/s, recorder attached) and where its time went."""
    bag, out = work / "run.mcap", work / "vbi_run.json"
    bag.unlink(missing_ok=True)
    command = [sys.executable, "-c", VBI_RUN, str(out), "run", str(PAPER), "--speed-m-s", str(SPEED),
               "--window-steps", "1", "--bag", str(bag)]
    start = time.monotonic()
    result = subprocess.run(command, check=False, env=environment, capture_output=True, text=True,
                            timeout=TIMEOUT_S)
    wall = time.monotonic() - start
    if result.returncode != 0:
        raise SystemExit(result.stderr)
    data = json.loads(out.read_text())
    lockstep = data["summaries"]["bridge_node"]["statistics"]["lockstep_wall_s"]
    before = data["suite_called"] - start
    return {"wall": wall, "before": before, "lockstep": lockstep, "suite_rest": data["suite_wall_s"] - lockstep,
            "after": wall - before - data["suite_wall_s"], "other": wall - lockstep}


def median_row(runs: list[dict]) -> dict:
    return {key: statistics.median(run[key] for run in runs) for key in runs[0]}


def print_paired(label: str, pairs, target: str) -> None:
    ratios = sorted(run["lockstep_wall_s"] / seconds for run, seconds in pairs)
    lockstep = statistics.median(run["lockstep_wall_s"] for run, _ in pairs)
    in_process = statistics.median(seconds for _, seconds in pairs)
    streams = statistics.median(run["stream_publish_s"] for run, _ in pairs)
    run = pairs[0][0]
    print(f"  {label}, W = whole: lockstep {lockstep * 1e3:.1f} ms against {in_process * 1e3:.1f} ms in-process "
          f"(medians) = {statistics.median(ratios):.2f}x (median of {len(ratios)} paired ratios, "
          f"{ratios[0]:.2f}-{ratios[-1]:.2f}x; target {target}); {run['windows']} window(s), {run['iterations']} "
          f"iterations, residual {run['residual']:.1e}; vehicle stream publishing {streams * 1e3:.1f} ms (median, "
          f"largest vehicle)")
    print(f"    ratios: {', '.join(f'{ratio:.2f}' for ratio in ratios)}")


def main() -> None:
    limit = single_threaded_blas()  # noqa: F841
    load_start = os.getloadavg()
    began = time.monotonic()
    paper_model = build_crossing_model(load_scenario(PAPER))
    traffic_scenario = load_scenario(TRAFFIC)
    traffic_model = build_crossing_model(traffic_scenario)
    traffic_vehicles = [entry.name for entry in traffic_scenario.vehicles()]
    paper_vehicles = [entry.name for entry in load_scenario(PAPER).vehicles(SPEED)]
    (result,) = solve_crossings(paper_model, [SPEED], window_steps=0)
    steps = result.times_s.size - 1
    with DomainLease() as lease, tempfile.TemporaryDirectory() as folder:
        environment = localhost_environment(lease.domain_id)
        work = Path(folder)
        one, one_parts, one_free = paired(environment, PAPER, paper_vehicles,
                                          lambda: solve_crossings(paper_model, [SPEED], window_steps=0), work,
                                          ({}, {"window_parts": 2}, {"pinned": False}))
        three, three_free = paired(environment, TRAFFIC, traffic_vehicles,
                                   lambda: solve_traffic(traffic_model, window_steps=0), work, ({}, {"pinned": False}))
        stepwise, blocking = [], []
        for _ in range(REPEATS):
            stepwise.append(node_run(environment, PAPER, paper_vehicles, 1, work))
            blocking.append(node_run(environment, PAPER, paper_vehicles, 1, work, low_latency=False))
        floor_us = round_trip_us(environment)
        quiet, busy = [], []
        for _ in range(REPEATS):
            quiet.append(vbi_run(environment, work))
        spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        try:
            for _ in range(REPEATS):
                busy.append(vbi_run(environment, work))
        finally:
            spinner.kill()
            spinner.wait()
    load_end = os.getloadavg()
    print(f"load average (1, 5, 15 min) at start {load_start[0]:.2f} {load_start[1]:.2f} {load_start[2]:.2f}, "
          f"at end {load_end[0]:.2f} {load_end[1]:.2f} {load_end[2]:.2f}; {time.monotonic() - began:.0f} s")
    print(f"crossing at {SPEED:g} m/s, {steps} steps")
    print_paired("one vehicle", one, "<= 2x")
    print_paired("one vehicle, window_parts 2", one_parts, "<= 2x")
    print_paired("one vehicle, not pinned", one_free, "<= 2x")
    print_paired("three vehicles", three, "<= 2.5x")
    print_paired("three vehicles, not pinned", three_free, "<= 2.5x")
    for label, runs in (("low_latency true", stepwise), ("low_latency false", blocking)):
        rates = [run["windows"] / run["lockstep_wall_s"] for run in runs]
        seconds = statistics.median(run["lockstep_wall_s"] for run in runs)
        print(f"  one vehicle, W = 1, {label}: {statistics.median(rates):,.0f} steps/s (median of {len(rates)}; "
              f"runs {', '.join(f'{rate:,.0f}' for rate in rates)}; target >= 1,000); {runs[0]['windows']} windows, "
              f"{runs[0]['iterations']} iterations, {seconds / runs[0]['windows'] * 1e6:,.0f} us per window")
    print(f"  bare round trip of a serialised JointState between two rclpy processes: {floor_us:.0f} us")
    print("  vbi run --window-steps 1 (paper, 20 m/s, recorder), s: wall | before the nodes | lockstep | rest of the "
          "suite | after the suite | other (wall - lockstep)")
    for label, runs in (("quiet", quiet), ("one busy process", busy)):
        for run in runs:
            print(f"    {label:16s} {run['wall']:5.2f} | {run['before']:4.2f} | {run['lockstep']:4.2f} | "
                  f"{run['suite_rest']:4.2f} | {run['after']:4.2f} | {run['other']:4.2f}")
        row = median_row(runs)
        print(f"    {label + ' median':16s} {row['wall']:5.2f} | {row['before']:4.2f} | {row['lockstep']:4.2f} | "
              f"{row['suite_rest']:4.2f} | {row['after']:4.2f} | {row['other']:4.2f}")


if __name__ == "__main__":
    main()
