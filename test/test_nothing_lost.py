"""Nothing lost at the --bag path (issue 16, cases 1-3 and 11), with real processes: one writer per path, an
existing log replaced only by a complete one, values the nodes refuse refused before anything starts, many
sensor topics, a killed recorder's log recovered, and paths whose names are not UTF-8."""

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from test.conftest import PAPER_SCENARIO, ROOT
from test.test_faults import start_node, start_vbi_run, stop, wait_for_children, wait_for_line
from vbi_common.files import incomplete_path, lock_path, recording_path

SAMPLE_LOG = ROOT / "bags" / "paper_three_span_20ms.mcap"


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def message_count(path: Path) -> int:
    with open(path, "rb") as stream:
        return make_reader(stream).get_summary().statistics.message_count


def wait_for(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def vbi(environment: dict, *args: str, timeout: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vbi.cli", *args], env=environment, capture_output=True, text=True,
                          errors="surrogateescape", timeout=timeout)


def test_a_second_run_on_the_same_bag_is_refused_at_once(ros_environment, tmp_path):
    bag = tmp_path / "shared.mcap"
    first = start_vbi_run(ros_environment, bag, "--speed-m-s", "10", "--window-steps", "1")
    try:
        wait_for_children(first)
        assert lock_path(bag).exists()
        second = start_vbi_run(ros_environment, bag, "--speed-m-s", "20")
        _, errors = second.communicate(timeout=60)
        assert second.returncode == 2
        assert errors.strip().splitlines() == [
            f"vbi: error: --bag: {bag} is being written by another run (pid {first.pid}); choose another path or "
            "wait for it to finish"]
        # A recorder started by hand on the same file is refused the same way, while the first run goes on.
        recorder = subprocess.run(
            [sys.executable, "-m", "vbi.ros.recorder_node", "--ros-args", "-p", f"output:={bag}"],
            env=ros_environment, capture_output=True, text=True, timeout=60)
        assert recorder.returncode == 2 and "is being written by another run" in recorder.stderr
        output, errors = first.communicate(timeout=240)
    finally:
        stop(first)
    assert first.returncode == 0, errors
    recorded = int(output.split("recorded ")[1].split()[0])
    assert message_count(bag) == recorded > 0
    assert not lock_path(bag).exists() and sorted(p.name for p in tmp_path.iterdir()) == ["shared.mcap"]


@pytest.mark.parametrize("arguments, option", [
    (["--real-time-factor", "-1"], "--real-time-factor: must be in [0, 1000], got -1"),
    (["--real-time-factor", "5000"], "--real-time-factor: must be in [0, 1000], got 5000"),
    (["--step-timeout-s", "1e9"], "--step-timeout-s: must be in [0.05, 3600], got 1e+09"),
    (["--step-timeout-s", "0.01"], "--step-timeout-s: must be in [0.05, 3600], got 0.01"),
    (["--window-steps", "2000000000"], "--window-steps: must be in [-1, 1000000000], got 2000000000"),
    (["--window-steps", "2000000000"], "--window-steps: must be in [-1, 1000000000], got 2000000000"),
    (["--seed", str(2**63)], "argument --seed: must be 0 to 4294967295"),
    (["--speed-m-s", "600"], "argument --speed-m-s: must be 0.01 to 500 m/s"),
])
def test_a_value_the_nodes_refuse_is_refused_before_anything_starts(arguments, option, ros_environment, tmp_path):
    bag = tmp_path / "victim.mcap"
    shutil.copy(SAMPLE_LOG, bag)
    before = digest(bag)
    result = vbi(ros_environment, "run", str(PAPER_SCENARIO), "--speed-m-s", "20", "--bag", str(bag), *arguments,
                 timeout=60)
    assert result.returncode == 2
    assert option in result.stderr.strip().splitlines()[-1]
    assert "Traceback" not in result.stderr and "node logs" not in result.stderr
    assert digest(bag) == before and sorted(p.name for p in tmp_path.iterdir()) == ["victim.mcap"]


def test_a_failed_run_leaves_an_existing_log_alone(ros_environment, tmp_path):
    bag = tmp_path / "victim.mcap"
    shutil.copy(SAMPLE_LOG, bag)
    before = digest(bag)
    run = start_vbi_run(ros_environment, bag, "--speed-m-s", "10", "--window-steps", "1", "--step-timeout-s", "2")
    try:
        children = wait_for_children(run)
        wait_for(lambda: any(tmp_path.glob(".*.recording-*.mcap")) and
                 next(tmp_path.glob(".*.recording-*.mcap")).stat().st_size > 30_000, 90, "the recording to grow")
        os.kill(children["vehicle_node"], signal.SIGKILL)
        _, errors = run.communicate(timeout=90)
    finally:
        stop(run)
    assert run.returncode == 1
    assert digest(bag) == before
    incomplete = incomplete_path(bag)
    assert f"the log of what was committed is {incomplete} (valid MCAP, {message_count(incomplete)} messages); " \
           f"{bag} was not changed" in errors
    assert sorted(p.name for p in tmp_path.iterdir()) == ["victim.incomplete.mcap", "victim.mcap"]


def test_a_killed_recorder_log_is_recovered_by_vbi_run(ros_environment, tmp_path):
    bag = tmp_path / "run.mcap"
    run = start_vbi_run(ros_environment, bag, "--speed-m-s", "10", "--window-steps", "1")
    try:
        children = wait_for_children(run)
        pattern = f".*.recording-{children['recorder_node']}.mcap"
        wait_for(lambda: any(tmp_path.glob(pattern)) and next(tmp_path.glob(pattern)).stat().st_size > 30_000, 90,
                 "the recording to grow")
        os.kill(children["recorder_node"], signal.SIGKILL)
        _, errors = run.communicate(timeout=90)
    finally:
        stop(run)
    assert run.returncode != 0 and "recorder_node was killed by signal 9" in errors
    incomplete = incomplete_path(bag)
    recovered = message_count(incomplete)
    assert recovered > 0
    assert f"what it had written was recovered into {incomplete} (valid MCAP, {recovered} messages)" in errors
    assert not bag.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["run.incomplete.mcap"]


def many_points_scenario(tmp_path: Path, count: int) -> Path:
    points = "\n".join(f"    - {{id: {index + 1}, x_m: {1.0 + index % 78:.1f}, y_m: {2.0 * (index // 78):.1f}}}"
                       for index in range(count))
    text = PAPER_SCENARIO.read_text().replace("sensors:\n", f"sensors:\n  points:\n{points}\n", 1)
    path = tmp_path / f"points_{count}.yaml"
    path.write_text(text)
    return path


def test_many_sensor_topics_are_recorded_in_full(ros_environment, tmp_path):
    """100 points (300 sensor topics): the bridge publishes the whole crossing's 312,000 sensor messages after
    the final commit, far longer than the 2 s step timeout, yet neither peer takes the other for lost."""
    scenario = many_points_scenario(tmp_path, 100)
    bag = tmp_path / "points.mcap"
    result = vbi(ros_environment, "run", str(scenario), "--speed-m-s", "20", "--bag", str(bag),
                 "--step-timeout-s", "2", timeout=300)
    assert result.returncode == 0, result.stderr
    samples = 5197 // 5 + 1
    assert message_count(bag) == 300 * samples + samples + 5 * samples


def test_paths_that_are_not_utf8(ros_environment, tmp_path):
    folder = Path(os.fsdecode(bytes(tmp_path) + b"/caf\xe9"))
    folder.mkdir()
    scenario = folder / os.fsdecode(b"sc\xe9nario.yaml")
    shutil.copy(PAPER_SCENARIO, scenario)
    bag = folder / os.fsdecode(b"r\xe9sultat.mcap")
    result = vbi(ros_environment, "run", str(scenario), "--speed-m-s", "40", "--bag", str(bag))
    assert result.returncode == 0, result.stderr
    assert message_count(bag) > 0
    assert sorted(os.listdir(folder)) == sorted([scenario.name, bag.name])


def test_recorder_by_hand_names_its_files(ros_environment, tmp_path):
    """Started alone and stopped, the recorder renames what it wrote to the incomplete path, not the output; its
    start line names that path with its folder."""
    bag = tmp_path / "alone.mcap"
    log = tmp_path / "recorder.log"
    recorder = start_node("recorder_node", ros_environment, log, output=str(bag))
    try:
        wait_for_line(log, "recording 33 topics")
        assert f"to {incomplete_path(bag)} if the run does not finish" in log.read_text()
        assert recording_path(bag, recorder.pid).exists() and lock_path(bag).exists()
        recorder.send_signal(signal.SIGINT)
        assert recorder.wait(timeout=30) == 130
    finally:
        stop(recorder)
    assert not bag.exists() and not lock_path(bag).exists()
    assert message_count(incomplete_path(bag)) == 0


def test_vbi_run_says_when_a_tyre_leaves_the_road(ros_environment, tmp_path):
    """ISO class H at 20 m/s lifts a tyre off the road (its load turns upward, which the linear model cannot
    represent): the run completes and says so, as vbi simulate does."""
    scenario = tmp_path / "class_h.yaml"
    scenario.write_text(PAPER_SCENARIO.read_text().replace("roughness_class: damaged", "roughness_class: H"))
    bag = tmp_path / "h.mcap"
    result = vbi(ros_environment, "run", str(scenario), "--speed-m-s", "20", "--road", "rough", "--bag", str(bag))
    assert result.returncode == 0, result.stderr
    simulated = vbi(ros_environment, "simulate", str(scenario), "--speed-m-s", "20", "--road", "rough")
    warning = [line for line in simulated.stderr.splitlines() if "leaves the road" in line]
    assert len(warning) == 1 and warning[0] in result.stderr.splitlines()


def test_recorder_by_hand_refuses_an_existing_log(ros_environment, tmp_path):
    """Issue 22, item 19: a recorder started by hand on an existing log is refused in one line, exit 2, before it
    writes anything (as vbi run refuses a bag another run holds); nothing beside the log is left."""
    bag = tmp_path / "kept.mcap"
    shutil.copy(SAMPLE_LOG, bag)
    before = digest(bag)
    result = subprocess.run([sys.executable, "-m", "vbi.ros.recorder_node", "--ros-args", "-p", f"output:={bag}"],
                            env=ros_environment, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip().splitlines() == [
        f"recorder_node: error: parameter output: {bag} already holds a log; choose another path, or set "
        "overwrite:=true to replace it with this run's log once the run finishes"]
    assert digest(bag) == before and list(tmp_path.iterdir()) == [bag]


def test_recorder_by_hand_replaces_a_log_when_told(ros_environment, tmp_path):
    """With overwrite:=true the existing log is replaced, by the complete log of a run that finished."""
    bag = tmp_path / "replaced.mcap"
    shutil.copy(SAMPLE_LOG, bag)
    before = digest(bag)
    logs = {node: tmp_path / f"{node}.log" for node in ("recorder_node", "bridge_node", "vehicle_node")}
    processes = [start_node("recorder_node", ros_environment, logs["recorder_node"], output=str(bag), overwrite=True)]
    try:
        wait_for_line(logs["recorder_node"], "recording 33 topics")
        processes += [start_node(node, ros_environment, logs[node], wait_for_subscribers=1, low_latency=False,
                                 **({"speed_m_s": 40.0} if node == "vehicle_node" else {}))
                      for node in ("bridge_node", "vehicle_node")]
        codes = [process.wait(timeout=240) for process in processes]
    finally:
        stop(*processes)
    assert codes == [0, 0, 0], {node: log.read_text()[-2000:] for node, log in logs.items()}
    assert digest(bag) != before and message_count(bag) > 0 and not incomplete_path(bag).exists()
