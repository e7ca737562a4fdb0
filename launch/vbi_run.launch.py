"""ros2 launch vbi vbi_run.launch.py [speed_m_s:=20.0] [window_steps:=-1] [bag:=run.mcap] [scenario:=...]

What `vbi run` does, for users with a ROS 2 install: the nodes of a run (vbi/ros/run_nodes.py, shared with
`vbi run`), each its own process, with the parameters of msg_config/vbi_nodes.params.yaml and those a run
sets. Set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and your own ROS_DOMAIN_ID to keep the traffic on this machine.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from vbi.ros.run_nodes import LAUNCH_ARGUMENTS, RUN_NODES, default, launch_parameters


def generate_launch_description():
    share = get_package_share_directory("vbi")
    params = os.path.join(share, "msg_config", "vbi_nodes.params.yaml")
    defaults = {"scenario": os.path.join(share, "msg_config", "paper_three_span.yaml"), "bag": "run.mcap"}
    arguments = [DeclareLaunchArgument(argument, default_value=defaults.get(argument) or
                                       str(default(nodes[0], parameter)))
                 for argument, (parameter, nodes) in LAUNCH_ARGUMENTS.items()]
    given = {argument: LaunchConfiguration(argument) for argument in LAUNCH_ARGUMENTS}
    nodes = {node.executable: Node(package="vbi", executable=node.executable, name=node.executable, output="screen",
                                   parameters=[params, launch_parameters(node, given)])
             for node in RUN_NODES}
    stop_when_recorded = RegisterEventHandler(OnProcessExit(target_action=nodes["recorder_node"],
                                                            on_exit=[EmitEvent(event=Shutdown())]))
    return LaunchDescription([*arguments, *nodes.values(), stop_when_recorded])
