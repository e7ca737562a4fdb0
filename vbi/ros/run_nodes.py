"""The nodes of a run, for ``vbi run`` (:mod:`vbi.ros.run`) and ``launch/vbi_run.launch.py`` (no ROS import).

Each node's other parameters keep their one default, in :mod:`vbi_common.node_parameters` (the shipped params
file repeats them, tested).
"""

from __future__ import annotations

from dataclasses import dataclass

from vbi_common.node_parameters import NODE_PARAMETERS


@dataclass(frozen=True)
class RunNode:
    executable: str
    #: what every run sets, whatever its options
    fixed: dict
    #: what a run sets from its options (``vbi run``) or launch arguments
    from_run: tuple[str, ...]


#: In start order: the recorder first, so the producers wait for its subscriptions and it misses nothing; one
#: vehicle node per vehicle of the scenario (its ``vehicle`` parameter names it).
RUN_NODES = (
    RunNode("recorder_node", {}, ("scenario", "output", "chunk_size_bytes", "summary_path")),
    RunNode("bridge_node", {"wait_for_subscribers": 1},
            ("scenario", "run_id", "window_steps", "real_time_factor", "step_timeout_s", "startup_timeout_s",
             "summary_path")),
    RunNode("vehicle_node", {"wait_for_subscribers": 1},
            ("scenario", "run_id", "speed_m_s", "road", "seed", "real_time_factor", "step_timeout_s",
             "startup_timeout_s", "summary_path")),
)

#: The launch file's arguments: argument -> (parameter, the nodes it is given to).
LAUNCH_ARGUMENTS = {
    "scenario": ("scenario", ("recorder_node", "bridge_node", "vehicle_node")),
    "speed_m_s": ("speed_m_s", ("vehicle_node",)),
    "window_steps": ("window_steps", ("bridge_node",)),
    "bag": ("output", ("recorder_node",)),
}


def run_node(executable: str) -> RunNode:
    return next(node for node in RUN_NODES if node.executable == executable)


def default(node: str, name: str):
    """The one default of a node parameter (the node table's)."""
    return NODE_PARAMETERS[node][name].default


def launch_parameters(node: RunNode, arguments: dict) -> dict:
    """The parameters the launch file gives ``node`` on top of the params file: its fixed ones and those of the
    launch ``arguments`` (argument name -> value or substitution) meant for it."""
    given = {parameter: arguments[argument] for argument, (parameter, nodes) in LAUNCH_ARGUMENTS.items()
             if node.executable in nodes}
    return {**node.fixed, **given}
