"""``vbi run``: the node suite for one crossing — recorder, bridge and vehicle, each its own process.

Unless the user set them, the children get a free ROS_DOMAIN_ID (leased, so concurrent runs never share one)
and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST. The recorder starts first and the bridge waits for its
subscriptions, so nothing committed is missed. If any child fails, the others are stopped with SIGINT (the
recorder then closes a valid log) and the run names the failure; SIGINT/SIGTERM to ``vbi run`` do the same.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from vbi_common.errors import InputError, VbiError
from vbi_common.ros_env import DomainLease, localhost_environment

NODES = ("recorder_node", "bridge_node", "vehicle_node")
_STOP_GRACE_S = 10.0


class RunFailure(VbiError, RuntimeError):
    """A child node failed or the run was interrupted; the message names it."""

    def __init__(self, message: str, exit_code: int = 1):
        super().__init__(message)
        self.exit_code = exit_code


@dataclass
class RunRequest:
    scenario: Path
    speed_m_s: float
    bag: Path
    road: str = "scenario"
    seed: int = -1
    window_steps: int = -1
    real_time_factor: float = 0.0
    step_timeout_s: float = 10.0
    startup_timeout_s: float = 60.0
    chunk_size_bytes: int = 262144
    extra_parameters: dict = field(default_factory=dict)


def _yaml_value(value) -> str:
    return json.dumps(value)


def write_params_file(path: Path, parameters: dict[str, dict]) -> None:
    """A ROS 2 parameters file (node: ros__parameters: ...); JSON scalars and lists are valid YAML."""
    lines = []
    for node, values in parameters.items():
        lines += [f"{node}:", "  ros__parameters:"]
        lines += [f"    {key}: {_yaml_value(value)}" for key, value in values.items()]
    path.write_text("\n".join(lines) + "\n")


class SuiteRun:
    """Starts the three nodes, watches them, and stops them all on the first failure or a signal."""

    def __init__(self, request: RunRequest):
        self.request = request
        self.children: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        self.signal_received: int | None = None
        self.work = Path(tempfile.mkdtemp(prefix="vbi-run-"))
        self.lease = None

    def environment(self) -> dict[str, str]:
        environment = dict(os.environ)
        if "ROS_DOMAIN_ID" not in environment:
            self.lease = DomainLease()
            environment = localhost_environment(self.lease.domain_id, environment)
        environment.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        environment.setdefault("PYTHONUNBUFFERED", "1")
        return environment

    def parameters(self) -> dict[str, dict]:
        r = self.request
        summaries = {node: str(self.work / f"{node}.json") for node in NODES}
        common = {"scenario": str(r.scenario)}
        run_id = uuid.uuid4().hex[:12]
        parameters = {
            "recorder_node": {**common, "output": str(r.bag), "chunk_size_bytes": r.chunk_size_bytes,
                              "summary_path": summaries["recorder_node"]},
            "bridge_node": {**common, "run_id": run_id, "wait_for_subscribers": 1, "real_time_factor": r.real_time_factor,
                            "step_timeout_s": r.step_timeout_s, "startup_timeout_s": r.startup_timeout_s,
                            "summary_path": summaries["bridge_node"]},
            "vehicle_node": {**common, "run_id": run_id, "wait_for_subscribers": 1, "speed_m_s": r.speed_m_s, "road": r.road, "seed": r.seed,
                             "window_steps": r.window_steps, "real_time_factor": r.real_time_factor,
                             "step_timeout_s": r.step_timeout_s, "startup_timeout_s": r.startup_timeout_s,
                             "summary_path": summaries["vehicle_node"]},
        }
        for node, values in r.extra_parameters.items():
            parameters[node].update(values)
        return parameters

    def start(self) -> None:
        environment = self.environment()
        params_file = self.work / "params.yaml"
        write_params_file(params_file, self.parameters())
        for node in NODES:
            log = self.work / f"{node}.log"
            self.logs[node] = log
            self.children[node] = subprocess.Popen(
                [sys.executable, "-m", f"vbi.ros.{node}", "--ros-args", "--params-file", str(params_file)],
                env=environment, stdout=open(log, "w"), stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            )

    def _last_error(self, node: str) -> str:
        lines = [line.strip() for line in self.logs[node].read_text(errors="replace").splitlines() if line.strip()]
        errors = [line for line in lines if "error" in line.lower()]
        return (errors or lines or ["(no output)"])[-1]

    def stop_all(self) -> None:
        """SIGINT to every running child (the recorder closes its log), SIGKILL after a grace period."""
        for child in self.children.values():
            if child.poll() is None:
                child.send_signal(signal.SIGINT)
        deadline = time.monotonic() + _STOP_GRACE_S
        for child in self.children.values():
            try:
                child.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()

    def watch(self) -> None:
        """Wait for bridge and vehicle to finish and the recorder to close the log; raise on the first failure."""
        while True:
            if self.signal_received is not None:
                self.stop_all()
                name = signal.Signals(self.signal_received).name
                raise RunFailure(f"interrupted by {name}; every node stopped, the log is closed",
                                 128 + self.signal_received)
            codes = {node: child.poll() for node, child in self.children.items()}
            failed = [node for node, code in codes.items() if code not in (None, 0)]
            if failed:
                self._settle()
                codes = {node: child.poll() for node, child in self.children.items()}
                self.stop_all()
                node = self._root_cause(codes)
                code = codes[node]
                how = f"was killed by signal {-code}" if code < 0 else f"failed (exit {code})"
                raise RunFailure(f"{node} {how}: {self._last_error(node)}")
            if all(code == 0 for code in codes.values()):
                return
            time.sleep(0.05)

    def _settle(self, seconds: float = 3.0) -> None:
        """Give the other nodes a moment to notice the failure and exit on their own with their reason."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and any(child.poll() is None for child in self.children.values()):
            time.sleep(0.05)

    def _root_cause(self, codes: dict[str, int | None]) -> str:
        """The failed node whose error is its own (a kill, a timeout, a bad model), not a peer's echoed failure."""
        failed = [node for node in ("vehicle_node", "bridge_node", "recorder_node") if codes[node] not in (None, 0)]
        echoes = ("node failed", "node interrupted", "reported", "did not finish")
        own = [node for node in failed if codes[node] < 0 or not any(e in self._last_error(node) for e in echoes)]
        return (own or failed)[0]

    def summaries(self) -> dict[str, dict]:
        found = {}
        for node in NODES:
            path = self.work / f"{node}.json"
            if path.exists():
                found[node] = json.loads(path.read_text())
        return found

    def close(self, keep_logs: bool) -> None:
        for child in self.children.values():
            if child.poll() is None:
                child.kill()
                child.wait()
        if self.lease is not None:
            self.lease.release()
        if not keep_logs:
            shutil.rmtree(self.work, ignore_errors=True)


def validate(request: RunRequest) -> None:
    if request.bag.suffix != ".mcap":
        raise InputError(f"--bag: file name must end in .mcap, got {str(request.bag)!r}")
    if not request.bag.parent.is_dir():
        raise InputError(f"--bag: folder {str(request.bag.parent)!r} does not exist")
    if request.bag.is_dir():
        raise InputError(f"--bag: {str(request.bag)!r} is a directory")


def run_suite(request: RunRequest) -> tuple[dict[str, dict], float]:
    """Run the suite; return the nodes' summaries and the wall time. RunFailure on any failure."""
    validate(request)
    suite = SuiteRun(request)
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}

    def on_signal(number, frame):
        suite.signal_received = number

    for sig in previous:
        signal.signal(sig, on_signal)
    started = time.monotonic()
    succeeded = False
    try:
        suite.start()
        suite.watch()
        summaries = suite.summaries()
        succeeded = True
        return summaries, time.monotonic() - started
    except RunFailure as failure:
        raise RunFailure(f"{failure} (node logs in {suite.work})", failure.exit_code) from None
    finally:
        suite.close(keep_logs=not succeeded)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
