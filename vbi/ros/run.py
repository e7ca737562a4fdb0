"""``vbi run``: the node suite for one crossing or traffic event — recorder, bridge and one vehicle node per
vehicle, each its own process.

Unless the user set them, the children get a free ROS_DOMAIN_ID (leased, so concurrent runs never share one)
and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST. The recorder starts first and the bridge waits for its
subscriptions, so nothing committed is missed. If any child fails, the others are stopped with SIGINT (the
recorder then closes a valid log) and the run names the failure; SIGINT/SIGTERM to ``vbi run`` do the same.

The ``--bag`` path is locked for the whole run (a second run on it is refused at once) and only ever receives a
complete log: the recorder writes a run-specific file beside it, renamed to the bag when the run finished, else
to ``NAME.incomplete.mcap`` (a log the killed recorder could not close is first repaired into it). The children
reach the scenario and the bag's folder through links in the run's work folder, so any path works, whatever
bytes its name holds.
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

from vbi.ros.latency import run_cpus
from vbi.ros.ros_env import DomainLease, localhost_environment
from vbi.ros.run_nodes import RUN_NODES, default
from vbi_common.errors import InputError, VbiError
from vbi_common.files import OutputLock, check_output_file, incomplete_path, lock_path, recording_path
from vbi_common.node_parameters import check_parameter

_STOP_GRACE_S = 10.0


class RunFailure(VbiError, RuntimeError):
    """A child node failed or the run was interrupted; the message names it."""

    def __init__(self, message: str, exit_code: int = 1, log_note: str = ""):
        super().__init__(message)
        self.exit_code = exit_code
        self.log_note = log_note


@dataclass
class RunRequest:
    scenario: Path
    speed_m_s: float | None
    bag: Path
    vehicles: tuple[str, ...] = ("vehicle",)
    road: str = default("vehicle_node", "road")
    seed: int = default("vehicle_node", "seed")
    window_steps: int = default("bridge_node", "window_steps")
    real_time_factor: float = default("vehicle_node", "real_time_factor")
    step_timeout_s: float = default("bridge_node", "step_timeout_s")
    startup_timeout_s: float = default("bridge_node", "startup_timeout_s")
    chunk_size_bytes: int = default("recorder_node", "chunk_size_bytes")
    finish_timeout_s: float = default("recorder_node", "finish_timeout_s")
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
    """Starts the nodes, watches them, and stops them all on the first failure or a signal. Processes are named
    by executable, each vehicle node as ``vehicle_node/NAME``."""

    def __init__(self, request: RunRequest):
        self.request = request
        self.children: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        self.signal_received: int | None = None
        self.work = Path(tempfile.mkdtemp(prefix="vbi-run-"))
        self.lease = None
        self.run_id = uuid.uuid4().hex[:12]
        (self.work / "scenario.yaml").symlink_to(request.scenario)
        (self.work / "bag_folder").symlink_to(request.bag.parent)
        self.recorder_output = self.work / "bag_folder" / f".{self.run_id}.mcap"
        self.vehicle_processes = [f"vehicle_node/{name}" for name in request.vehicles]
        self.processes = ["recorder_node", "bridge_node", *self.vehicle_processes]

    def environment(self) -> dict[str, str]:
        environment = dict(os.environ)
        if "ROS_DOMAIN_ID" not in environment:
            self.lease = DomainLease()
            environment = localhost_environment(self.lease.domain_id, environment)
        environment.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        environment.setdefault("PYTHONUNBUFFERED", "1")
        return environment

    def parameters(self) -> dict[str, dict]:
        """Each node's parameters: the run's description (:data:`RUN_NODES`), then the request's extras."""
        r = self.request
        run_values = {"scenario": str(self.work / "scenario.yaml"), "output": str(self.recorder_output),
                      "run_id": self.run_id, "speed_m_s": r.speed_m_s or default("vehicle_node", "speed_m_s"),
                      "road": r.road, "seed": r.seed,
                      "window_steps": r.window_steps, "real_time_factor": r.real_time_factor,
                      "step_timeout_s": r.step_timeout_s, "startup_timeout_s": r.startup_timeout_s,
                      "chunk_size_bytes": r.chunk_size_bytes}
        parameters = {}
        for node in RUN_NODES:
            values = {**run_values, "summary_path": str(self.work / f"{node.executable}.json")}
            parameters[node.executable] = {**node.fixed, **{name: values[name] for name in node.from_run},
                                           **r.extra_parameters.get(node.executable, {})}
        return parameters

    def start(self) -> None:
        environment = self.environment()
        params_file = self.work / "params.yaml"
        write_params_file(params_file, self.parameters())
        producers = [process for process in self.processes if process.partition("/")[0] != "recorder_node"]
        cpus = dict(zip(producers, run_cpus(len(producers) - 1, sorted(os.sched_getaffinity(0)))))
        for process in self.processes:
            executable, _, vehicle = process.partition("/")
            log = self.work / f"{process.replace('/', '.')}.log"
            self.logs[process] = log
            own = ["-p", f"vehicle:={vehicle}", "-p", f"summary_path:={self._summary_path(process)}"] if vehicle else []
            if process in cpus and "cpu" not in self.request.extra_parameters.get(executable, {}):
                own += ["-p", f"cpu:={cpus[process]}"]
            self.children[process] = subprocess.Popen(
                [sys.executable, "-m", f"vbi.ros.{executable}", "--ros-args", "--params-file", str(params_file), *own],
                env=environment, stdout=open(log, "w"), stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            )

    def _summary_path(self, process: str) -> Path:
        return self.work / f"{process.replace('/', '.')}.json"

    def _last_error(self, node: str) -> str:
        lines = [line.strip() for line in self.logs[node].read_text(errors="replace").splitlines() if line.strip()]
        errors = [line for line in lines if "error" in line.lower()]
        return (errors or lines or ["(no output)"])[-1]

    def _activity(self) -> tuple:
        """What shows the children still at work: the size of every node log and of the recorder's open file."""
        recorder = self.children.get("recorder_node")
        paths = list(self.logs.values())
        if recorder is not None:
            paths.append(recording_path(self.recorder_output, recorder.pid))
        return tuple(path.stat().st_size if path.exists() else -1 for path in paths)

    def stop_all(self) -> None:
        """SIGINT to every running child (each flushes what it published, the recorder closes its log); SIGKILL
        to those still running after a grace period in which neither the node logs nor the log file grew."""
        for child in self.children.values():
            if child.poll() is None:
                child.send_signal(signal.SIGINT)
        activity, deadline = self._activity(), time.monotonic() + _STOP_GRACE_S
        while any(child.poll() is None for child in self.children.values()):
            if self._activity() != activity:
                activity, deadline = self._activity(), time.monotonic() + _STOP_GRACE_S
            if time.monotonic() > deadline:
                for child in self.children.values():
                    if child.poll() is None:
                        child.kill()
                        child.wait()
                break
            time.sleep(0.05)

    def watch(self) -> None:
        """Wait for bridge and vehicle to finish and the recorder to close the log; raise on the first failure.
        Once both producers have exited, the recorder gets as long as it keeps writing, plus its finish timeout of
        silence; a recorder that still waits then (it missed a producer's final status) is stopped, so that the
        run ends with the log of what arrived instead of hanging."""
        producers_done_at, activity = None, None
        while True:
            if self.signal_received is not None:
                self.stop_all()
                name = signal.Signals(self.signal_received).name
                raise RunFailure(f"interrupted by {name}; every node stopped",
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
            if all(codes[process] == 0 for process in ["bridge_node", *self.vehicle_processes]):
                now = time.monotonic()
                if producers_done_at is None or self._activity() != activity:
                    producers_done_at, activity = now, self._activity()
                if now - producers_done_at > self.request.finish_timeout_s + _STOP_GRACE_S:
                    self.stop_all()
                    raise RunFailure(f"recorder_node did not close the log {now - producers_done_at:.0f} s after the "
                                     "bridge and vehicle nodes finished and it stopped receiving (it missed a final "
                                     "status); it was stopped")
            time.sleep(0.05)

    def _settle(self, seconds: float = 3.0) -> None:
        """Give the other nodes a moment to notice the failure and exit on their own with their reason."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and any(child.poll() is None for child in self.children.values()):
            time.sleep(0.05)

    def _root_cause(self, codes: dict[str, int | None]) -> str:
        """The failed node whose error is its own (a kill, a timeout, a bad model), not a peer's echoed failure."""
        failed = [node for node in [*self.vehicle_processes, "bridge_node", "recorder_node"]
                  if codes[node] not in (None, 0)]
        echoes = ("node failed", "node interrupted", "reported", "did not finish")
        own = [node for node in failed if codes[node] < 0 or not any(e in self._last_error(node) for e in echoes)]
        return (own or failed)[0]

    def summaries(self) -> dict[str, dict]:
        found = {}
        for process in self.processes:
            path = self._summary_path(process)
            if path.exists():
                found[process] = json.loads(path.read_text())
        return found

    def deliver_log(self) -> tuple[bool, str]:
        """Give the recorder's log its place: the bag if the run finished, else the bag's incomplete path (the
        recorder's unclosed file repaired into it if the recorder could not close it). Returns whether the bag
        holds a complete log, and a sentence that says what the user now has."""
        bag, output = self.request.bag, self.recorder_output
        if lock_path(output).exists():
            OutputLock(output).release()  # a killed recorder's: free now, so taken and removed
        if output.exists():
            os.replace(output, bag)
            return True, f"{bag}"
        target = incomplete_path(bag)
        if incomplete_path(output).exists():
            os.replace(incomplete_path(output), target)
            return False, f"the log of what was committed is {target} ({_describe(target)}); {bag} was not changed"
        recorder = self.children.get("recorder_node")
        unclosed = recording_path(output, recorder.pid) if recorder is not None else None
        if unclosed is None or not unclosed.exists():
            return False, f"no log was written; {bag} was not changed"
        from vbi.ros.mcap_log import repair

        try:
            repair(unclosed, target)
        except Exception as error:  # noqa: BLE001 - whatever is wrong with the file, say where it is
            kept = bag.with_name(f"{bag.stem}.unclosed{bag.suffix}")
            os.replace(unclosed, kept)
            return False, f"the recorder did not close its log and nothing could be recovered ({error}); the raw " \
                          f"file is {kept}; {bag} was not changed"
        unclosed.unlink()
        return False, f"the recorder did not close its log; what it had written was recovered into {target} " \
                      f"({_describe(target)}); {bag} was not changed"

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
    check_output_file(request.bag, ".mcap", "--bag")


def _describe(path: Path) -> str:
    """'valid MCAP, N messages' or why it is not."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as stream:
            summary = make_reader(stream).get_summary()
    except Exception as error:  # noqa: BLE001 - the sentence says what is wrong instead
        return f"NOT a readable MCAP: {error}"
    if summary is None or summary.statistics is None:
        return "NOT a valid MCAP: no summary"
    return f"valid MCAP, {summary.statistics.message_count} messages"


def run_suite(request: RunRequest) -> tuple[dict[str, dict], float]:
    """Run the suite; return the nodes' summaries and the wall time. RunFailure (with a note on the log) on any
    failure; InputError, before anything starts, if the bag is not a writable path or another run holds it."""
    validate(request)
    lock = OutputLock(request.bag, "--bag")
    try:
        return _run_locked(request)
    finally:
        lock.release()


def _run_locked(request: RunRequest) -> tuple[dict[str, dict], float]:
    suite = SuiteRun(request)
    try:
        for node, values in suite.parameters().items():
            for name, value in values.items():
                check_parameter(node, name, value)
    except InputError:
        suite.close(keep_logs=False)
        raise
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}

    def on_signal(number, frame):
        suite.signal_received = number

    for sig in previous:
        signal.signal(sig, on_signal)
    started = time.monotonic()
    succeeded = False
    try:
        suite.start()
        failure = None
        try:
            suite.watch()
        except RunFailure as caught:
            failure = caught
        suite.stop_all()
        complete, note = suite.deliver_log()
        if failure is not None:
            raise RunFailure(f"{failure} (node logs in {suite.work})", failure.exit_code, note) from None
        if not complete:
            raise RunFailure(f"every node exited 0 but the recorder did not close a complete log (node logs in "
                             f"{suite.work})", 1, note)
        summaries = suite.summaries()
        succeeded = True
        return summaries, time.monotonic() - started
    finally:
        suite.close(keep_logs=not succeeded)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
