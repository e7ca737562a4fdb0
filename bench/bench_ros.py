"""The node suite against the in-process solve (same code, different transport). Asserts nothing.

* W = whole crossing: the vehicle node's solve time (handshake excluded) against solve_crossings in-process —
  target <= 2x — as the median of ratios, each ROS run paired with in-process solves in the same minute (the
  machine's speed drifts by 1.5x within minutes); also without the pipeline over parts (parts = 1), and the
  whole `vbi run` wall time (three processes starting, discovery, recording).
* W = 1: lockstep steps per second including sub-iterations — target >= 1,000 steps/s — with and without the
  nodes' CPU latency request (low_latency), and, for scale, the bare round trip of a JointState between two
  rclpy processes measured in the same minutes.

Run: .venv/bin/python bench/bench_ros.py   (uses its own ROS domain, LOCALHOST discovery)
"""

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ros_round_trip import round_trip_us
from vbi.coupling import build_crossing_model, solve_crossings
from vbi_common.ros_env import DomainLease, localhost_environment
from vbi_common.scenario import load_scenario
from vbi_common.threads import single_threaded_blas

SCENARIO = Path(__file__).resolve().parent.parent / "msg_config" / "paper_three_span.yaml"
SPEED = 20.0


def ros_run(environment, window_steps: int, work: Path) -> dict:
    bag = work / f"run_{window_steps}.mcap"
    command = [sys.executable, "-m", "vbi.cli", "run", str(SCENARIO), "--speed-m-s", str(SPEED), "--bag", str(bag)]
    if window_steps:
        command += ["--window-steps", str(window_steps)]
    start = time.perf_counter()
    result = subprocess.run(command, env=environment, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if result.returncode != 0:
        raise SystemExit(result.stderr)
    line = result.stdout.splitlines()[0]
    return {"wall_s": wall, "line": line}


def vehicle_solve_seconds(environment, window_steps: int, work: Path, parts: int | None = None,
                          low_latency: bool = True):
    """Run the nodes directly to read the vehicle node's own solve time from its summary: (solve s, iterations,
    windows, seconds spent publishing the vehicle's streams)."""
    summary = work / f"vehicle_{window_steps}.json"
    params = ["-p", f"scenario:={SCENARIO}", "-p", f"low_latency:={str(low_latency).lower()}"]
    bridge = subprocess.Popen([sys.executable, "-m", "vbi.ros.bridge_node", "--ros-args", *params],
                              env=environment, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        subprocess.run([sys.executable, "-m", "vbi.ros.vehicle_node", "--ros-args", *params,
                        "-p", f"speed_m_s:={SPEED}", "-p", f"window_steps:={window_steps}",
                        "-p", f"summary_path:={summary}",
                        *([] if parts is None else ["-p", f"parts:={parts}"])], env=environment, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        bridge.wait(timeout=60)
    finally:
        if bridge.poll() is None:
            bridge.kill()
    data = json.loads(summary.read_text())
    return data["solve_wall_s"], data["iterations"], data["windows"], data["stream_publish_s"]


def in_process_seconds(model) -> float:
    samples = []
    for _ in range(3):
        start = time.perf_counter()
        solve_crossings(model, [SPEED], window_steps=0)
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def main() -> None:
    limit = single_threaded_blas()  # noqa: F841
    scenario = load_scenario(SCENARIO)
    model = build_crossing_model(scenario)
    (result,) = solve_crossings(model, [SPEED], window_steps=0)
    steps = result.times_s.size - 1
    rounds = {"pipelined": [], "one part": []}
    with DomainLease() as lease, tempfile.TemporaryDirectory() as folder:
        environment = localhost_environment(lease.domain_id)
        work = Path(folder)
        for _ in range(7):
            for label, parts in (("pipelined", None), ("one part", 1)):
                before = in_process_seconds(model)
                run = vehicle_solve_seconds(environment, 0, work, parts)
                rounds[label].append((run, (before + in_process_seconds(model)) / 2))
        stepwise_runs, stepwise_blocking = [], []
        for _ in range(3):
            stepwise_runs.append(vehicle_solve_seconds(environment, 1, work))
            stepwise_blocking.append(vehicle_solve_seconds(environment, 1, work, low_latency=False))
        run = ros_run(environment, 0, work)
        floor_us = round_trip_us(environment)
    in_process = statistics.median(seconds for _, seconds in rounds["pipelined"])
    stepwise = statistics.median(seconds for seconds, *_ in stepwise_runs)
    _, iterations, windows, _ = stepwise_runs[0]
    print(f"crossing at {SPEED:g} m/s, {steps} steps")
    print(f"  in-process solve, W = whole: {in_process * 1e3:.1f} ms (median, measured beside each ROS run)")
    for label, pairs in rounds.items():
        ratios = sorted(run[0] / seconds for run, seconds in pairs)
        lockstep = statistics.median((run[0] - run[3]) / seconds for run, seconds in pairs)
        print(f"  ROS nodes, W = whole, {label}: {statistics.median(run[0] for run, _ in pairs) * 1e3:.1f} ms = "
              f"{statistics.median(ratios):.1f}x in-process (median of 7 paired ratios, {ratios[0]:.1f}-{ratios[-1]:.1f}x; "
              f"target <= 2x); without publishing the vehicle's 4,160 stream messages {lockstep:.1f}x")
    print(f"  ROS nodes, W = 1: {stepwise:.2f} s (median of 3) for {windows} windows ({iterations} iterations, "
          f"one request/response round trip per converged window): {windows / stepwise:,.0f} steps/s "
          f"(target >= 1,000; runs: {', '.join(f'{windows / seconds:,.0f}' for seconds, *_ in stepwise_runs)}); "
          f"{stepwise / windows * 1e6:,.0f} us per step against a bare round trip of the same serialised JointState of "
          f"{floor_us:.0f} us (bench/ros_round_trip.py, same minutes)")
    blocking = statistics.median(seconds for seconds, *_ in stepwise_blocking)
    print(f"  ROS nodes, W = 1 without the CPU latency request (low_latency false): {windows / blocking:,.0f} steps/s "
          f"(median of 3, alternating with the runs above)")
    print(f"  vbi run (3 processes, discovery, 33,280 messages recorded), W = whole: {run['wall_s']:.1f} s wall")


if __name__ == "__main__":
    main()
