"""What every node shares: QoS from msg_config, typed parameters with ranges, time stamps, the main loop.

Written for ROS 2 Jazzy (rclpy 7, Fast DDS 2.14, the ros-jazzy-* wheels in requirements.txt); executors are
spun with ``spin_once``.
"""

from __future__ import annotations

import importlib
import json
import os
import signal
import sys
import time
from pathlib import Path

import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions

from vbi.node_timing import Wait
from vbi.ros.latency import CpuLatencyRequest, pin_process
from vbi.ros.publishing import PublishQueue
from vbi.ros.ros_env import DOMAIN_ID_RANGE, STOP_SIGNALS, fastdds_profile, record_stop_signal
from vbi_common.conventions import QosProfile as QosSpec, config_dir
from vbi_common.errors import VbiError
from vbi_common.files import atomic_output
from vbi_common.node_parameters import NODE_PARAMETERS
from vbi_common.threads import single_threaded_blas

NANOSECONDS = 1_000_000_000
MAX_DOMAIN_ID = 232


#: What a main-loop step returns when more work is pending (:meth:`VbiNode.spin_loop`).
BUSY = object()
#: With wait_for_subscribers -1, how long after its start the bridge node looks for a recorder's status before it
#: concludes there is none (discovery on this machine takes up to ~2 s); the vehicle nodes, which join meanwhile,
#: take its word from its accepted status instead of waiting as long again.
RECORDER_DISCOVERY_S = 3.0


def scenario_vehicle_streams(scenario) -> dict[str, list[str]]:
    """The streams each vehicle of the scenario publishes, by vehicle name
    (:func:`vbi_common.conventions.vehicle_streams`)."""
    from vbi_common.conventions import vehicle_streams
    from vehicle_sim.models import vehicle_from_config

    return {entry.name: vehicle_streams(vehicle_from_config(entry.vehicle).dof_names)
            for entry in scenario.vehicles(1.0)}

class NodeFailure(VbiError, RuntimeError):
    """A node cannot go on (lost peer, bad handshake, timeout); the message says why."""


def ros_qos(spec: QosSpec) -> QoSProfile:
    """The rclpy QoS of a msg_config profile (keep_all: nothing is dropped by the history)."""
    profile = QoSProfile(
        history=HistoryPolicy.KEEP_ALL if spec.history == "keep_all" else HistoryPolicy.KEEP_LAST,
        depth=max(spec.depth, 1),
        reliability=ReliabilityPolicy.RELIABLE if spec.reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == "transient_local" else DurabilityPolicy.VOLATILE
        ),
        liveliness=LivelinessPolicy.AUTOMATIC if spec.liveliness == "automatic" else LivelinessPolicy.MANUAL_BY_TOPIC,
    )
    if spec.deadline_s > 0:
        profile.deadline = Duration(seconds=spec.deadline_s)
    if spec.lifespan_s > 0:
        profile.lifespan = Duration(seconds=spec.lifespan_s)
    return profile


def topic_qos(conventions, spec) -> QoSProfile:
    """The rclpy QoS of a topic of msg_config/topics.yaml (``conventions.qos(spec)`` as :func:`ros_qos`)."""
    return ros_qos(conventions.qos(spec))


def message_class(type_name: str):
    """'sensor_msgs/msg/Imu' -> the rclpy message class."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def stamp(nanoseconds: int) -> Time:
    return Time(sec=nanoseconds // NANOSECONDS, nanosec=nanoseconds % NANOSECONDS)


def declare(node: Node, name: str, default, description: str, low=None, high=None):
    """Declare a typed parameter (with a range for numbers) and return its value. A float parameter also takes
    an integer (``rate:=0``): it is declared dynamically typed first, then again as a float."""
    descriptor = ParameterDescriptor(description=description)
    if isinstance(default, bool):
        pass
    elif isinstance(default, int) and low is not None:
        descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
    elif isinstance(default, float) and low is not None:
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    if not isinstance(default, float):
        return node.declare_parameter(name, default, descriptor).value
    given = node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True)).value
    node.undeclare_parameter(name)
    if isinstance(given, int) and not isinstance(given, bool):
        given = float(given)
    if not isinstance(given, float):
        raise InvalidParameterTypeException(Parameter(name, value=given), Parameter.Type.DOUBLE.name)
    return node.declare_parameter(name, given, descriptor, ignore_override=True).value


def resolve_config_path(text: str) -> Path:
    """A scenario path as given, or relative to msg_config/ (so the shipped params files work anywhere)."""
    path = Path(text)
    if path.is_absolute() or path.exists():
        return path
    candidate = config_dir() / path.name
    return candidate if candidate.exists() else path


def write_summary(path: str, summary: dict) -> None:
    if not path:
        return
    with atomic_output(Path(path)) as temporary:
        temporary.write_text(json.dumps(summary, indent=1))


class NodeInterrupted(VbiError, RuntimeError):
    """SIGINT or SIGTERM arrived; the node finishes cleanly (status, flush, summary) and exits 128 + signal."""


_SIGNAL = STOP_SIGNALS  # shared with vbi.ros.ros_env.catch_stop_signals, installed before the heavy imports
_on_signal = record_stop_signal


def stop_requested() -> int | None:
    """The signal that asked this process to stop, if any."""
    return _SIGNAL[0] if _SIGNAL else None


#: The nodes this process created, destroyed by :func:`run_node` before rclpy shuts down.
_CREATED: list[VbiNode] = []


def run_node(factory, args=None, label: str = "vbi node") -> int:
    """Create the node and spin it until it is done; every failure is one clear line and a non-zero status.

    SIGINT and SIGTERM are handled here rather than by rclpy, so that a node can still publish its final
    status and flush its samples (and the recorder close its log) before it exits with 128 + signal."""
    domain = os.environ.get("ROS_DOMAIN_ID", "")
    if domain and not (domain.isascii() and domain.isdigit() and int(domain) <= MAX_DOMAIN_ID):
        print(f"{label}: error: ROS_DOMAIN_ID: must be an integer in 0..{MAX_DOMAIN_ID} ({DOMAIN_ID_RANGE.start}.."
              f"{DOMAIN_ID_RANGE.stop - 1} recommended on Linux), got {domain!r}", file=sys.stderr)
        return 2
    limit = single_threaded_blas()  # noqa: F841 (the model's matrices are tiny)
    profile = fastdds_profile(dict(os.environ))
    if profile is not None:  # read when the first participant is created, i.e. by rclpy.init below
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = profile
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, _on_signal)
    node = None
    code = 1
    try:
        node = factory()
        code = node.run()
    except NodeInterrupted:
        code = node.interrupted(stop_requested() or signal.SIGINT)
    except VbiError as error:
        print(f"{label}: error: {error}", file=sys.stderr)
        code = node.failed(str(error)) if node is not None else 2
    except rclpy.exceptions.ParameterException as error:
        print(f"{label}: error: bad parameter: {error}", file=sys.stderr)
        code = 2
    except ExternalShutdownException:
        code = 130
    finally:
        if node is not None:
            node.close()
        # every node this process created, a half-constructed one too (its factory raised), is destroyed before
        # the context is shut down: left to the garbage collector, it was once finalised after rclpy and crashed
        while _CREATED:
            created = _CREATED.pop()
            created.spin_executor.shutdown()
            created.destroy_node()
        rclpy.try_shutdown()
    return code


def make_executor():
    """A persistent executor for one node. rclpy.spin_once(node) adds and removes the node on every call, which
    costs more than a lockstep round trip; rclpy's experimental events executor is faster still, driven by
    spin_once like the single-threaded one (``VBI_EXECUTOR=single`` selects that)."""
    if os.environ.get("VBI_EXECUTOR", "events") == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    return SingleThreadedExecutor()


class VbiNode(Node):
    """Base of the suite's nodes: a label for messages, spin helpers, and the exit protocol."""

    label = "vbi node"

    def __init__(self, name: str):
        super().__init__(name)
        self.spin_executor = make_executor()
        self.spin_executor.add_node(self)
        _CREATED.append(self)
        self.dropped: dict[str, int] = {}
        self.latency_request: CpuLatencyRequest | None = None
        self.recorder_topics: set[str] | None = None  # what a running recorder announced it records
        self.recorder_ended: set[str] = set()  # the producers it reports it has the end status of

    def hold_low_latency(self, enabled: bool) -> None:
        """The ``low_latency`` parameter: hold a 0 us CPU wake-up latency request for the node's lifetime
        (:mod:`vbi.ros.latency`); without permission the node runs on and says so once."""
        if not enabled:
            return
        self.latency_request = CpuLatencyRequest(0)
        if not self.latency_request.active:
            self.get_logger().info(f"low_latency: no CPU latency request ({self.latency_request.reason}); the "
                                   "lockstep runs slower (grant write access to it, or set low_latency false)")

    def pin_cpu(self, cpu: int) -> None:
        """The ``cpu`` parameter: this process on that CPU only (:func:`vbi.ros.latency.pin_process`)."""
        pin_process(cpu)
        if cpu >= 0:
            self.get_logger().info(f"running on CPU {cpu}")

    def drop(self, reason: str) -> None:
        """Count a lockstep message that was not used (another run, unexpected window or iteration, bad arrays)."""
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def dropped_with(self, protocol) -> dict[str, int]:
        """Lockstep messages not used, by reason: those the codec refused (:meth:`drop`) and those the protocol's
        session or client ``protocol`` (None before the run) refused."""
        dropped = dict(self.dropped)
        for reason, count in (protocol.dropped if protocol is not None else {}).items():
            dropped[reason] = dropped.get(reason, 0) + count
        return dropped

    def check_stop(self) -> None:
        """NodeInterrupted after SIGINT/SIGTERM; ExternalShutdownException if the context was shut down."""
        if stop_requested():
            raise NodeInterrupted(f"stopped by signal {stop_requested()}")
        if not rclpy.ok():
            raise ExternalShutdownException()

    def spin_loop(self, step, stop_on_signal: bool = True):
        """The nodes' one main loop: spin the executor (without blocking while ``step`` reported pending work, else
        up to 50 ms), check for a stop (:meth:`check_stop`; with ``stop_on_signal`` false only the context: the
        step handles signals itself) at least every 50 ms, then call ``step(now)``. ``step`` returns :data:`BUSY`
        (more work pending), None (nothing to do) or the loop's result, which ends it."""
        busy, next_check = False, time.monotonic()
        while True:
            self.spin_executor.spin_once(timeout_sec=0.0 if busy else 0.05)
            now = time.monotonic()
            if now >= next_check:
                if stop_on_signal:
                    self.check_stop()
                elif not rclpy.ok():
                    raise ExternalShutdownException()
                next_check = now + 0.05
            result = step(now)
            if result is not None and result is not BUSY:
                return result
            busy = result is BUSY

    def spin_until(self, condition, timeout_s: float, waiting_for: str, progress=None, idle=None) -> None:
        """:meth:`spin_loop` until condition() holds; NodeFailure naming what it waited for after timeout_s without
        progress (``progress()``, if given, returns what the peer reports it has done: any change restarts the
        timeout, so a peer that is busy for long, e.g. publishing many topics, is not taken for a lost one); ``idle()``,
        if given, does a slice of pending work between spins and returns whether more is pending."""
        if condition():
            return
        wait = Wait(timeout_s, time.monotonic(), progress() if progress else None)

        def step(now: float):
            if condition():
                return True
            if progress is not None:
                wait.progressed(progress(), now)
            if wait.expired(now):
                silent = " without progress" if progress else ""
                raise NodeFailure(f"timed out after {timeout_s:g} s{silent} waiting for {waiting_for}")
            if wait.report_due(now):
                self.get_logger().info(f"waiting for {waiting_for}")
            return BUSY if idle is not None and idle() else None

        self.spin_loop(step)

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` (the last messages' acknowledgements, a peer's last status)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spin_executor.spin_once(timeout_sec=0.05)

    def wait_until_recorded(self, producer: str, timeout_s: float) -> None:
        """With a recorder running (``self.recorder_topics`` set from its status), spin until its status lists
        ``producer`` (``bridge``, ``vehicle/NAME``) in ``ended``: a producer that exits before the recorder has
        discovered it takes its end status with it, and the recorder would wait in vain. A log line, not a
        failure, after timeout_s (the recorder then reports the run incomplete itself)."""
        if self.recorder_topics is None:
            return
        try:
            self.spin_until(lambda: producer in self.recorder_ended, timeout_s, "the recorder to record the end status")
        except NodeFailure as failure:
            self.get_logger().warning(str(failure))

    def final_flush_s(self, step_timeout_s: float) -> float:
        """The wait for acknowledgements at a run's end: :meth:`flush_budget_s` from the longer of this node's
        ``step_timeout_s`` and the recorder's default ``finish_timeout_s`` (the silence a recorder waits through for
        missing messages): a recorder still draining 300 topics is not cut off by a short lockstep timeout."""
        finish_s = NODE_PARAMETERS["recorder_node"]["finish_timeout_s"].default
        return self.flush_budget_s(max(step_timeout_s, finish_s))

    def flush_budget_s(self, base_s: float) -> float:
        """How long to wait for acknowledgements: ``base_s`` plus 0.1 ms per message published (several times what
        a subscriber that keeps up takes, bench/README.md), so the wait scales with the work instead of cutting off
        a big run."""
        return base_s + 1e-4 * sum(getattr(self, "published", {}).values())

    def flush_publishers(self, timeout_s: float, skip=()) -> bool:
        """Wait until every reliable subscriber has acknowledged everything this node published."""
        deadline = time.monotonic() + timeout_s
        acked = True
        for publisher in self.publishers:
            if publisher in skip:
                continue
            remaining = max(deadline - time.monotonic(), 0.0)
            acked = publisher.wait_for_all_acked(Duration(seconds=remaining)) and acked
        return acked

    def run(self) -> int:
        raise NotImplementedError

    def interrupted(self, number: int) -> int:
        """Finish after SIGINT/SIGTERM: subclasses publish their final status and flush; exit 128 + signal."""
        self.get_logger().info(f"stopping on signal {number}")
        return 128 + number

    def failed(self, reason: str) -> int:
        return 1

    def close(self) -> None:
        """Release resources (files, the latency request); called on every exit path."""
        if self.latency_request is not None:
            self.latency_request.close()


class ProducerNode(VbiNode):
    """A node that produces a run's streams (the bridge and vehicle nodes): the recorder's word on what it records,
    the counts of what it published, and its exit after a stop or a failure: its final status
    (:meth:`final_status`), the flush of its publishers but ``flush_skip``, its summary (:meth:`summary`) written
    to ``summary_path``."""

    def __init__(self, name: str):
        super().__init__(name)
        self.published: dict[str, int] = {}
        self.summary_path = ""
        self.flush_skip: tuple = ()
        self.queue: PublishQueue | None = None  # the committed samples on their way to the streams
        self.streams_ready = True  # whether the streams have the subscribers they wait for
        self.eager_publish = False  # whether committed samples go out at once (paced to the wall clock)

    def take_parameters(self, parameters):
        """The node's declared parameters (``vbi.ros.parameters.declare_table``), kept as ``self.parameters``:
        the low-latency request held, the CPU pinned and the summary path noted as they say. Returns them."""
        self.parameters = parameters
        self.hold_low_latency(parameters.low_latency)
        self.pin_cpu(parameters.cpu)
        self.summary_path = parameters.summary_path
        return parameters

    def note_recorder(self, status: dict) -> bool:
        """A recorder's ``recording`` status: the topics it records and the producers it has the end status of.
        Returns whether it is the first such status seen."""
        if status.get("node") != "recorder" or status.get("state") != "recording":
            return False
        first = self.recorder_topics is None
        self.recorder_topics = set(status.get("topics", []))
        self.recorder_ended = set(status.get("ended", []))
        return first

    def publish_committed(self, force: bool = False) -> bool:
        """Publish committed samples (:class:`PublishQueue`) once the batch is due (or ``force``d, or at once with
        ``eager_publish``), at most a slice per call unless ``force``d, so that the next lockstep message is handled
        between slices; nothing before ``streams_ready``. Returns whether samples are still pending."""
        return self.queue.publish(force=force, eager=self.eager_publish) if self.streams_ready else False

    def final_status(self, state: str, reason: str) -> None:
        """Publish what was committed, then the final status of an interrupted or failed run."""
        raise NotImplementedError

    def summary(self) -> dict:
        raise NotImplementedError

    def interrupted(self, number: int) -> int:
        self.final_status("interrupted", f"signal {number}")
        self.flush_publishers(self.flush_budget_s(2.0), skip=self.flush_skip)
        write_summary(self.summary_path, self.summary())
        return super().interrupted(number)

    def failed(self, reason: str) -> int:
        self.final_status("failed", reason)
        write_summary(self.summary_path, {**self.summary(), "reason": reason})
        self.flush_publishers(self.flush_budget_s(1.0), skip=self.flush_skip)
        return 1
