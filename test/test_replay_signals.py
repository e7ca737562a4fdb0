"""replay_node as a user runs it: it stops promptly on SIGINT/SIGTERM (even between slow paced messages), takes
an integer for a float parameter, and refuses a bad ROS_DOMAIN_ID at once in one plain line."""

import queue
import signal
import subprocess
import sys
import threading
import time

import pytest
from mcap.reader import make_reader

from test.conftest import ROOT

SAMPLE = ROOT / "bags" / "paper_three_span_20ms.mcap"


def replay(*parameters: str) -> list[str]:
    """The command line of replay_node on the sample log with these ``name:=value`` parameters."""
    command = [sys.executable, "-m", "vbi.ros.replay_node", "--ros-args", "-p", f"input:={SAMPLE}"]
    for parameter in parameters:
        command += ["-p", parameter]
    return command


class Lines:
    """The stderr lines of a running process, read by a thread so that the test can wait for one."""

    def __init__(self, process: subprocess.Popen):
        self.lines: list[str] = []
        self._queue: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, args=(process.stderr,), daemon=True).start()

    def _read(self, stream) -> None:
        for line in stream:
            self._queue.put(line.rstrip("\n"))

    def wait_for(self, text: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self._queue.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                break
            self.lines.append(line)
            if text in line:
                return line
        raise AssertionError(f"no line with {text!r} within {timeout_s} s; got {self.lines}")


def sample_message_count() -> int:
    with open(SAMPLE, "rb") as stream:
        return make_reader(stream).get_summary().statistics.message_count


@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_a_slow_replay_promptly(number, ros_environment):
    process = subprocess.Popen(replay("rate:=0.01"), env=ros_environment, cwd=ROOT,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        lines = Lines(process)
        lines.wait_for("replaying", timeout_s=60)
        process.send_signal(number)
        code = process.wait(timeout=20)  # the replay alone would take over 500 s at rate 0.01
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert code == 128 + number
    line = lines.wait_for("replayed", timeout_s=5)
    assert f"(stopped by signal {int(number)})" in line
    assert int(line.split("replayed ")[1].split()[0]) < sample_message_count()


def test_an_integer_rate_is_accepted(ros_environment):
    result = subprocess.run(replay("rate:=0", "startup_timeout_s:=5"), env=ros_environment,
                            cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert f"replayed {sample_message_count()} messages" in result.stderr


@pytest.mark.parametrize("value, reason", [("abc", "expecting type 'DOUBLE'"), ("true", "expecting type 'DOUBLE'"),
                                           ("5000", "out of range"), ("-1", "out of range"),
                                           ("1000.5", "out of range")])
def test_a_bad_rate_is_one_line(value, reason, ros_environment):
    result = subprocess.run(replay(f"rate:={value}"), env=ros_environment, cwd=ROOT,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("replay_node: error: bad parameter: ") and "rate" in lines[0] and reason in lines[0]


@pytest.mark.parametrize("domain", ["300", "233", "-1", "abc", "1.5"])
def test_a_bad_domain_id_is_refused_at_once(domain, ros_environment):
    environment = {**ros_environment, "ROS_DOMAIN_ID": domain}
    result = subprocess.run(replay("rate:=0"), env=environment, cwd=ROOT, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.splitlines() == [
        f"replay_node: error: ROS_DOMAIN_ID: must be an integer in 0..232 (0..101 recommended on Linux), got {domain!r}"
    ]


def test_the_replay_follows_simulation_time():
    """Issue 22, item 18: the replay orders and paces by the header stamps (simulation time, read here with
    mcap-ros2-support), not by the log times, which are the recorder's receive times (wall clock)."""
    from mcap_ros2.decoder import DecoderFactory

    from vbi.ros.replay_node import replay_schedule

    stamps, log_times = [], []
    with open(SAMPLE, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, record, message in reader.iter_decoded_messages(log_time_order=True):
            stamp = message.clock if channel.topic == "/clock" else message.header.stamp
            stamps.append((stamp.sec * 1_000_000_000 + stamp.nanosec, channel.topic))
            log_times.append(record.log_time)
    schedule = replay_schedule(SAMPLE, sorted({topic for _, topic in stamps}))
    times = [moment for moment, _, _ in schedule]
    assert times == sorted(times) and sorted((moment, topic) for moment, topic, _ in schedule) == sorted(stamps)
    simulated_s = (max(stamps)[0] - min(stamps)[0]) / 1e9
    assert (times[-1] - times[0]) / 1e9 == pytest.approx(simulated_s, abs=1e-9)
    # the log times of this log span the wall time of its recording, shorter than the crossing it holds
    assert (max(log_times) - min(log_times)) / 1e9 < simulated_s - 1.0
