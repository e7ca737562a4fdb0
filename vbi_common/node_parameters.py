"""The one table of the nodes' ROS parameters: name, default, range or choices, description (no ROS import).

The nodes declare their parameters from it (:func:`vbi.ros.parameters.declare_from_table`), ``vbi run`` checks
every value it will pass with :func:`check_parameter` before any process starts, and the shipped params file
(``msg_config/vbi_nodes.params.yaml``) is tested against it.
"""

from __future__ import annotations

from vbi_common.choices import (
    BRIDGE_MODEL,
    GENERATED_ROAD_SURFACES,
    INTEGRATION_METHOD,
    VEHICLE_DAMPING_SCALE,
    Parameter,
)
from vbi_common.errors import InputError
from vbi_common.scenario_limits import MAX_SEED, MAX_SPEED_M_S, MIN_SPEED_M_S

#: Most sensor points the node suite publishes (3 topics each), the largest array recorded completely
#: (bench/README.md); larger arrays belong to vbi simulate.
MAX_SUITE_SENSOR_POINTS = 1000
LOW_LATENCY = ("hold a 0 us CPU wake-up latency request while running (Linux PM QoS, /dev/cpu_dma_latency, needs "
               "write access): the lockstep's waits resume on warm cores")
AUTO_WAIT = ("-1: one each on the topics a running recorder records (it announces itself on the status topic), none "
             "without a recorder")


def _table(*parameters: Parameter) -> dict[str, Parameter]:
    return {parameter.name: parameter for parameter in parameters}


_SCENARIO = Parameter("scenario", "paper_three_span.yaml", "scenario YAML (or a name in msg_config/)")
_SUMMARY = Parameter("summary_path", "", "write a JSON run summary here")
_CPU = Parameter("cpu", -1, "run the node's process on this CPU only (-1: wherever the OS schedules it; vbi "
                     "run gives the bridge and the vehicle nodes CPUs of their own when there are enough)", -1, 4095)
_REAL_TIME = Parameter("real_time_factor", 0.0, "0: as fast as possible; 1: paced to the wall clock", 0.0, 1000.0)

NODE_PARAMETERS: dict[str, dict[str, Parameter]] = {
    "bridge_node": _table(
        _SCENARIO,
        BRIDGE_MODEL,
        _REAL_TIME,
        Parameter("window_steps", -1, "coupling window W (-1: the scenario's, 0: whole crossing)", -1, 10**9),
        Parameter("window_parts", 2, "parts each window is exchanged in, so that the bridge solves one part "
                      "while the vehicles integrate the next (1: whole windows; the solution is the same)", 1, 64),
        Parameter("step_timeout_s", 10.0, "longest wait for a vehicle node's answer during a run", 0.05, 3600.0),
        Parameter("startup_timeout_s", 60.0, "longest wait for every vehicle node to join", 0.1, 3600.0),
        Parameter("wait_for_subscribers", -1, "start only when every sensor topic has this many subscribers "
                      f"(and /clock one); {AUTO_WAIT}", -1, 100),
        Parameter("low_latency", True, LOW_LATENCY),
        _CPU,
        Parameter("accelerometer_includes_gravity", True, "Imu z = a + g, as accelerometers report"),
        _SUMMARY,
        Parameter("run_id", "", "the run's identifier, which the vehicle nodes adopt (empty: a new random one)"),
    ),
    "vehicle_node": _table(
        _SCENARIO,
        Parameter("vehicle", "", "the scenario's vehicle to run, by name (empty: its only vehicle)"),
        Parameter("speed_m_s", 20.0, "vehicle speed V [m/s] (a scenario with one vehicle; traffic gives its own)",
                      MIN_SPEED_M_S, MAX_SPEED_M_S),
        Parameter("road", "scenario", "road surface: scenario, smooth or rough",
                      choices=("scenario", *GENERATED_ROAD_SURFACES)),
        Parameter("seed", -1, "road seed (-1: the scenario's)", -1, MAX_SEED),
        Parameter("run_id", "", "join only the bridge of this run (empty: the bridge's run)"),
        Parameter("step_timeout_s", 10.0, "longest wait for the bridge node's answer", 0.05, 3600.0),
        Parameter("low_latency", True, LOW_LATENCY),
        _CPU,
        Parameter("startup_timeout_s", 60.0, "longest wait for the bridge node to appear", 0.1, 3600.0),
        INTEGRATION_METHOD,
        VEHICLE_DAMPING_SCALE,
        _REAL_TIME,
        _SUMMARY,
        Parameter("wait_for_subscribers", -1, "start only when every vehicle stream has this many subscribers; "
                      f"{AUTO_WAIT}", -1, 100),
    ),
    "recorder_node": _table(
        Parameter("scenario", "paper_three_span.yaml", "scenario (its sensor points name the topics)"),
        Parameter("output", "bags/run.mcap", "MCAP file to write (only a complete log gets this name; an "
                      "incomplete one is NAME.incomplete.mcap)"),
        Parameter("topics", [""], "topics to record (empty: every committed stream of the suite)"),
        Parameter("overwrite", False, "replace an existing log at output once the run finishes (false: an "
                      "existing output is refused at start, exit 2)"),
        Parameter("chunk_size_bytes", 262144, "MCAP chunk size: at most this much is lost if killed",
                      4096, 64 * 2**20),
        Parameter("finish_timeout_s", 10.0, "after both nodes finished, longest silence before missing "
                      "messages are an error", 0.1, 600.0),
        Parameter("idle_timeout_s", 0.0, "stop after this long without any message or status (0: never)",
                      0.0, 86400.0),
        _SUMMARY,
    ),
}


def check_parameter(node: str, name: str, value, option: str | None = None) -> None:
    """Refuse a value ``node`` would refuse, naming ``option`` (default: the command-line flag of ``name``)."""
    NODE_PARAMETERS[node][name].check(value, option or "--" + name.replace("_", "-"))


def check_suite_points(point_count: int, source: str) -> None:
    """Refuse more sensor points than the node suite publishes (:data:`MAX_SUITE_SENSOR_POINTS`)."""
    if point_count > MAX_SUITE_SENSOR_POINTS:
        raise InputError(f"{source}: sensors.points: the node suite publishes 3 topics per point, at most "
                         f"{MAX_SUITE_SENSOR_POINTS:,} points, got {point_count:,}; use vbi simulate for larger arrays")
