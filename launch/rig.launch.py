"""The whole emulated rig: designer, controller, plant and tip_tracker with config/rig_params.yaml.

    ros2 launch flexarm_ros rig.launch.py
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch_ros.actions import Node

NODES = ("designer", "controller", "plant", "tip_tracker")


def generate_launch_description():
    params = os.path.join(get_package_share_directory("flexarm_ros"), "config", "rig_params.yaml")
    return LaunchDescription([
        Node(package="flexarm_ros", executable=name, name=name, parameters=[params], output="screen")
        for name in NODES
    ])
