"""ros2 launch vbi vbi_run.launch.py [speed_m_s:=20.0] [window_steps:=-1] [bag:=run.mcap] [scenario:=...]

What `vbi run` does, for users with a ROS 2 install: recorder, bridge and vehicle nodes, each its own process,
with the parameters of msg_config/vbi_nodes.params.yaml. Set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and your
own ROS_DOMAIN_ID to keep the traffic on this machine.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    share = get_package_share_directory("vbi")
    params = os.path.join(share, "msg_config", "vbi_nodes.params.yaml")
    scenario = LaunchConfiguration("scenario")
    arguments = [
        DeclareLaunchArgument("scenario", default_value=os.path.join(share, "msg_config", "paper_three_span.yaml")),
        DeclareLaunchArgument("speed_m_s", default_value="20.0"),
        DeclareLaunchArgument("window_steps", default_value="-1"),
        DeclareLaunchArgument("bag", default_value="run.mcap"),
    ]
    recorder = Node(package="vbi", executable="recorder_node", name="recorder_node", output="screen",
                    parameters=[params, {"scenario": scenario, "output": LaunchConfiguration("bag")}])
    bridge = Node(package="vbi", executable="bridge_node", name="bridge_node", output="screen",
                  parameters=[params, {"scenario": scenario, "wait_for_subscribers": 1}])
    vehicle = Node(package="vbi", executable="vehicle_node", name="vehicle_node", output="screen",
                   parameters=[params, {"scenario": scenario, "wait_for_subscribers": 1,
                                        "speed_m_s": LaunchConfiguration("speed_m_s"),
                                        "window_steps": LaunchConfiguration("window_steps")}])
    stop_when_recorded = RegisterEventHandler(OnProcessExit(target_action=recorder, on_exit=[EmitEvent(event=Shutdown())]))
    return LaunchDescription([*arguments, recorder, bridge, vehicle, stop_when_recorded])
