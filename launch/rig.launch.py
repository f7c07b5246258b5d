"""The whole emulated rig: designer, controller, plant and tip_tracker with config/rig_params.yaml.

    ros2 launch flexarm_ros rig.launch.py [design:=<design record>] [namespace:=<ns>]

``design``: a design record (JSON) the designer loads and publishes instead of designing,
and whose beam the plant emulates and the controller judges gains on ('' = design at
start-up on the uniform-beam models). ``namespace``: pushed onto every node, so all
topics and services of one rig live under it ('' = none).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

NODES = ("designer", "controller", "plant", "tip_tracker")
DESIGN_PARAMETER = {"designer": "load_design", "controller": "design_file", "plant": "design_file"}


def generate_launch_description():
    params = os.path.join(get_package_share_directory("flexarm_ros"), "config", "rig_params.yaml")
    design = ParameterValue(LaunchConfiguration("design"), value_type=str)  # a path, never read as YAML
    arguments = [
        DeclareLaunchArgument("design", default_value="",
                              description="design record for designer load_design and plant/controller "
                                          "design_file ('' = design at start-up, uniform-beam models)"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of every node ('' = none)"),
    ]
    nodes = [
        Node(package="flexarm_ros", executable=name, name=name, namespace=LaunchConfiguration("namespace"),
             parameters=[params] + ([{DESIGN_PARAMETER[name]: design}] if name in DESIGN_PARAMETER else []),
             output="screen")
        for name in NODES
    ]
    return LaunchDescription(arguments + nodes)
